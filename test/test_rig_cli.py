"""A rig through the command line (``ibec3 simulate --rig``, ``ibec3 calibrate --rig``)
and live: the rig's event streams pushed into a :class:`~ibec3_ros.live_rig.LiveRig`, and
played into the node (``event_topics``) over DDS on loopback."""

import json
import subprocess
import time

import cv2
import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from conftest import PLAY_RATE, check_calibration_archive, helper, play
from ibec3_ros.core.camera_info import read_camera_info
from ibec3_ros.core.events import EventBatch
from ibec3_ros.io.bag import iter_event_batches, open_bag, bag_topics, find_event_topic, \
    write_event_bag
from ibec3_ros.io.cdr import EVENT_PACKET
from ibec3_ros.resources import executable

IBEC3 = [executable('ibec3')]


def run(*args, timeout=600):
    return subprocess.run(IBEC3 + [str(a) for a in args], capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope='module')
def rig_bag(tmp_path_factory):
    """3 s of a DAVIS240 pair (10 cm, 3 degrees) and a QVGA frame camera between them,
    the clocks of the right camera and of the frame camera 4 ms ahead of the left's."""
    out = tmp_path_factory.mktemp('rig') / 'rig'
    done = run('simulate', '--rig', 'davis240_rig', '--seconds', 3, '--seed', 2,
               '--clock-offset', 0.004, '--type', 'packet', '--storage', 'mcap', '-o', out)
    assert done.returncode == 0, done.stderr
    return out


def truth(bag, name):
    return yaml.safe_load((bag / f'ground_truth_{name}.yaml').read_text())['simulation']


