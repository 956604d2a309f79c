"""Motion fit by contrast maximization, on windows with a known velocity."""

import numpy as np
import pytest

from ibec3_ros import sim as S
from ibec3_ros.core.camera import CameraModel
from ibec3_ros.core.iwe import accumulate, compute_iwe
from ibec3_ros.config import Ibec3Config
from ibec3_ros.core.motion import contrast, fit_velocity
from ibec3_ros.core.pipeline import motion_params

PARAMS = motion_params(Ibec3Config())


def test_bilinear_votes_conserve_weight_and_match_add_at():
    rng = np.random.default_rng(0)
    x = rng.uniform(-0.9, 20.9, 500).astype(np.float32)
    y = rng.uniform(-0.9, 10.9, 500).astype(np.float32)
    w = rng.choice([-1.0, 1.0], 500).astype(np.float32)
    image = accumulate(x, y, w, (11, 21))
    ref = np.zeros((13, 23))
    ix, iy = np.floor(x + 1).astype(int), np.floor(y + 1).astype(int)
    a, b = x + 1 - ix, y + 1 - iy
    for dx, dy, k in ((0, 0, (1 - a) * (1 - b)), (1, 0, a * (1 - b)), (0, 1, (1 - a) * b),
                      (1, 1, a * b)):
        np.add.at(ref, (iy + dy, ix + dx), w * k)
    np.testing.assert_allclose(image, ref[1:-1, 1:-1], atol=1e-5)


@pytest.mark.parametrize('objective', ['r1', 'variance'])
def test_analytic_gradient_matches_finite_differences(objective):
    rng = np.random.default_rng(1)
    n = 3000
    x = rng.uniform(20, 80, n).astype(np.float32)
    y = rng.uniform(20, 60, n).astype(np.float32)
    dt = rng.uniform(-0.05, 0.05, n)
    w = rng.choice([-1.0, 1.0], n).astype(np.float32)
    v = np.array([130.0, -70.0])
    options = dict(objective=objective, epsilon=0.5, sigma_px=1.0)
    _, grad = contrast(x, y, dt, w, v, (80, 100), with_gradient=True, **options)
    h = 0.05
    num = [(contrast(x, y, dt, w, v + h * e, (80, 100), **options)
            - contrast(x, y, dt, w, v - h * e, (80, 100), **options)) / (2 * h)
           for e in np.eye(2)]
    np.testing.assert_allclose(grad, num, rtol=0.05, atol=1e-9 + 0.02 * np.abs(num).max())


def _translating_window(speed_m_s, angle_deg, seed=3):
    cam = CameraModel(346, 260, np.array([[290., 0, 173], [0, 290, 130], [0, 0, 1]]),
                      np.zeros(5))
    spec = S.SimulationSpec(camera=cam, duration_s=0.3, seed=seed)
    a = np.radians(angle_deg)
    vel = speed_m_s * np.array([np.cos(a), np.sin(a), 0.0])
    R = S.rotation_matrix(0, 0, np.radians(20))
    T0 = np.array([0, 0, 0.6]) - R @ np.array([0.105, 0.075, 0]) - vel * 0.15
    traj = S.LinearTrajectory(spec, R, T0, vel)
    ev = S.simulate(spec, trajectory=traj).events
    lo, hi = np.searchsorted(ev.t, [0.1, 0.2])
    return ev.slice(lo, hi), 290 * vel[:2] / 0.6, traj


@pytest.mark.parametrize('speed, angle', [(0.5, 120), (1.0, 200), (1.5, 290), (0.6, 2)])
def test_velocity_within_two_percent(speed, angle):
    ev, truth, _ = _translating_window(speed, angle)
    fit = fit_velocity(ev.x, ev.y, ev.t, ev.p, t_ref=0.15, shape=(260, 346), params=PARAMS)
    assert np.linalg.norm(fit.velocity_px_s - truth) / np.linalg.norm(truth) < 0.02
    assert fit.gain > 3


def test_warm_start_and_objectives_agree():
    ev, truth, _ = _translating_window(1.0, 40)
    cold = fit_velocity(ev.x, ev.y, ev.t, ev.p, t_ref=0.15, shape=(260, 346), params=PARAMS)
    warm = fit_velocity(ev.x, ev.y, ev.t, ev.p, t_ref=0.15, shape=(260, 346), params=PARAMS,
                        initial_velocity_px_s=truth + [300, -200])
    var = fit_velocity(ev.x, ev.y, ev.t, ev.p, t_ref=0.15, shape=(260, 346),
                       params=motion_params(Ibec3Config(objective='variance')))
    for f in (cold, warm, var):
        assert np.linalg.norm(f.velocity_px_s - truth) / np.linalg.norm(truth) < 0.02


def test_noise_only_window_is_no_sharper_than_zero_motion():
    rng = np.random.default_rng(2)
    n = 30000
    x = rng.integers(0, 346, n).astype(np.uint16)
    y = rng.integers(0, 260, n).astype(np.uint16)
    t = np.sort(rng.uniform(0, 0.1, n))
    p = rng.choice(np.array([-1, 1], np.int8), n)
    fit = fit_velocity(x, y, t, p, t_ref=0.05, shape=(260, 346), params=PARAMS)
    assert fit.gain < 1.3


def test_iwe_is_sharp_at_the_true_velocity():
    ev, truth, _ = _translating_window(1.0, 40)
    sharp = compute_iwe(ev.x, ev.y, ev.t, ev.p, velocity_px_s=truth, t_ref=0.15,
                        shape=(260, 346))
    blurred = compute_iwe(ev.x, ev.y, ev.t, ev.p, velocity_px_s=truth * 0.8, t_ref=0.15,
                          shape=(260, 346))
    assert np.sum(sharp ** 2) > 2 * np.sum(blurred ** 2)


@pytest.mark.parametrize('objective', ['r1', 'variance'])
def test_the_compiled_cropped_contrast_equals_the_whole_image(objective, monkeypatch):
    """With the kernels only the events' part of the IWE is made; the result must not move."""
    from ibec3_ros.core import kernels as K
    if K.kernels() is None:
        pytest.skip('compiled kernels not built')
    rng = np.random.default_rng(7)
    n = 4000
    x = rng.uniform(120, 200, n).astype(np.float32)      # a board in part of the image
    y = rng.uniform(60, 140, n).astype(np.float32)
    dt = rng.uniform(-0.05, 0.05, n).astype(np.float32)
    w = rng.choice([-1.0, 1.0], n).astype(np.float32)
    options = dict(objective=objective, epsilon=0.5, sigma_px=1.0)
    for v in ([0.0, 0.0], [800.0, -300.0], [-2500.0, 1900.0]):
        fast = contrast(x, y, dt, w, v, (260, 346), with_gradient=True, **options)
        monkeypatch.setattr(K, '_module', None)
        whole = contrast(x, y, dt, w, v, (260, 346), with_gradient=True, **options)
        monkeypatch.undo()
        assert fast[0] == pytest.approx(whole[0], rel=1e-4)   # float32 sums, other orders
        np.testing.assert_allclose(fast[1], whole[1], rtol=2e-3, atol=1e-6 * np.abs(
            whole[1]).max())
