"""A flashing board and recordings that are not bags, as a user meets them: the twelve real
DVS128 recordings calibrated from the command line and through the live node, several
inputs at once, inputs of no supported kind, and the page that flashes a board."""

import json
import os
import shutil
import subprocess
import tempfile

import cv2
import numpy as np
import pytest

from conftest import helper, python
from ibec3_ros.core.camera_info import read_camera_info
from ibec3_ros.resources import executable

IBEC3 = [executable('ibec3')]
# The recordings' own reference calibration (their README).
REFERENCE = {'fx': 91.16, 'fy': 91.25, 'cx': 66.96, 'cy': 67.58}


def run(*args, timeout=300):
    return subprocess.run(IBEC3 + [str(a) for a in args], capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope='module')
def flashing_files(shared_data):
    files = sorted((shared_data / 'real_dvs128_flashing').glob('*.aedat'))
    assert len(files) == 12
    return files


def check_reference(fx, fy, cx, cy):
    assert abs(fx / REFERENCE['fx'] - 1) < 0.015 and abs(fy / REFERENCE['fy'] - 1) < 0.015
    assert ((cx - REFERENCE['cx']) ** 2 + (cy - REFERENCE['cy']) ** 2) ** 0.5 < 1.5


def test_calibrate_twelve_flashing_recordings(flashing_files, tmp_path):
    """Fully automatic (target_motion auto): one view per recording."""
    out = run('calibrate', *flashing_files, '--board', '8x4', '--square', '0.0055', '-o',
              tmp_path / 'dvs128.yaml', '--json', '--save', tmp_path)
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary['views'] >= 10 and summary['views_used'] >= 10
    check_reference(summary['fx'], summary['fy'], summary['cx'], summary['cy'])
    assert summary['rms_px'] < 0.3
    # The screen's toggles are periodic, with harmonics at 60 and 120 Hz: not lamp flicker.
    assert summary['flicker'] == {'windows': 0, 'events_removed': 0}
    assert [i['kind'] for i in summary['inputs']] == ['aedat2'] * 12
    assert sum(i['views_added'] for i in summary['inputs']) == summary['views']
    camera = read_camera_info(tmp_path / 'dvs128.yaml').camera
    assert (camera.width, camera.height) == (128, 128)
    assert (tmp_path / 'calibrationdata.tar.gz').stat().st_size > 1000


def test_moving_mode_says_why_and_what_to_do(flashing_files):
    out = run('calibrate', *flashing_files[:3], '--board', '8x4', '--square', '0.0055',
              '--target-motion', 'moving', '--json')
    assert out.returncode == 2
    failure = json.loads(out.stdout)
    assert failure['views'] == 0 and failure['windows'] > 10
    assert failure['rejections'].get('slow_motion', 0) + failure['rejections'].get(
        'no_motion_gain', 0) + failure['rejections'].get('blurry', 0) > 0
    assert len(failure['inputs']) == 3
    text = run('calibrate', *flashing_files[:3], '--board', '8x4', '--target-motion',
               'moving')
    assert text.returncode == 2 and 'hint:' in text.stderr


def test_info_of_several_inputs(flashing_files, sim_bags):
    out = run('info', flashing_files[0], sim_bags['dvs'], '--json')
    assert out.returncode == 0, out.stderr
    first, second = json.loads(out.stdout)['inputs']
    assert first['kind'] == 'aedat2' and (first['width'], first['height']) == (128, 128)
    assert first['events'] > 100000 and 0 < first['on_events'] < first['events']
    assert second['kind'] == 'rosbag2' and second['event_topics'][0]['events'] > 0
    text = run('info', flashing_files[0])
    assert text.returncode == 0 and 'jAER AER-DAT2.0' in text.stdout


def test_inputs_of_no_supported_kind_or_two_cameras(flashing_files, sim_bags, tmp_path):
    bad = tmp_path / 'board.png'
    bad.write_bytes(b'\x89PNG\r\n\x1a\n' + bytes(64))
    for command in ('calibrate', 'info', 'play'):
        out = run(command, flashing_files[0], bad)
        assert out.returncode == 2, (command, out.stderr)
        assert 'Traceback' not in out.stderr and 'AEDAT4' in out.stderr
        assert 'Prophesee' in out.stderr and 'HDF5' in out.stderr
    # Damaged files of a supported kind: named, exit 2, no traceback.
    h5 = tmp_path / 'cut.h5'
    h5.write_bytes(b'\x89HDF\r\n\x1a\n' + bytes(100))
    aedat = tmp_path / 'cut.aedat'
    aedat.write_bytes(b'#!AER-DAT2.0\r\n#' + b'x' * 5000)
    for damaged in (h5, aedat):
        out = run('info', damaged)
        assert out.returncode == 2 and 'Traceback' not in out.stderr, out.stderr
        assert str(damaged) in out.stderr
    mixed = run('calibrate', flashing_files[0], sim_bags['dvs'], '--board', '8x4')
    assert mixed.returncode == 2 and 'one camera per calibration' in mixed.stderr


def _browser():
    """Headless chromium's command (None without it) and a page screenshot helper."""
    chromium = shutil.which('chromium') or shutil.which('chromium-browser')
    flags = ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
             '--disable-background-networking', '--disable-component-update',
             '--disable-sync', '--window-size=1280,800']

    def browse(*args):
        with tempfile.TemporaryDirectory() as profile:
            return subprocess.run([chromium, *flags, f'--user-data-dir={profile}', *args],
                                  capture_output=True, text=True, timeout=120)
    return chromium, browse


