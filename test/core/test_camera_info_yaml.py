"""camera_info YAML details a driver depends on: the number layout of
camera_calibration_parsers, the defaults of optional keys, the checks' messages, and the
writer's folders, backup and permissions."""

import os
from pathlib import Path

import numpy as np
import pytest

from ibec3_ros.core.camera import CameraModel
from ibec3_ros.core.camera_info import (CameraInfo, _umask, atomic_write_text, from_yaml,
                                        to_yaml, write_camera_info)
from ibec3_ros.errors import CameraInfoError

K = np.array([[292.0, 0, 163.0], [0, 293.0, 130.0], [0, 0, 1]])
MINIMAL = """image_width: 346
image_height: 260
camera_matrix: {rows: 3, cols: 3, data: [292, 0, 163, 0, 293, 130, 0, 0, 1]}
distortion_coefficients: {rows: 1, cols: 5, data: [-0.4, 0.2, 0, 0, 0]}
"""


def test_numbers_are_written_as_floats_the_parsers_read():
    camera = CameraModel(346, 260, K, np.array([-0.43, 1e-5, 0.0, 2.0, float('nan')]),
                         'plumb_bob')
    text = to_yaml(CameraInfo(camera, 'davis', np.eye(3), np.hstack([K, np.zeros((3, 1))])))
    assert 'data: [292.0, 0.0, 163.0, 0.0, 293.0, 130.0, 0.0, 0.0, 1.0]' in text
    assert 'data: [-0.43, 1e-05, 0.0, 2.0, nan]' in text
    assert 'data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]' in text
    back = from_yaml(text)
    assert back.camera.D.dtype == np.float64 and back.camera.K.dtype == np.float64


def test_optional_keys_take_the_drivers_defaults():
    info = from_yaml(MINIMAL)
    assert info.camera_name == 'camera'
    assert np.array_equal(info.R, np.eye(3))
    assert np.array_equal(info.P, np.hstack([K, np.zeros((3, 1))]))
    assert (info.camera.width, info.camera.height) == (346, 260)
    assert info.camera.K.dtype == np.float64


@pytest.mark.parametrize('text,message', [
    ('[1, 2]', 'camera_info must be a YAML mapping'),
    ('image_width: wide\nimage_height: 2', 'camera_info needs integer image_width and '
                                           'image_height'),
    (MINIMAL.replace('rows: 3, cols: 3, data: [292', 'rows: 1, cols: 9, data: [292'),
     'camera_info: camera_matrix must be 3x3'),
    (MINIMAL + 'projection_matrix: {rows: 3, cols: 3, data: [1, 0, 0, 0, 1, 0, 0, 0, 1]}',
     'camera_info: projection_matrix must be 3x4'),
    (MINIMAL + 'rectification_matrix: {rows: 1, cols: 1, data: [1]}',
     'camera_info: rectification_matrix must be 3x3'),
])
def test_messages_name_what_is_wrong(text, message):
    with pytest.raises(CameraInfoError) as err:
        from_yaml(text)
    assert str(err.value) == message


@pytest.mark.parametrize('name', ['', 'two words'])
def test_camera_names_must_be_one_word(name):
    info = from_yaml(MINIMAL)
    with pytest.raises(CameraInfoError) as err:
        to_yaml(CameraInfo(info.camera, name, info.R, info.P))
    assert str(err.value) == f'camera_name must be a non-empty word, got {name!r}'


def test_writer_makes_folders_keeps_backup_only_when_asked(tmp_path):
    info = from_yaml(MINIMAL)
    nested = tmp_path / 'a' / 'b' / 'camera.yaml'
    assert write_camera_info(nested, info) == nested and nested.exists()
    write_camera_info(nested, info)
    assert nested.with_name('camera.yaml.bak').read_text() == nested.read_text()
    plain = tmp_path / 'c' / 'note.txt'
    atomic_write_text(plain, 'one')
    atomic_write_text(plain, 'two', keep_backup=False)
    assert plain.read_text() == 'two' and not plain.with_name('note.txt.bak').exists()
    atomic_write_text(plain, 'ünï')
    assert plain.read_bytes() == 'ünï'.encode('utf-8')
    assert plain.with_name('note.txt.bak').read_text() == 'two'
    assert not [p for p in plain.parent.iterdir() if p.name.endswith('.tmp')]


def test_umask_read_from_proc_without_changing_it(tmp_path):
    old = os.umask(0o027)
    try:
        assert _umask() == 0o027
        status = tmp_path / 'status'
        status.write_text('Name:\tx\nUmask:\t0002\nState:\tR\n')
        assert _umask(status) == 0o002
        assert _umask(Path(tmp_path / 'missing')) == 0o027
        assert os.umask(0o027) == 0o027       # unchanged by the reads
    finally:
        os.umask(old)