def test_a_simulated_rig_calibrates_with_its_extrinsics_and_clock_offsets(rig_bag, tmp_path):
    out = run('calibrate', rig_bag, '--rig', '--image-topic', '/frame0/image_raw',
              '--board', '8x6', '--square', '0.03', '-o', tmp_path / 'rig', '--json',
              '--no-progress', '--report', tmp_path / 'report.png', '--save', tmp_path / 'data')
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert [c['name'] for c in summary['cameras']] == ['cam0', 'cam1', 'frame0']
    for camera in summary['cameras']:
        archived = check_calibration_archive(tmp_path / 'data' / camera['name']
                                             / 'calibrationdata.tar.gz',
                                             tmp_path / 'rig' / f'{camera["name"]}.yaml')
        assert archived['views'] == camera['views'] >= 10
        assert (tmp_path / f'report_{camera["name"]}.png').read_bytes()[:4] == b'\x89PNG'
    for camera in summary['cameras'][1:]:
        expected = truth(rig_bag, camera['name'])
        R_true = np.array(expected['R_cn_c0']).reshape(3, 3)
        R = np.array(camera['rig']['R_cn_c0'])
        # Loose bounds (3 s, a dozen shared instants, small sensors): a broken fit is off
        # by degrees, centimetres and milliseconds; the benchmark measures the figures.
        assert np.degrees(Rotation.from_matrix(R @ R_true.T).magnitude()) < 0.5
        assert np.linalg.norm(np.array(camera['rig']['t_cn_c0_m'])
                              - expected['t_cn_c0_m']) < 0.01
        assert abs(camera['rig']['time_offset_s'] - 0.004) < 0.001
        assert camera['rig']['std_time_offset_s'] > 0
        assert max(camera['rig']['std_rotation_deg']) > 0
    for pair in summary['pairs'].values():
        assert pair['corners'] > 100 and pair['epipolar_median_px'] < 0.4
    # The pair's IWEs rectified side by side (one row of two 240x180 images per instant).
    rectified = cv2.imread(summary['pairs']['cam0-cam1']['rectified'])
    assert rectified.shape[1] == 480 and rectified.shape[0] > 180
    assert 'rectified' not in summary['pairs']['cam0-frame0']   # not a stereo pair
    # The first two cameras are a stereo pair: R and P of its rectification in their
    # YAMLs as camera_calibration's stereo mode writes them (P of the second holds
    # -fx' B); the frame camera keeps monocular ones; camchain.yaml has every camera
    # (T_cn_cnm1: each camera from the one before it).
    infos = [read_camera_info(tmp_path / 'rig' / f'{c["name"]}.yaml')
             for c in summary['cameras']]
    assert [i.camera.size for i in infos] == [(240, 180), (240, 180), (320, 240)]
    assert infos[0].camera.fx == pytest.approx(summary['cameras'][0]['fx'])
    R1 = np.array(summary['cameras'][1]['rig']['R_cn_c0'])
    baseline = summary['cameras'][1]['rig']['baseline_m']
    assert baseline == pytest.approx(0.1, rel=0.05)
    assert infos[1].P[0, 3] == pytest.approx(-infos[1].P[0, 0] * baseline, rel=1e-3)
    assert infos[0].P[0, 3] == 0 and np.allclose(infos[1].R @ R1, infos[0].R, atol=1e-6)
    assert np.array_equal(infos[2].R, np.eye(3))
    chain = yaml.safe_load((tmp_path / 'rig' / 'camchain.yaml').read_text())
    assert [chain[f'cam{k}']['rostopic'] for k in range(3)] == [
        '/cam0/events', '/cam1/events', '/frame0/image_raw']
    T = [np.eye(4)] + [np.vstack([np.hstack([np.array(c['rig']['R_cn_c0']),
                                             np.array(c['rig']['t_cn_c0_m'])[:, None]]),
                                  [0, 0, 0, 1]]) for c in summary['cameras'][1:]]
    assert np.allclose(np.array(chain['cam2']['T_cn_cnm1']), T[2] @ np.linalg.inv(T[1]),
                       atol=1e-9)
    # rig.yaml: every camera's pose from the first and its clock, whatever its lens.
    poses = yaml.safe_load((tmp_path / 'rig' / 'rig.yaml').read_text())
    assert summary['rig_yaml'] == str(tmp_path / 'rig' / 'rig.yaml')
    for k, camera in enumerate(summary['cameras']):
        entry = poses[f'cam{k}']
        assert entry['camera_name'] == camera['name'] and entry['rostopic'] == chain[
            f'cam{k}']['rostopic']
        assert np.allclose(entry['T_cn_c0'], T[k], atol=1e-12)
        assert entry['time_offset_s'] == camera['rig']['time_offset_s']
        assert entry['std_rotation_deg'] == camera['rig']['std_rotation_deg']


def test_rig_inputs_are_checked(rig_bag, tmp_path):
    out = run('calibrate', rig_bag, '--rig', '--camera-name', 'only_one', '-o', tmp_path / 'r')
    assert out.returncode == 2 and 'camera names' in out.stderr
    out = run('calibrate', rig_bag, '--topic', '/cam0/events', '--topic', '/nowhere',
              '-o', tmp_path / 'r')
    assert out.returncode == 2 and '/nowhere' in out.stderr
    out = run('calibrate', rig_bag, '--rig', '-o', tmp_path / 'cam.yaml')
    assert out.returncode == 2 and 'folder' in out.stderr
    out = run('calibrate', rig_bag, '--rig', '--image-topic', '/cam0/events', '-o',
              tmp_path / 'r')
    assert out.returncode == 2 and 'sensor_msgs/msg/Image' in out.stderr
    # One camera from the rig's bag needs its topic named.
    out = run('calibrate', rig_bag, '-o', tmp_path / 'cam.yaml')
    assert out.returncode == 2 and '--topic' in out.stderr


