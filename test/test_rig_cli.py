"""A rig through the command line: ``ibec3 simulate --rig`` and ``ibec3 calibrate --rig``."""

import json
import subprocess

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from conftest import check_calibration_archive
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
