"""The whole live flow as a user meets it, in separate processes on loopback: a 14 s
recording of a waved board replayed at its recorded timing, ``/ibec3/calibrate`` called
before the coverage bars are full and before ``ready_views``, the YAML written where
camera_info_manager looks, ``/diagnostics`` received as rqt's Runtime Monitor would, and
``~/save``'s archive complete."""

import json
import os
import stat
import time

import pytest

from conftest import PLAY_RATE, check_calibration_archive, helper, play
from ibec3_ros.config import Ibec3Config
from ibec3_ros.core.camera_info import read_camera_info
from ibec3_ros.resources import executable

SECONDS = 10.0


@pytest.fixture(scope='module')
def waved_bag(tmp_path_factory):
    """10 s of hand-waving in front of a DAVIS346, as the libcaer driver records it: a
    person who keeps the board near the middle and tilts it little, so that the bars stay
    short of full (66 views offline, bars 0.81-0.91, short of ready_views' 80; at
    camera_calibration's coverage distance of 0.2, 26 views; the default waving fills the
    bars within 14 s)."""
    from ibec3_ros.sim import MotionSpec, preset, simulate
    from ibec3_ros.io.bag import write_event_bag
    from ibec3_ros.io.cdr import EVENT_PACKET
    motion = MotionSpec(sweep=0.45, distance_m=(0.45, 0.6), tilt_deg=18.0)
    recording = simulate(preset('davis346_paper', duration_s=SECONDS, seed=11, motion=motion))
    bag = write_event_bag(tmp_path_factory.mktemp('flow') / 'waved', recording.events,
                          msgtype=EVENT_PACKET, encoding='libcaer_cmp',
                          topic='/event_camera/events', storage='mcap', overwrite=True)
    return bag, recording.camera


def test_calibrate_when_asked_with_diagnostics_and_saved_data(processes, waved_bag, tmp_path):
    bag, truth = waved_bag
    ros_home = tmp_path / 'ros_home'
    node = processes([executable('ibec3_node'), '--ros-args', '-r', '__ns:=/flow',
                      '-p', 'event_topic:=/event_camera/events',
                      '-p', 'camera_name:=davis346', '-p', 'frame_id:=davis_optical'],
                     env={'ROS_HOME': str(ros_home)})
    node.wait_for('waiting for events', 30)
    diagnostics = processes(helper('echo_status.py', '/diagnostics'))
    player = processes(play(bag))
    player.wait_for('^done', SECONDS / PLAY_RATE + 60)

    status = processes(helper('echo_status.py', '/flow/ibec3/status', 1))
    status.wait_for('^STATUS ', 20)
    values = json.loads(status.lines[-1][len('STATUS '):])['values']
    views = int(values['views_kept'])
    bars = [float(values[f'coverage.{name}']) for name in ('x', 'y', 'size', 'skew')]
    # The situation of the issue: enough views, but neither ready_views nor full bars.
    assert 10 <= views < Ibec3Config().ready_views and min(bars) < 1.0, values
    assert values['calibration_ready'] == 'true'

    calibrate = processes(helper('call_trigger.py', '/flow/ibec3/calibrate', 240))
    answer = json.loads(calibrate.wait_for('^RESULT ', 270).string[len('RESULT '):])
    assert answer['success'], answer['message']
    assert 'coverage incomplete' in answer['message']
    yaml_path = ros_home / 'camera_info' / 'davis346.yaml'
    assert str(yaml_path) in answer['message']
    camera = read_camera_info(yaml_path).camera
    assert abs(camera.fx / truth.fx - 1) < 0.02 and abs(camera.cx - truth.cx) < 5
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(yaml_path.stat().st_mode) == 0o666 & ~umask

    save = processes(helper('call_trigger.py', '/flow/ibec3/save', 240))
    saved = json.loads(save.wait_for('^RESULT ', 270).string[len('RESULT '):])
    assert saved['success'], saved['message']
    summary = check_calibration_archive(yaml_path.with_name('calibrationdata.tar.gz'),
                                        yaml_path)
    assert summary['views'] >= views and summary['camera_name'] == 'davis346'

    ours = [json.loads(line[len('STATUS '):]) for line in diagnostics.lines
            if line.startswith('STATUS ')]
    ours = [s for s in ours if s['name'] == 'flow/ibec3: event camera calibration']
    assert len(ours) >= 10, diagnostics.output[-2000:]
    last = ours[-1]
    assert last['hardware_id'] == 'davis346' and last['frame_id'] == 'davis_optical'
    assert abs(last['stamp_s'] - time.time()) < 30          # ROS time, not the sensor's
    assert last['level'] == 0 and 'views_kept' in last['values']
    assert 'Traceback' not in node.output