def test_a_bag_of_several_streams_keeps_each_stream(tmp_path):
    rng = np.random.default_rng(0)

    def stream(n, width, height, t0_ns):
        t = np.sort(np.round(rng.uniform(0, 0.5, n), 6))   # the encoding's microseconds
        return EventBatch.from_arrays(rng.integers(0, width, n).astype(np.uint16),
                                      rng.integers(0, height, n).astype(np.uint16),
                                      t0_ns + np.round(t * 1e9).astype(np.int64),
                                      rng.choice(np.array([-1, 1], np.int8), n),
                                      width=width, height=height, t0_ns=t0_ns)
    streams = {'/a/events': stream(5000, 346, 260, 10**18),
               '/b/events': stream(3000, 240, 180, 10**18 + 3_000_000)}
    bag = write_event_bag(tmp_path / 'two', streams, msgtype=EVENT_PACKET, storage='mcap')
    reader = open_bag(bag)
    try:
        assert [t.name for t in bag_topics(reader)] == sorted(streams)
        for name, events in streams.items():
            batches = list(iter_event_batches(reader, find_event_topic(reader, name)))
            got_t = np.concatenate([b.t0_ns + np.round(b.t * 1e9).astype(np.int64)
                                    for b in batches])
            want_t = events.t0_ns + np.round(events.t * 1e9).astype(np.int64)
            assert np.array_equal(got_t, want_t)
            assert np.array_equal(np.concatenate([b.x for b in batches]), events.x)
            assert {(b.width, b.height) for b in batches} == {(events.width, events.height)}
    finally:
        reader.close()


EVENT_TOPICS = ['/cam0/events', '/cam1/events']


def check_live_rig(paths, truth_of):
    """The live rig's YAMLs: the pair's rectification (P of the second holds -fx' B), its
    pose loosely (3 s of a DAVIS240 pair), camchain.yaml beside the first."""
    infos = [read_camera_info(path) for path in paths]
    assert [i.camera.size for i in infos] == [(240, 180), (240, 180)]
    chain = yaml.safe_load((paths[0].parent / 'camchain.yaml').read_text())
    assert [chain[f'cam{k}']['rostopic'] for k in range(2)] == EVENT_TOPICS
    T = np.array(chain['cam1']['T_cn_cnm1'])
    expected = truth_of('cam1')
    R_true = np.array(expected['R_cn_c0']).reshape(3, 3)
    assert np.degrees(Rotation.from_matrix(T[:3, :3] @ R_true.T).magnitude()) < 0.5
    assert np.linalg.norm(T[:3, 3] - expected['t_cn_c0_m']) < 0.01
    baseline = np.linalg.norm(T[:3, 3])
    assert infos[1].P[0, 3] == pytest.approx(-infos[1].P[0, 0] * baseline, rel=0.01)
    assert infos[0].P[0, 3] == 0
    poses = yaml.safe_load((paths[0].parent / 'rig.yaml').read_text())
    assert np.allclose(poses['cam1']['T_cn_c0'], T, atol=1e-12)
    assert [poses[f'cam{k}']['rostopic'] for k in range(2)] == EVENT_TOPICS


def test_a_rig_calibrated_live_from_its_messages(rig_bag, tmp_path):
    """Both event streams handed to a LiveRig message by message in the order they were
    recorded, as two subscriptions would: the same windows, one grid, the rig."""
    from ibec3_ros.config import Ibec3Config
    from ibec3_ros.live_rig import LiveRig, replay_bag
    rig = LiveRig(Ibec3Config(), ['cam0', 'cam1'], EVENT_TOPICS)
    replay_bag(rig, rig_bag, EVENT_TOPICS)
    feeders = rig.feeders
    assert all(f.counters().windows_dropped == 0 for f in feeders)
    # One grid: the windows of both cameras start at the same times.
    cut = [f.driver.cutter for f in feeders]
    assert cut[0].origin_ns == cut[1].origin_ns is not None
    reports = rig.status()
    assert len(reports) == 3 and reports[2].ready, reports[2]
    assert int(dict(reports[2].values)['instants_shared']) == rig.shared_instants() >= 5
    paths = [tmp_path / 'camera_info' / f'cam{k}.yaml' for k in range(2)]
    # A folder where rig.yaml goes: the calibration fails, and no file is touched.
    (tmp_path / 'camera_info' / 'rig.yaml').mkdir(parents=True)
    failed = rig.calibrate(paths)
    assert not failed.success and 'nothing written' in failed.message, failed.message
    assert [p.name for p in (tmp_path / 'camera_info').iterdir()] == ['rig.yaml']
    (tmp_path / 'camera_info' / 'rig.yaml').rmdir()
    outcome = rig.calibrate(paths)
    assert outcome.success, outcome.message
    assert 'cam1 from cam0: baseline' in outcome.message and 'camchain.yaml' in outcome.message
    check_live_rig(paths, lambda name: truth(rig_bag, name))
    saved = rig.save(paths)
    assert saved.success, saved.message
    for k in range(2):
        check_calibration_archive(tmp_path / 'camera_info' / f'calibrationdata_cam{k}.tar.gz')
    rig.reset()
    assert rig.shared_instants() == 0


