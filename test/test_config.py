"""One schema, one defaults file: the node and the command line agree."""

import numpy as np
import pytest
import yaml

from ibec3_ros.config import PARAMETERS, Ibec3Config, load_config, load_defaults
from ibec3_ros.errors import ConfigError
from ibec3_ros.resources import config_path


def test_every_parameter_has_a_default_and_a_description():
    doc = yaml.safe_load(config_path().read_text())
    params = doc['/**/ibec3']['ros__parameters']
    # Empty string arrays are left out (ROS's YAML parser cannot type []): the rig's.
    arrays = {name for name, spec in PARAMETERS.items() if spec.kind is tuple}
    assert arrays == {'event_topics', 'image_topics', 'camera_names', 'set_camera_info_services'}
    assert set(params) == set(PARAMETERS) - arrays
    assert all(load_defaults()[name] == () for name in arrays)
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


def test_rig_parameters_are_lists_of_one_entry_per_camera():
    rig = Ibec3Config(event_topics=['/left/events', '/right/events'],
                      set_camera_info_services=['', '/right/set_camera_info'])
    assert rig.event_topics == ('/left/events', '/right/events') and rig.camera_names == ()
    # A frame camera beside event_topic alone is a rig of two.
    pair = Ibec3Config(event_topic='/dvs/events', image_topics=['/cam/image_raw'],
                       camera_names=['dvs', 'cam'])
    assert pair.rig_event_topics == ('/dvs/events',) and pair.image_topics == ('/cam/image_raw',)
    assert Ibec3Config().rig_event_topics == ()
    for change, match in [(dict(event_topics=['/left/events']), 'two cameras'),
                          (dict(event_topics=['/a', '/a']), 'of its own'),
                          (dict(event_topics=['/a', '/b'], camera_names=['a']), 'one name per'),
                          (dict(image_topics=['/f'], camera_names=['a']), 'one name per'),
                          (dict(image_topics=['/a'], event_topic='/a'), 'of its own'),
                          (dict(event_topics=['/a', '/b'], camera_names=['a', 'a']), 'different'),
                          (dict(event_topics=['/a', '/b'], set_camera_info_services=['/s']),
                           'one per'),
                          (dict(event_topics='/a /b'), 'a list of strings')]:
        with pytest.raises(ConfigError, match=match):
            Ibec3Config(**change)


def test_params_file_overrides_and_typos(tmp_path):
    good = tmp_path / 'p.yaml'
    good.write_text('ibec3:\n  ros__parameters:\n    board_cols: 9\n    window_s: 0.05\n')
    cfg = load_config(good, square_size_m=0.02)
    assert (cfg.board_cols, cfg.window_s, cfg.square_size_m) == (9, 0.05, 0.02)
    bad = tmp_path / 'bad.yaml'
    bad.write_text('ibec3:\n  ros__parameters:\n    bord_cols: 9\n')
    with pytest.raises(ConfigError, match='bord_cols'):
        load_config(bad)


def test_thresholds_follow_the_sensor():
    cfg = Ibec3Config()
    assert cfg.for_sensor(346, 260) == cfg
    small = cfg.for_sensor(128, 128)
    assert small.min_events == round(cfg.min_events * 128 * 128 / (346 * 260))
    assert small.min_speed_px_s == pytest.approx(cfg.min_speed_px_s * 128 / 346)
    assert small.max_speed_px_s == pytest.approx(cfg.max_speed_px_s * 128 / 346)
    hd = cfg.for_sensor(1280, 720)
    assert hd.min_events > 10 * cfg.min_events and hd.max_speed_px_s > 3.5 * cfg.max_speed_px_s
    fixed = cfg.updated(scale_to_sensor=False)
    assert fixed.for_sensor(128, 128) == fixed


def test_a_sparse_stream_is_told_which_window_would_hold_enough():
    from ibec3_ros.core import CalibrationSession, iter_windows
    from ibec3_ros.sim import preset, simulate
    from ibec3_ros.results import session_hints
    events = simulate(preset('davis346_paper', duration_s=1.0, seed=2)).events
    keep = np.arange(len(events)) % 400 == 0            # a very sparse stream
    sparse = events.select(keep)
    cfg = Ibec3Config()
    session = CalibrationSession(cfg, 346, 260)
    for window in iter_windows(sparse, window_s=cfg.window_s, overlap=cfg.window_overlap):
        session.process(window)
    assert session.stats.rejections['too_few_events'] == session.stats.windows_processed
    hint = session_hints(session)[0]
    median = session.stats.median_window_events()
    import re
    suggested = float(re.search(r'window_s ([0-9.e+-]+) would hold enough', hint).group(1))
    assert suggested == pytest.approx(cfg.window_s * 1.5 * cfg.min_events / median, rel=0.05)
    assert suggested > 10 * cfg.window_s
