"""The live node, several processes, DDS on loopback: a simulated bag played into it in
real time, calibrated by a Trigger client, with both message types and with bad input."""

import json
import time

import numpy as np
import pytest

from ibec3_ros.resources import executable
from conftest import PLAY_RATE, SIM_SECONDS, helper, play
from ibec3_ros.core.camera import ray_error
from ibec3_ros.core.camera_info import read_camera_info

NODE = [executable('ibec3_node')]
# 8 s of simulation give a few dozen views; ask for fewer before calibrating.
VIEW_PARAMS = ['-p', 'min_views:=10', '-p', 'ready_views:=14']


def start_node(processes, ns, topic, output, extra=()):
    node = processes(NODE + ['--ros-args', '-r', f'__ns:=/{ns}', '-p', f'event_topic:={topic}',
                             '-p', f'camera_info_url:=file://{output}', *VIEW_PARAMS, *extra])
    node.wait_for('waiting for events', 30)
    return node


def call(processes, service):
    proc = processes(helper('call_trigger.py', service, 240))
    line = proc.wait_for('^RESULT ', 270)
    return json.loads(line.string[len('RESULT '):])


def last_status(processes, topic):
    proc = processes(helper('echo_status.py', topic, 1))
    proc.wait_for('^STATUS ', 20)
    return json.loads(proc.lines[-1][len('STATUS '):])


@pytest.mark.parametrize('kind', ['dvs', 'packet'])
def test_play_bag_into_node_and_calibrate(processes, sim_bags, sim_recording, tmp_path, kind):
    output = tmp_path / 'camera_info' / 'cam.yaml'
    topic = '/dvs/events' if kind == 'dvs' else '/event_camera/events'
    ns = f'live_{kind}'
    extra = []
    driver = None
    if kind == 'packet':  # also send the result to the driver, as camera_calibration does
        driver = processes(helper('set_camera_info_server.py', '/event_camera/set_camera_info'))
        driver.wait_for('^ready', 30)
        extra = ['-p', 'set_camera_info_service:=/event_camera/set_camera_info']
    start_node(processes, ns, topic, output, extra)
    early = call(processes, f'/{ns}/ibec3/calibrate')
    assert early['success'] is False and early['message']
    assert not output.exists()
    images = processes(helper('echo_images.py', 40, f'/{ns}/ibec3/iwe',
                              f'/{ns}/ibec3/detections'))
    images.wait_for('^ready', 20)
    player = processes(play(sim_bags[kind]))
    player.wait_for('^done', SIM_SECONDS / PLAY_RATE + 60)
    images.stop()
    seen = json.loads(images.wait_for('^IMAGES ', 10).string[len('IMAGES '):])
    iwe, det = seen[f'/{ns}/ibec3/iwe'], seen[f'/{ns}/ibec3/detections']
    assert iwe['count'] >= 10 and iwe['encoding'] == 'mono8' and iwe['size'][:2] == [346, 260]
    assert det['count'] > iwe['count'] and det['encoding'] == 'bgr8'
    assert det['size'][2] == 3 * det['size'][0] == det['size'][3] // det['size'][1]
    # frame_id as configured (the default); stamps in ROS time (the replay is re-stamped).
    assert iwe['frame_id'] == det['frame_id'] == 'camera'
    assert abs(iwe['stamp_s'] - time.time()) < 120
    status = last_status(processes, f'/{ns}/ibec3/status')
    values = status['values']
    # Every window cut is processed, dropped (the node keeps up by dropping, never by
    # falling behind), waiting, or in its one worker's hands; most are processed at this
    # replay speed.
    received, processed = int(values['windows_received']), int(values['windows_processed'])
    accounted = processed + int(values['windows_dropped']) + int(values['windows_pending'])
    assert 0 <= received - accounted <= 1, values
    assert received > 80 and processed > 30, values
    assert int(values['views_kept']) >= 10
    assert values['event_type'] == ('dvs_msgs/msg/EventArray' if kind == 'dvs'
                                    else 'event_camera_msgs/msg/EventPacket')
    first = call(processes, f'/{ns}/ibec3/calibrate')
    assert first['success'], first['message']
    assert str(output) in first['message'] and 'RMS' in first['message']
    est = read_camera_info(output).camera
    err = ray_error(sim_recording.camera, est, step_px=4)
    assert np.all(np.abs(err.focal_error_pct) < 3.0), err
    assert err.principal_point_error_px < 8.0, err
    if driver is not None:
        assert 'set_camera_info: accepted' in first['message']
        sent = json.loads(driver.wait_for('^CAMERA_INFO ', 10).string[len('CAMERA_INFO '):])
        assert sent['k'][0] == pytest.approx(est.fx) and sent['width'] == 346
    second = call(processes, f'/{ns}/ibec3/calibrate')
    assert second['success']
    backup = output.with_name(output.name + '.bak')
    assert backup.exists() and read_camera_info(backup).camera.fx == pytest.approx(est.fx)
    assert sorted(p.name for p in output.parent.iterdir()) == ['cam.yaml', 'cam.yaml.bak']