def test_an_event_and_a_frame_camera_calibrated_live_from_their_messages(rig_bag, tmp_path):
    """The rig's first event camera and its frame camera (4 ms ahead) handed to a LiveRig
    message by message in recorded order, as an event and an image subscription would:
    the frames' boards found in their own step, each frame paired with the event
    camera's window cut centred on it, the extrinsics and the clock offset fitted."""
    from ibec3_ros.config import Ibec3Config
    from ibec3_ros.live_rig import LiveRig, replay_bag
    topics = [EVENT_TOPICS[0], '/frame0/image_raw']
    rig = LiveRig(Ibec3Config(), ['cam0', 'frame0'], topics, frame_cameras=1)
    replay_bag(rig, rig_bag, topics)
    frames = rig.frames[0]
    assert frames.frames_received > 40 and frames.frames_refused == 0
    assert len(frames.detected) >= 10 and frames.session.stats.windows_accepted == len(
        frames.detected)
    reports = rig.status()
    assert len(reports) == 3 and reports[1].ready, reports[1]
    assert dict(reports[1].values)['frames_detected'] == str(len(frames.detected))
    shared = rig.shared_instants()
    assert shared >= 5 and reports[2].ready
    # Every pair: a frame and the event camera's window centred on its stamp, cut for
    # it (counted), none of them missed: the events are kept long enough.
    for stamp, window in rig._frame_pairs[0].items():
        assert window.t_ref_ns == stamp
    counters = rig.feeders[0].counters()
    assert counters.windows_at_asked == len(frames.detected)
    assert counters.windows_at_missed == 0
    paths = [tmp_path / 'camera_info' / f'{name}.yaml' for name in ('cam0', 'frame0')]
    outcome = rig.calibrate(paths)
    assert outcome.success, outcome.message
    assert 'frame0 from cam0: baseline' in outcome.message
    chain = yaml.safe_load((paths[0].parent / 'camchain.yaml').read_text())
    assert [chain[f'cam{k}']['rostopic'] for k in range(2)] == topics
    T = np.array(chain['cam1']['T_cn_cnm1'])
    expected = truth(rig_bag, 'frame0')
    R_true = np.array(expected['R_cn_c0']).reshape(3, 3)
    # Loose bounds, as offline (3 s, small sensors); the offset is the frame clock's
    # 4 ms, fitted from the frames' corner velocities.
    assert np.degrees(Rotation.from_matrix(T[:3, :3] @ R_true.T).magnitude()) < 0.5
    assert np.linalg.norm(T[:3, 3] - expected['t_cn_c0_m']) < 0.01
    offset_ms = float(outcome.message.split('clock offset ')[1].split(' ms')[0])
    assert abs(offset_ms - 4.0) < 1.0
    size = (frames.session.width, frames.session.height)
    assert read_camera_info(paths[1]).camera.size == size == (320, 240)
    saved = rig.save(paths)
    assert saved.success, saved.message
    check_calibration_archive(tmp_path / 'camera_info' / 'calibrationdata_frame0.tar.gz')
    rig.reset()
    assert rig.shared_instants() == 0 and not frames.detected


