"""One schema, one defaults file: the node and the command line agree."""

import pytest
import yaml

from ibec3_ros.config import PARAMETERS, Ibec3Config, load_config, load_defaults
from ibec3_ros.errors import ConfigError
from ibec3_ros.resources import config_path


def test_every_parameter_has_a_default_and_a_description():
    doc = yaml.safe_load(config_path().read_text())
    params = doc['/**/ibec3']['ros__parameters']
    assert set(params) == set(PARAMETERS)
    assert all(p.description for p in PARAMETERS.values())
    assert Ibec3Config().as_dict() == load_defaults()


def test_readme_documents_every_parameter():
    from conftest import ROOT
    readme = (ROOT / 'README.md').read_text()
    missing = [name for name in PARAMETERS if f'`{name}`' not in readme]
    assert not missing, f'README lacks {missing}'


@pytest.mark.parametrize('change, match', [
    (dict(window_s=-1.0), 'minimum'), (dict(objective='sharpness'), 'choose'),
    (dict(board_cols='eight'), 'int'), (dict(min_views=20, ready_views=10), 'ready_views'),
    (dict(colour='red'), 'unknown')])
def test_invalid_values_are_refused(change, match):
    with pytest.raises(ConfigError, match=match):
        Ibec3Config().updated(**change)


def test_params_file_overrides_and_typos(tmp_path):
    good = tmp_path / 'p.yaml'
    good.write_text('ibec3:\n  ros__parameters:\n    board_cols: 9\n    window_s: 0.05\n')
    cfg = load_config(good, square_size_m=0.02)
    assert (cfg.board_cols, cfg.window_s, cfg.square_size_m) == (9, 0.05, 0.02)
    bad = tmp_path / 'bad.yaml'
    bad.write_text('ibec3:\n  ros__parameters:\n    bord_cols: 9\n')
    with pytest.raises(ConfigError, match='bord_cols'):
        load_config(bad)
