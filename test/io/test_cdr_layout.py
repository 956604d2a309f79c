"""The byte layout of a dvs_msgs/EventArray as the Python parser reads it: every event
count's exact length (the last event's trailing pad may be absent), and the messages
of truncated and overlong arrays; the camera_info P of every model."""

import cv2
import numpy as np
import pytest

from ibec3_ros.errors import DecodeError
from ibec3_ros.io.cdr import parse_dvs_event_array, serialize_dvs_event_array


def array_bytes(n, seed=0):
    rng = np.random.default_rng(seed)
    x = rng.integers(0, 346, n).astype(np.uint16)
    y = rng.integers(0, 260, n).astype(np.uint16)
    t = 1_700_000_000_000_000_000 + np.sort(rng.integers(0, 10**9, n))
    p = rng.random(n) < 0.5
    return serialize_dvs_event_array(int(t[0]) if n else 5, 'cam', 346, 260, x, y, t, p), \
        (x, y, t, p)


def need(n):
    """Bytes of n events: the first 13 (+1 pad), later ones 16, the last 15 (+1 pad)."""
    return 0 if n == 0 else (13 if n == 1 else 14 + 16 * (n - 2) + 15)


START = len(array_bytes(0)[0])      # header, size and count: the same for every n


@pytest.mark.parametrize('n', [0, 1, 2, 3, 7])
def test_every_event_count_round_trips_and_the_last_pad_may_be_absent(n):
    raw, (x, y, t, p) = array_bytes(n, n)
    for data in (raw, raw[:START + need(n)]):       # with and without the last pad
        m = parse_dvs_event_array(data)
        assert (m.width, m.height) == (346, 260)
        assert np.array_equal(m.x, x) and np.array_equal(m.y, y)
        assert np.array_equal(m.t_ns, t) and np.array_equal(m.polarity, p)
        assert m.x.dtype == np.uint16 and m.y.dtype == np.uint16


@pytest.mark.parametrize('n', [1, 2, 3])
def test_truncated_arrays_say_how_many_bytes_they_lack(n):
    raw, _ = array_bytes(n, 10 + n)
    with pytest.raises(DecodeError) as err:
        parse_dvs_event_array(raw[:START + need(n) - 1])
    assert str(err.value) == (f'dvs_msgs/msg/EventArray: {n} events need {need(n)} bytes, '
                              f'{need(n) - 1} left (truncated)')


def test_trailing_bytes_are_refused_with_the_type():
    raw, _ = array_bytes(2)
    with pytest.raises(DecodeError) as err:
        parse_dvs_event_array(raw + bytes(8))
    assert 'dvs_msgs/msg/EventArray' in str(err.value)


@pytest.mark.parametrize('model', ['plumb_bob', 'equidistant'])
def test_projection_matrix_keeps_only_valid_pixels(model):
    """alpha = 0 (balance 0 for fisheye): the rectified image has no invalid border, for
    a non-square sensor (width and height in OpenCV's order)."""
    from ibec3_ros.core.camera import CameraModel
    from ibec3_ros.core.camera_info import projection_matrix
    K = np.array([[292., 0, 163], [0, 293, 130], [0, 0, 1]])
    D = np.array([-0.43, 0.21, 0.0012, -0.0008, -0.04]) if model == 'plumb_bob' else \
        np.array([0.035, -0.012, 0.006, -0.002])
    camera = CameraModel(346, 260, K, D, model)
    P = projection_matrix(camera)
    assert P.shape == (3, 4) and np.array_equal(P[:, 3], np.zeros(3)) and P[2, 2] == 1.0
    white = np.full((260, 346), 255, np.uint8)
    if model == 'equidistant':
        out = cv2.fisheye.undistortImage(white, K, D.reshape(4, 1), Knew=P[:, :3])
    else:
        out = cv2.undistort(white, K, D, None, P[:, :3])
    assert out.shape == (260, 346)
    assert np.mean(out[2:-2, 2:-2] > 250) > 0.99     # nothing from outside the sensor
    assert P[0, 0] > 0.5 * K[0, 0] and P[1, 1] > 0.5 * K[1, 1]
    assert abs(P[0, 2] - 173) < 40 and abs(P[1, 2] - 130) < 40
    # What camera_calibration writes: the documented OpenCV call for each model.
    if model == 'equidistant':
        expected = cv2.fisheye.estimateNewCameraMatrixForUndistortRectify(
            K, D.reshape(4, 1), (346, 260), np.eye(3), balance=0.0)
    else:
        expected = cv2.getOptimalNewCameraMatrix(K, D, (346, 260), 0.0, (346, 260))[0]
    assert np.allclose(P[:, :3], expected) and not np.allclose(P[:, :3], K)