def wait_until_processed(diagnostics, names, timeout_s=300.0):
    """Wait until every camera's status says no window waits and no new one came."""
    deadline = time.monotonic() + timeout_s
    last = None
    while time.monotonic() < deadline:
        statuses = {}
        for line in diagnostics.lines:
            if line.startswith('STATUS '):
                status = json.loads(line[len('STATUS '):])
                statuses[status['hardware_id']] = status['values']
        now = [(statuses.get(n, {}).get('windows_received'),
                statuses.get(n, {}).get('windows_pending')) for n in names]
        if all(r not in (None, '0') and p == '0' for r, p in now) and now == last:
            return
        last = now
        time.sleep(2.0)
    raise AssertionError(f'windows still waiting after {timeout_s} s: {last}')


def rig_node(processes, ros_home, *params):
    """``ibec3_node`` in /rig with a rig's parameters, camera_info under ``ros_home``. 3 s
    of waving: fewer views than a person would wait for; every window processed, however
    late (what is checked is the rig, not how fast this machine is: the benchmarks are)."""
    return processes([executable('ibec3_node'), '--ros-args', '-r', '__ns:=/rig', *params,
                      '-p', 'min_views:=6', '-p', 'ready_views:=6',
                      '-p', 'max_pending_windows:=1000'], env={'ROS_HOME': str(ros_home)})


def test_a_rig_through_the_node(processes, rig_bag, tmp_path):
    """``ros2 run ibec3_ros ibec3_node --ros-args -p event_topics:=[...]``, the bag's two
    event topics played together, ~/calibrate: both YAMLs where camera_info_manager
    looks, the second camera's result sent to its driver, /diagnostics per camera."""
    ros_home = tmp_path / 'ros_home'
    driver = processes(helper('set_camera_info_server.py', '/cam1/set_camera_info'))
    driver.wait_for('^ready', 30)
    node = rig_node(processes, ros_home, '-p', f'event_topics:=[{", ".join(EVENT_TOPICS)}]',
                    '-p', "set_camera_info_services:=['', /cam1/set_camera_info]")
    node.wait_for('waiting for events', 30)
    diagnostics = processes(helper('echo_status.py', '/diagnostics'))
    player = processes(play(rig_bag, '--topic', EVENT_TOPICS[0], '--topic', EVENT_TOPICS[1]))
    player.wait_for('^done', 3 / PLAY_RATE + 60)
    wait_until_processed(diagnostics, ['cam0', 'cam1'])
    calibrate = processes(helper('call_trigger.py', '/rig/ibec3/calibrate', 240))
    answer = json.loads(calibrate.wait_for('^RESULT ', 270).string[len('RESULT '):])
    assert answer['success'], answer['message'] + node.output[-3000:]
    assert '/cam1/set_camera_info: accepted' in answer['message']
    sent = json.loads(driver.wait_for('^CAMERA_INFO ', 10).string[len('CAMERA_INFO '):])
    assert sent['width'] == 240
    paths = [ros_home / 'camera_info' / f'cam{k}.yaml' for k in range(2)]
    check_live_rig(paths, lambda name: truth(rig_bag, name))
    statuses = {json.loads(line[len('STATUS '):])['name'] for line in diagnostics.lines
                if line.startswith('STATUS ')}
    assert {f'rig/ibec3: event camera calibration ({name})'
            for name in ('cam0', 'cam1', 'rig')} <= statuses
    assert 'Traceback' not in node.output


