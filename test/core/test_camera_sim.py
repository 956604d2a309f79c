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


def test_sensor_presets_reproduce_a_real_davis346():
    """indoor: ON thresholds above OFF ones give the real DAVIS346 recording's 37 % ON
    events; ideal stays symmetric."""
    from ibec3_ros.core.simulator import preset, simulate
    shares = {}
    for sensor in ('ideal', 'indoor'):
        events = simulate(preset('davis346_paper', sensor=sensor, duration_s=0.6, seed=4)).events
        shares[sensor] = float(np.mean(events.p > 0))
        assert np.all(np.diff(events.t) >= 0)
    assert 0.45 < shares['ideal'] < 0.55
    assert 0.31 < shares['indoor'] < 0.43
    with pytest.raises(ValueError, match='sensor preset'):
        preset('davis346_paper', sensor='bright')


def test_photoreceptor_lag_grows_in_the_dark():
    """A board gliding at constant speed: with the photoreceptor's low-pass, each pixel's
    events come later than an ideal pixel's, and later still in dim light."""
    from dataclasses import replace as dc_replace

    from ibec3_ros.core.simulator import (SENSOR_PRESETS, LinearTrajectory, preset,
                                          rotation_matrix, simulate)
    quiet = dict(noise_rate_hz=0.0, hot_pixels=0, refractory_s=0.0)

    def first_times(**sensor):
        spec = preset('davis346_paper', duration_s=0.25, seed=2)
        spec = dc_replace(spec, sensor=dc_replace(SENSOR_PRESETS['ideal'], **quiet, **sensor))
        traj = LinearTrajectory(spec, rotation_matrix(0.1, -0.1, 0.3),
                                np.array([-0.15, -0.08, 0.5]), np.array([0.25, 0.1, 0.0]))
        ev = simulate(spec, trajectory=traj).events
        first = np.full(346 * 260, np.inf)
        np.minimum.at(first, ev.y.astype(int) * 346 + ev.x, ev.t)
        return first
    ideal = first_times()
    indoor = first_times(photoreceptor_hz=300.0, illumination=1.0)
    dim = first_times(photoreceptor_hz=300.0, illumination=0.15)
    both = np.isfinite(ideal) & np.isfinite(indoor) & np.isfinite(dim)
    lag_indoor = np.median(indoor[both] - ideal[both])
    lag_dim = np.median(dim[both] - ideal[both])
    assert 0.0 < lag_indoor < lag_dim < 0.05, (lag_indoor, lag_dim)


def test_readout_limit_and_jitter():
    from dataclasses import replace as dc_replace

    from ibec3_ros.core.simulator import SENSOR_PRESETS, preset, simulate
    spec = preset('davis346_paper', duration_s=0.3, seed=5)
    limited = dc_replace(spec, sensor=dc_replace(SENSOR_PRESETS['ideal'], max_rate_eps=2e6,
                                                 jitter_s=1e-4))
    ev = simulate(limited).events
    assert np.all(np.diff(ev.t) >= 0)
    # No millisecond holds more than the readout lets through (plus one clock tick).
    per_ms = np.bincount((ev.t * 1e3).astype(int))
    assert per_ms.max() <= 2e6 * 1e-3 + 2


def test_a_hand_holds_the_board():
    """The indoor board is held: skin over the margin and some outer squares, an arm off
    the card, moving with it; inner corners away from the thumb stay as they were."""
    from dataclasses import replace as dc_replace

    from ibec3_ros.core.simulator import Trajectory, preset, render_intensity
    held = preset('davis346_paper', sensor='indoor', duration_s=1.0, seed=1)
    assert held.board.hand
    bare = dc_replace(held, board=dc_replace(held.board, hand=False))
    traj = Trajectory(held, np.random.default_rng(1))
    R, T = traj.pose(0.7)
    a, b = render_intensity(held, R, T), render_intensity(bare, R, T)
    changed = np.abs(a - b) > 0.05
    assert 300 < changed.sum() < 0.25 * changed.size
    skin = np.isclose(a[changed], 0.45, atol=0.02).mean()
    assert skin > 0.5
    corners = traj.project_corners(0.7)
    far = corners[np.argsort(-np.hypot(*(corners - corners[0]).T))[:10]]
    inside = (far >= 0).all(1) & (far[:, 0] < 346) & (far[:, 1] < 260)
    xi, yi = far[inside].round().astype(int).T
    assert not changed[yi, xi].any()