@pytest.mark.parametrize('board_type', ['charuco', 'aprilgrid'])
def test_marker_board_pages(tmp_path, board_type):
    """``ibec3 pattern --flashing`` for marker boards: the held page shows the board as
    printed, every marker read by OpenCV at its ID (an AprilGrid's tag 0 at the bottom
    left, as Kalibr prints it)."""
    from ibec3_ros.core.markers import AprilGridSpec, CharucoSpec, read_aprilgrid, read_charuco
    page = tmp_path / 'page.html'
    out = run('pattern', '--board-type', board_type, '--board', '6x4', '--square', '0.04',
              '--flashing', '-o', page)
    assert out.returncode == 0, out.stderr
    text = page.read_text()
    assert '"board_svg"' in text and '<script src' not in text
    chromium, browse = _browser()
    if chromium is None:
        pytest.skip('no Debian chromium here (apt-get install chromium): the page is not '
                    'rendered')
    shot = tmp_path / 'shot.png'
    browse('--virtual-time-budget=2000', f'--screenshot={shot}', page.as_uri() + '?hold=1')
    image = cv2.imread(str(shot), cv2.IMREAD_GRAYSCALE)
    if board_type == 'aprilgrid':
        reading = read_aprilgrid(image, AprilGridSpec(6, 4, 0.04), scale=1)
        assert sorted(reading.marker_ids) == list(range(24))
        grid = reading.corners.reshape(8, 12, 2)
        assert (grid[0, :, 1] > grid[-1, :, 1]).all()       # row 0 at the bottom
        assert (grid[:, 0, 0] < grid[:, -1, 0]).all()       # column 0 on the left
    else:
        reading = read_charuco(image, CharucoSpec(6, 4, 0.04, 0.03), scale=1)
        assert sorted(reading.marker_ids) == list(range(17))
        assert np.isfinite(reading.corners).all()


def test_pattern_page(tmp_path):
    out = run('pattern', '--board', '9x6', '--rate', '30', '-o', tmp_path / 'board.html')
    assert out.returncode == 0, out.stderr
    page = (tmp_path / 'board.html').read_text()
    assert '"cols": 9' in page and '"rows": 6' in page and 'requestAnimationFrame' in page
    assert '<script src' not in page and 'http' not in page.split('<script>')[1]  # self-contained
    assert run('pattern', '--rate', '0', '-o', tmp_path / 'x.html').returncode == 2
    chromium, browse = _browser()
    if chromium is None:
        pytest.skip("no Debian chromium here (apt-get install chromium): the page's "
                    'rendering and flashing are not checked')
    url = (tmp_path / 'board.html').as_uri()
    # Flashing: the page counts its toggles as it runs. Headless chromium under load now
    # and then runs no animation frame at all within its virtual time (seen once in a CI
    # run beside a benchmark; the same page toggled on every try alone): up to 3 tries.
    for _ in range(3):
        dom = browse('--virtual-time-budget=3000', '--dump-dom', url).stdout
        body = dom[dom.index('<body'):dom.index('>', dom.index('<body'))]
        attributes = dict(part.split('=', 1) for part in body.split()[1:])
        if int(attributes['data-toggles'].strip('"')) >= 1:
            break
    assert int(attributes['data-toggles'].strip('"')) >= 1, body
    assert float(attributes['data-rate-hz'].strip('"')) > 0
    # Rendering: the held board is a checkerboard OpenCV finds, 9x6 inner corners.
    shot = tmp_path / 'shot.png'
    browse(f'--screenshot={shot}', url + '?hold=1')
    image = cv2.imread(str(shot), cv2.IMREAD_GRAYSCALE)
    found, corners = cv2.findChessboardCornersSB(image, (9, 6))
    assert found, 'the page shows no 9x6 checkerboard'


def test_live_node_calibrates_the_recordings_replayed(processes, flashing_files, tmp_path):
    """The twelve recordings replayed as dvs_msgs, one pose after the other with 0.5 s
    between them (a person moving the camera), into the node; then ~/calibrate."""
    ros_home = tmp_path / 'ros_home'
    node = processes([executable('ibec3_node'), '--ros-args', '-r', '__ns:=/flash',
                      '-p', 'event_topic:=/dvs/events', '-p', 'board_cols:=8',
                      '-p', 'board_rows:=4', '-p', 'square_size_m:=0.0055',
                      '-p', 'camera_name:=dvs128'],
                     env={'ROS_HOME': str(ros_home)})
    node.wait_for('waiting for events', 30)
    player = processes(python('-m', 'ibec3_ros.cli', 'play', *flashing_files, '--gap', '0.5'))
    player.wait_for('^done', 120)
    status = processes(helper('echo_status.py', '/flash/ibec3/status', 1))
    status.wait_for('^STATUS ', 20)
    values = json.loads(status.lines[-1][len('STATUS '):])['values']
    assert int(values['views_kept']) >= 10, values
    assert values['flicker_windows'] == '0', values   # the screen is not a lamp
    calibrate = processes(helper('call_trigger.py', '/flash/ibec3/calibrate', 120))
    answer = json.loads(calibrate.wait_for('^RESULT ', 150).string[len('RESULT '):])
    assert answer['success'], answer['message']
    camera = read_camera_info(ros_home / 'camera_info' / 'dvs128.yaml').camera
    check_reference(camera.fx, camera.fy, camera.cx, camera.cy)
    assert os.path.getsize(ros_home / 'camera_info' / 'dvs128.yaml') > 100