def test_an_event_and_a_frame_camera_through_the_node(processes, rig_bag, tmp_path):
    """``-p event_topic:=/cam0/events -p image_topics:=[/frame0/image_raw]``: the bag's
    event topic and its frames played together (``ibec3 play``, the frames' stamps
    shifted with the events'), ~/calibrate: both YAMLs and camchain.yaml, the frame
    camera's own /diagnostics status, its frames on ~/frame0/detections."""
    ros_home = tmp_path / 'ros_home'
    node = rig_node(processes, ros_home, '-p', f'event_topic:={EVENT_TOPICS[0]}',
                    '-p', 'image_topics:=[/frame0/image_raw]')
    node.wait_for('and frames on /frame0/image_raw', 30)
    diagnostics = processes(helper('echo_status.py', '/diagnostics'))
    shown = processes(helper('echo_images.py', 3 / PLAY_RATE + 20,
                             '/rig/ibec3/frame0/detections'))
    shown.wait_for('^ready', 30)
    player = processes(play(rig_bag, '--topic', EVENT_TOPICS[0], '--topic',
                            '/frame0/image_raw'))
    player.wait_for('^done', 3 / PLAY_RATE + 60)
    wait_until_processed(diagnostics, ['cam0'])
    deadline = time.monotonic() + 120      # and every frame (none dropped: see above)
    while time.monotonic() < deadline:
        frame_status = [json.loads(line[len('STATUS '):]) for line in diagnostics.lines
                        if line.startswith('STATUS ') and '(frame0)' in line]
        if frame_status and frame_status[-1]['values'].get('frames_pending') == '0':
            break
        time.sleep(0.5)
    assert frame_status[-1]['values']['frames_dropped'] == '0'
    calibrate = processes(helper('call_trigger.py', '/rig/ibec3/calibrate', 240))
    answer = json.loads(calibrate.wait_for('^RESULT ', 270).string[len('RESULT '):])
    assert answer['success'], answer['message'] + node.output[-3000:]
    assert 'frame0 from cam0: baseline' in answer['message']
    folder = ros_home / 'camera_info'
    assert read_camera_info(folder / 'frame0.yaml').camera.size == (320, 240)
    assert read_camera_info(folder / 'cam0.yaml').camera.size == (240, 180)
    chain = yaml.safe_load((folder / 'camchain.yaml').read_text())
    assert chain['cam1']['rostopic'] == '/frame0/image_raw'
    frame_status = [json.loads(line[len('STATUS '):]) for line in diagnostics.lines
                    if line.startswith('STATUS ') and '(frame0)' in line]
    assert frame_status and int(frame_status[-1]['values']['frames_detected']) >= 10
    images = json.loads(shown.wait_for('^IMAGES ', 60).string[len('IMAGES '):])
    assert images['/rig/ibec3/frame0/detections']['count'] > 0
    assert images['/rig/ibec3/frame0/detections']['size'][:2] == [320, 240]
    assert 'Traceback' not in node.output


def test_only_a_placed_partial_view_is_a_rig_view():
    from dataclasses import replace
    from ibec3_ros.core.corners import BoardDetection
    from ibec3_ros.core.motion import MotionFit
    from ibec3_ros.core.pipeline import WindowResult
    from ibec3_ros.offline_rig import rig_window
    corners = np.arange(96, dtype=float).reshape(48, 2)
    whole = BoardDetection(corners, 8, 6, 10.0, 0.0, 0.0, 0.0, 1.0, np.array([1.0, 0.0]),
                           np.array([0.0, 1.0]))
    motion = MotionFit(np.array([300.0, 200.0]), 2.0, 1.0, 10, 1000)
    result = WindowResult(index=3, t_ref_ns=0, n_events=1000, detection=whole, motion=motion)
    assert rig_window(result)
    # A block numbered from the board's first corner: its place unknown, no rig view;
    # placed on the board (by the track from the window before), one.
    part = replace(whole, corners=np.where(np.arange(48)[:, None] < 24, corners, np.nan),
                   placed=False)
    assert not rig_window(replace(result, detection=part))
    assert rig_window(replace(result, detection=replace(part, placed=True)))
    assert not rig_window(replace(result, reason='blurry'))