def test_bad_input_is_counted_and_good_data_still_calibrates(processes, sim_bags, tmp_path):
    output = tmp_path / 'bad' / 'cam.yaml'
    ns = 'bad_input'
    node = start_node(processes, ns, '/event_camera/events', output,
                      ['-p', 'event_type:=event_camera_msgs/msg/EventPacket'])
    bad = processes(helper('publish_bad.py', '/event_camera/events'))
    bad.wait_for('^done', 40)
    status = last_status(processes, f'/{ns}/ibec3/status')['values']
    assert int(status['bad_messages']) >= 2
    assert int(status['unknown_encoding']) >= 1
    assert int(status['events_dropped.outside_sensor']) >= 500
    assert int(status['time_resets']) + int(status['time_jumps']) >= 1
    player = processes(play(sim_bags['packet']))
    player.wait_for('^done', SIM_SECONDS / PLAY_RATE + 60)
    result = call(processes, f'/{ns}/ibec3/calibrate')
    assert result['success'], result['message']
    assert output.exists()
    assert node.popen.poll() is None
    assert 'Traceback' not in node.output


def test_parameters_change_at_run_time_within_their_ranges(processes, tmp_path):
    ns = 'params'
    start_node(processes, ns, '/nothing', tmp_path / 'c.yaml')
    proc = processes(helper('set_parameters.py', f'/{ns}/ibec3', 'min_views:=12',
                            'board_cols:=9', 'tau_spacing:=2.0', 'distortion_model:=equidistant'))
    line = proc.wait_for('^PARAMS ', 40)
    out = json.loads(line.string[len('PARAMS '):])
    verdict = {r['name']: r for r in out['results']}
    assert verdict['min_views']['successful']
    assert not verdict['board_cols']['successful']
    assert 'read-only' in verdict['board_cols']['reason']
    assert not verdict['tau_spacing']['successful']
    assert verdict['distortion_model']['successful']
    assert out['values'] == [12, 8, 0.1, 'equidistant']


def test_a_slow_driver_and_concurrent_calibrations_never_stall_the_node(processes, sim_bags,
                                                                        tmp_path):
    ns = 'slow'
    driver = processes(helper('set_camera_info_server.py', '/slow/set_camera_info', 8))
    driver.wait_for('^ready', 30)
    start_node(processes, ns, '/event_camera/events', tmp_path / 'c.yaml',
               ['-p', 'set_camera_info_service:=/slow/set_camera_info', '-p', 'min_views:=6',
                '-p', 'ready_views:=6'])
    player = processes(play(sim_bags['packet']))
    player.wait_for('^done', SIM_SECONDS / PLAY_RATE + 60)
    status = processes(helper('echo_status.py', f'/{ns}/ibec3/status'))
    status.wait_for('^STATUS ', 20)
    start = time.monotonic()
    calls = [processes(helper('call_trigger.py', f'/{ns}/ibec3/calibrate', 60))
             for _ in range(2)]
    results = [json.loads(c.wait_for('^RESULT ', 90).string[len('RESULT '):]) for c in calls]
    end = time.monotonic()
    ok = [r for r in results if r['success']]
    busy = [r for r in results if not r['success']]
    assert len(ok) == 1 and 'did not answer within' in ok[0]['message'], results
    assert len(busy) == 1 and 'already running' in busy[0]['message'], results
    # The status timer kept its 2 Hz while a calibration waited for the slow driver.
    stamps = [json.loads(ln[len('STATUS '):])['t'] for ln in status.lines
              if ln.startswith('STATUS ')]
    during = [t for t in stamps if start + 1.0 <= t <= end]
    assert end - start > 3.0
    assert len(during) >= 0.6 * 2 * (end - start - 1.0), (len(during), end - start)
