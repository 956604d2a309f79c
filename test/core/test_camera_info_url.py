"""Where the camera_info YAML goes (camera_info_manager's URLs and names) and how it is
written (permissions a driver can read)."""

import os
from pathlib import Path
import stat

import numpy as np
import pytest

from ibec3_ros.config import Ibec3Config
from ibec3_ros.core.camera import CameraModel
from ibec3_ros.core.camera_info import (DEFAULT_CAMERA_INFO_URL, CameraInfo, read_camera_info,
                                        resolve_url, write_camera_info)
from ibec3_ros.errors import CameraInfoError, ConfigError


@pytest.fixture
def ros_home(tmp_path, monkeypatch):
    home = tmp_path / 'ros_home'
    monkeypatch.setenv('ROS_HOME', str(home))
    return home


def test_default_url_is_where_camera_info_manager_looks(ros_home):
    assert resolve_url('', 'davis346') == ros_home / 'camera_info' / 'davis346.yaml'
    assert resolve_url(DEFAULT_CAMERA_INFO_URL, 'davis346') == resolve_url('', 'davis346')


def test_ros_home_defaults_to_dot_ros(monkeypatch):
    monkeypatch.delenv('ROS_HOME', raising=False)
    assert resolve_url('file://${ROS_HOME}/x.yaml', 'c') == Path.home() / '.ros' / 'x.yaml'


def test_file_and_package_urls(ros_home, tmp_path):
    assert resolve_url(f'file://{tmp_path}/cams/${{NAME}}_left.yaml', 'cam_1') == \
        tmp_path / 'cams' / 'cam_1_left.yaml'
    shares = {'my_robot': str(tmp_path / 'share' / 'my_robot')}
    got = resolve_url('package://my_robot/calib/${NAME}.yaml', 'dvs', package_share=shares.get)
    assert got == tmp_path / 'share' / 'my_robot' / 'calib' / 'dvs.yaml'


@pytest.mark.parametrize('url, match', [
    ('http://example.com/cam.yaml', 'file:// or package://'),
    ('/abs/but/no/scheme.yaml', 'file:// or package://'),
    ('file://relative/cam.yaml', 'absolute'),
    ('package://only_a_package', 'PACKAGE/PATH'),
    ('package://no_such_pkg/cam.yaml', 'not found')])
def test_bad_urls_are_clear_errors(url, match, ros_home):
    def share(name):
        raise LookupError(f'package {name!r} not found')
    with pytest.raises(CameraInfoError, match=match):
        resolve_url(url, 'cam', package_share=share)


@pytest.mark.parametrize('name', ['my-cam', 'cam/left', 'cam left', '', 'kamera_ä', 'cam\n'])
def test_camera_names_follow_camera_info_managers_rule(name):
    with pytest.raises(CameraInfoError, match='letters, digits and _'):
        resolve_url('', name)
    with pytest.raises(ConfigError, match='camera_name'):
        Ibec3Config(camera_name=name)


def test_config_refuses_other_url_schemes():
    with pytest.raises(ConfigError, match='camera_info_url'):
        Ibec3Config(camera_info_url='ftp://x/y.yaml')
    assert Ibec3Config(camera_info_url='package://p/c.yaml').camera_info_url.startswith('pack')


@pytest.mark.parametrize('umask', [0o022, 0o027, 0o077])
def test_written_file_is_readable_as_the_umask_allows(tmp_path, umask):
    camera = CameraModel(346, 260, np.array([[290., 0, 170], [0, 290, 130], [0, 0, 1]]),
                         np.zeros(5), 'plumb_bob')
    old = os.umask(umask)
    try:
        path = write_camera_info(tmp_path / f'u{umask:o}' / 'cam.yaml',
                                 CameraInfo.from_camera(camera, 'cam'))
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask
    assert read_camera_info(path).camera.fx == pytest.approx(290.0)
    assert [p.name for p in path.parent.iterdir()] == ['cam.yaml']   # no temporary left
