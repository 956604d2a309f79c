"""Camera models against OpenCV, the ray error metric, and the simulator."""

import cv2
import numpy as np
import pytest

from ibec3_ros.core import simulator as S
from ibec3_ros.core.camera import ray_error
from ibec3_ros.core.quality import measure_quality

CAMERAS = [S.PRESETS[name].camera for name in sorted(S.PRESETS)]


@pytest.mark.parametrize('cam', CAMERAS, ids=[c.model for c in CAMERAS])
def test_projection_matches_opencv_and_undistortion_inverts_it(cam):
    rng = np.random.default_rng(0)
    pts = rng.uniform([-0.6, -0.45, 1], [0.6, 0.45, 1], (500, 3))
    uv = cam.project(pts)
    if cam.model == 'equidistant':
        ref, _ = cv2.fisheye.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                                           cam.K, cam.D)
    else:
        ref, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), cam.K, cam.D)
    np.testing.assert_allclose(uv, ref.reshape(-1, 2), atol=1e-9)
    xn, yn = cam.undistort_normalized(uv[:, 0], uv[:, 1])
    np.testing.assert_allclose(np.stack([xn, yn], 1), pts[:, :2], atol=1e-9)


def test_ray_error_is_zero_for_the_truth_and_grows_with_focal_error():
    cam = CAMERAS[0]
    assert ray_error(cam, cam, step_px=4).mean_px < 1e-6
    small = ray_error(cam, cam.with_K(cam.K * [[1.002], [1.002], [1]]), step_px=4)
    large = ray_error(cam, cam.with_K(cam.K * [[1.01], [1.01], [1]]), step_px=4)
    assert 0 < small.mean_px < large.mean_px
    shifted = ray_error(cam, cam.with_K(cam.K + [[0, 0, 2], [0, 0, 0], [0, 0, 0]]), step_px=4)
    assert shifted.principal_point_error_px == pytest.approx(2.0)
    assert shifted.mean_px < 0.5  # mostly absorbed by a rotation


def test_simulator_is_deterministic_and_realistic():
    spec = S.preset('davis346_paper', duration_s=0.4, seed=11)
    a = S.simulate(spec).events
    b = S.simulate(spec).events
    assert len(a) == len(b) and np.array_equal(a.x, b.x) and np.array_equal(a.t, b.t)
    assert np.all(np.diff(a.t) >= 0)
    assert a.x.max() < 346 and a.y.max() < 260
    assert set(np.unique(a.p)) == {-1, 1}
    ticks = a.t * 1e6
    assert np.allclose(ticks, np.round(ticks), atol=1e-3)  # 1 us clock
    other = S.simulate(S.preset('davis346_paper', duration_s=0.4, seed=12)).events
    assert len(other) != len(a)


def test_sharp_iwe_has_narrow_lines_and_noise_does_not_matter_to_the_measure():
    img = np.zeros((100, 100), np.float32)
    img[:, 50] = 10
    sharp = measure_quality(img)
    wide = measure_quality(cv2.GaussianBlur(img, (0, 0), 4))
    assert sharp.edge_width_px < 4 < wide.edge_width_px
    assert measure_quality(img * 7).edge_width_px == pytest.approx(sharp.edge_width_px)
