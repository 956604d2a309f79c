"""Rigs: extrinsics and clock offsets from shared instants, rectification, camchain."""

import numpy as np
import pytest
import yaml
from hypothesis import given, settings, strategies as st
from scipy.spatial.transform import Rotation

from ibec3_ros.core.calibration import IntrinsicsCovariance
from ibec3_ros.core.camera import CameraModel
from ibec3_ros.core.corners import object_points
from ibec3_ros.core.rig import (RigObservation, board_numberings, calibrate_rig, camchain_yaml,
                                epipolar_errors, stereo_rectification)
from ibec3_ros.errors import ArgumentError, CalibrationError
from ibec3_ros.sim import rotation_matrix

OBJ = object_points(8, 6, 0.03)
LEFT = CameraModel(346, 260, np.array([[292.0, 0, 163.0], [0, 293.0, 130.0], [0, 0, 1]]),
                   np.array([-0.43, 0.21, 0.0012, -0.0008, 0.0]), 'plumb_bob')
RIGHT = CameraModel(346, 260, np.array([[288.5, 0, 176.0], [0, 289.0, 124.5], [0, 0, 1]]),
                    np.array([-0.41, 0.19, -0.0006, 0.0009, 0.0]), 'plumb_bob')
FISHEYE = [CameraModel(346, 260, np.array([[226.4, 0, 173.6], [0, 226.2, 133.7], [0, 0, 1]]),
                       np.array([-0.048, 0.011, -0.055, 0.0215]), 'equidistant'),
           CameraModel(346, 260, np.array([[226.0, 0, 174.5], [0, 225.8, 124.2], [0, 0, 1]]),
                       np.array([-0.048, 0.010, -0.043, 0.0052]), 'equidistant')]
R_TRUE = rotation_matrix(*np.radians([0.3, -3.0, 0.4]))
T_TRUE = np.array([-0.1, 0.001, 0.002])


def observations(cameras, *, instants=120, noise_px=0.1, offset_s=0.0, flipped=0.0, seed=0,
                 partial=False, view_shift_px=0.0):
    """Views of a board in random poses by two cameras; camera 1's clock ``offset_s`` ahead
    (its corners ``offset_s * v`` behind), a share ``flipped`` of its views numbered
    from the other end. Only views with the whole board inside an image are kept, or
    with ``partial`` those with 12 corners or more inside (NaN outside). Every corner
    gets independent noise of ``noise_px``, and every view's corners one shift of
    ``view_shift_px`` (standard deviation per axis) besides."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(instants):
        R = rotation_matrix(*rng.uniform(-0.45, 0.45, 3))
        t = np.array([rng.uniform(-0.16, 0.08), rng.uniform(-0.12, 0.08), rng.uniform(0.35, 0.7)])
        x0 = OBJ @ R.T + t
        for c, cam in enumerate(cameras):
            pts = x0 if c == 0 else x0 @ R_TRUE.T + T_TRUE
            v = rng.normal(0.0, 400.0, 2)
            uv = cam.project(pts) - (offset_s * v if c == 1 else 0.0)
            uv = uv + rng.normal(0.0, noise_px, uv.shape) + rng.normal(0.0, view_shift_px, 2)
            inside = np.all((uv > 1) & (uv < [cam.width - 2, cam.height - 2]), axis=1)
            if inside.all() or (partial and inside.sum() >= 12):
                uv[~inside] = np.nan
                if c == 1 and rng.random() < flipped:
                    uv = uv[::-1]
                out.append(RigObservation(c, k, uv, v))
    return out


def rotation_error_deg(R):
    return float(np.degrees(Rotation.from_matrix(R @ R_TRUE.T).magnitude()))


def test_extrinsics_and_clock_offset_are_recovered_through_flipped_numberings():
    obs = observations([LEFT, RIGHT], offset_s=0.005, flipped=0.3)
    rig = calibrate_rig([LEFT, RIGHT], obs, OBJ, cols=8, rows=6, estimate_time_offsets=True)
    # 0.1 px noise on ~50 shared instants of 48 corners: hundredths of a degree, tenths of
    # a millimetre, microseconds; the fit's own standard deviations say as much.
    assert len(rig.instants) >= 30 and not rig.instants_dropped
    assert rotation_error_deg(rig.rotations[1]) < 0.03
    assert np.linalg.norm(rig.translations[1] - T_TRUE) < 3e-4
    assert abs(rig.time_offsets_s[1] - 0.005) < 5e-5
    assert rig.time_offsets_s[0] == 0.0
    assert np.all(rig.std_rotation_deg[1] < 0.03) and np.all(rig.std_rotation_deg[1] > 0)
    assert 0 < rig.std_time_offset_s[1] < 5e-5
    assert np.allclose(rig.rms_px, 0.1 * np.sqrt(2), rtol=0.25)
    # The flipped views were renumbered (none dropped, and the residual is the noise's).
    assert len({o.instant for o in rig.observations if o.camera == 1}) == len(rig.instants)


def test_partial_views_with_their_corner_ids_join_the_rig():
    # Boards partly out of view (their corners' IDs known: placed by a track) give more
    # shared instants, and the same extrinsics, offset and residual as whole views.
    whole = observations([LEFT, RIGHT], offset_s=0.005, flipped=0.3, seed=4)
    obs = observations([LEFT, RIGHT], offset_s=0.005, flipped=0.3, seed=4, partial=True)
    assert any(not np.isfinite(o.corners).all() for o in obs)
    rig = calibrate_rig([LEFT, RIGHT], obs, OBJ, cols=8, rows=6, estimate_time_offsets=True)
    alone = calibrate_rig([LEFT, RIGHT], whole, OBJ, cols=8, rows=6,
                          estimate_time_offsets=True)
    assert len(rig.instants) > len(alone.instants) and not rig.instants_dropped
    assert rotation_error_deg(rig.rotations[1]) < 0.03
    assert np.linalg.norm(rig.translations[1] - T_TRUE) < 3e-4
    assert abs(rig.time_offsets_s[1] - 0.005) < 5e-5
    assert 0 < rig.std_time_offset_s[1] < 5e-5
    # The residual is the noise's over the corners seen (unseen ones do not dilute it).
    assert np.allclose(rig.rms_px, 0.1 * np.sqrt(2), rtol=0.25)
    errors = epipolar_errors(rig)
    assert errors.size and np.all(np.isfinite(errors))


def test_held_offsets_stay_zero_and_a_wrong_view_is_dropped():
    obs = observations([LEFT, RIGHT], seed=1)
    shared = sorted({o.instant for o in obs if o.camera == 1} & {o.instant for o in obs
                                                                 if o.camera == 0})
    bad = shared[3]
    # One view whose corners are shifted by 4 px (a mis-detection that stays a board).
    obs = [RigObservation(o.camera, o.instant, o.corners + 4.0, o.velocity_px_s)
           if (o.camera, o.instant) == (1, bad) else o for o in obs]
    rig = calibrate_rig([LEFT, RIGHT], obs, OBJ, cols=8, rows=6)
    assert np.all(rig.time_offsets_s == 0) and np.all(rig.std_time_offset_s == 0)
    assert bad in rig.instants_dropped and bad not in rig.instants
    assert rotation_error_deg(rig.rotations[1]) < 0.03


def test_standard_deviations_hold_views_whose_corners_err_together():
    # Each view off by one shift of its own (an event view's corners err mostly
    # together): over seeds, the extrinsics' errors are as large as their standard
    # deviations say (z-scores of rms 1), where taking the corners' errors as independent
    # makes the deviations about 5x too small.
    z = []
    for seed in range(8):
        obs = observations([LEFT, RIGHT], instants=60, noise_px=0.03, view_shift_px=0.3,
                           seed=10 + seed)
        rig = calibrate_rig([LEFT, RIGHT], obs, OBJ, cols=8, rows=6)
        error_deg = np.degrees(Rotation.from_matrix(rig.rotations[1] @ R_TRUE.T).as_rotvec())
        z += list(error_deg / rig.std_rotation_deg[1])
        z += list((rig.translations[1] - T_TRUE) / rig.std_translation_m[1])
    rms = float(np.sqrt(np.mean(np.square(z))))
    assert 0.6 < rms < 1.8, rms


def test_standard_deviations_carry_the_intrinsics_uncertainty():
    # Each camera fitted with intrinsics off by a draw from their covariance (0.5 px on
    # fx fy cx cy: a principal point that far turns the camera's frame by 0.1 deg): the
    # rotation's errors against the true one are as large as its standard deviations
    # say once the covariances are given, several times larger without them.
    names = ('fx', 'fy', 'cx', 'cy')
    given = IntrinsicsCovariance(names, np.diag([0.25] * 4))
    z, z_blind = [], []
    for seed in range(8):
        rng = np.random.default_rng(100 + seed)
        obs = observations([LEFT, RIGHT], instants=60, noise_px=0.05, seed=20 + seed)
        off = []
        for cam in (LEFT, RIGHT):
            for name, delta in zip(names, rng.normal(0.0, 0.5, 4)):
                cam = cam.with_intrinsic(name, cam.intrinsic(name) + delta)
            off.append(cam)
        rig = calibrate_rig(off, obs, OBJ, cols=8, rows=6, intrinsics=[given, given])
        blind = calibrate_rig(off, obs, OBJ, cols=8, rows=6)
        np.testing.assert_array_equal(rig.rotations, blind.rotations)   # the same fit
        error_deg = np.degrees(Rotation.from_matrix(rig.rotations[1] @ R_TRUE.T).as_rotvec())
        z += list(error_deg / rig.std_rotation_deg[1])
        z_blind += list(error_deg / blind.std_rotation_deg[1])
    rms = float(np.sqrt(np.mean(np.square(z))))
    assert 0.6 < rms < 1.8, rms
    assert float(np.sqrt(np.mean(np.square(z_blind)))) > 3 * rms


def test_too_few_shared_instants_is_a_clear_error():
    obs = observations([LEFT, RIGHT], instants=8, seed=2)
    with pytest.raises(CalibrationError, match='instants'):
        calibrate_rig([LEFT, RIGHT], obs, OBJ, cols=8, rows=6, min_instants=20)
    with pytest.raises(CalibrationError, match='camera 1'):
        calibrate_rig([LEFT, RIGHT], [o for o in obs if o.camera == 0], OBJ, cols=8, rows=6)
    with pytest.raises(ArgumentError):
        calibrate_rig([LEFT], obs, OBJ, cols=8, rows=6)


@pytest.mark.parametrize('cameras', [[LEFT, RIGHT], FISHEYE], ids=['plumb_bob', 'equidistant'])
def test_rectified_true_corners_lie_on_one_row(cameras):
    obs = observations(cameras, noise_px=0.0, seed=3)
    rig = calibrate_rig(cameras, obs, OBJ, cols=8, rows=6)
    errors = epipolar_errors(rig)
    assert errors.size > 500 and np.median(errors) < 1e-3 and errors.max() < 0.02
    R1, R2, P1, P2 = stereo_rectification(*cameras, R_TRUE, T_TRUE)
    # camera_calibration's convention: the right camera's P holds -fx' * baseline.
    assert P2[0, 3] == pytest.approx(-P2[0, 0] * np.linalg.norm(T_TRUE), rel=1e-6)
    # Both rectified frames have one orientation.
    assert np.allclose(R2 @ R_TRUE, R1, atol=1e-9)
    assert np.allclose(R1 @ R1.T, np.eye(3)) and np.allclose(R2 @ R2.T, np.eye(3))


def test_camchain_is_kalibrs_and_refuses_what_kalibr_cannot_hold():
    obs = observations([LEFT, RIGHT], noise_px=0.0, seed=4)
    rig = calibrate_rig([LEFT, RIGHT], obs, OBJ, cols=8, rows=6)
    chain = yaml.safe_load(camchain_yaml(rig, ['/left/events', '/right/events']))
    assert set(chain) == {'cam0', 'cam1'} and 'T_cn_cnm1' not in chain['cam0']
    T = np.array(chain['cam1']['T_cn_cnm1'])
    assert np.allclose(T[:3, :3], R_TRUE, atol=1e-6) and np.allclose(T[:3, 3], T_TRUE, atol=1e-6)
    assert chain['cam1']['distortion_model'] == 'radtan'
    assert chain['cam1']['distortion_coeffs'] == pytest.approx(list(RIGHT.D[:4]))
    assert chain['cam0']['intrinsics'] == pytest.approx([292.0, 293.0, 163.0, 130.0])
    assert chain['cam0']['resolution'] == [346, 260] and chain['cam1']['cam_overlaps'] == [0]
    assert chain['cam0']['rostopic'] == '/left/events'
    rig.cameras[1] = CameraModel(346, 260, RIGHT.K, np.r_[RIGHT.D[:4], 0.01], 'plumb_bob')
    with pytest.raises(ArgumentError, match='Kalibr'):
        camchain_yaml(rig, ['/a', '/b'])


@settings(max_examples=30, deadline=None)
@given(cols=st.integers(3, 9), rows=st.integers(3, 9))
def test_board_numberings_are_the_board_turned(cols, rows):
    grid = np.stack(np.meshgrid(np.arange(cols), np.arange(rows)), -1).reshape(-1, 2)
    perms = board_numberings(cols, rows)
    assert len(perms) == (4 if cols == rows else 2)
    assert np.array_equal(perms[0], np.arange(cols * rows))
    centre = np.array([(cols - 1) / 2, (rows - 1) / 2])
    for perm in perms:
        assert sorted(perm) == list(range(cols * rows))
        # Renumbered corners are the grid turned about its centre by a multiple of 90 deg.
        turned = grid[perm] - centre
        ok = [np.allclose(turned, (grid - centre) @ rotation_matrix(0, 0, a)[:2, :2].T)
              for a in np.radians([0, 90, 180, 270])]
        assert any(ok)


def test_an_event_cameras_lag_and_a_frame_cameras_offset_are_told_apart():
    """Camera 0 (events) trails the board by 0.25 px along its motion at any speed;
    camera 1 (frames) runs 5 ms ahead, its corners moving each at their own velocity."""
    rng = np.random.default_rng(5)
    obs = []
    for k in range(100):
        R = rotation_matrix(*rng.uniform(-0.45, 0.45, 3))
        t = np.array([rng.uniform(-0.16, 0.08), rng.uniform(-0.12, 0.08), rng.uniform(0.35, 0.7)])
        spin = rotation_matrix(*rng.normal(0.0, 0.3, 3))   # rad/s: corners move unequally
        move = rng.normal(0.0, 0.3, 3)                      # m/s
        dt = 1e-4

        def corners(cam, pose_R, pose_t, seen=False):
            pts = OBJ @ pose_R.T + pose_t
            return cam.project(pts @ R_TRUE.T + T_TRUE if seen else pts)
        later_t = t + dt * move
        later_R = Rotation.from_rotvec(dt * Rotation.from_matrix(spin).as_rotvec()).as_matrix() @ R
        v0 = (corners(LEFT, later_R, later_t) - corners(LEFT, R, t)) / dt
        v1 = (corners(RIGHT, later_R, later_t, True) - corners(RIGHT, R, t, True)) / dt
        mean_v0 = v0.mean(axis=0)
        u0 = corners(LEFT, R, t) - 0.25 * mean_v0 / np.linalg.norm(mean_v0)
        u1 = corners(RIGHT, R, t, True) - 0.005 * v1
        if all(np.all((u > 1) & (u < [345, 259])) for u in (u0, u1)):
            obs += [RigObservation(0, k, u0 + rng.normal(0, 0.05, u0.shape), mean_v0),
                    RigObservation(1, k, u1 + rng.normal(0, 0.05, u1.shape), v1)]
    rig = calibrate_rig([LEFT, RIGHT], obs, OBJ, cols=8, rows=6, estimate_time_offsets=True,
                        estimate_event_lags=[True, False])
    assert abs(rig.event_lags_px[0] - 0.25) < 0.02 and rig.event_lags_px[1] == 0
    assert abs(rig.clock_offsets_s[1] - 0.005) < 5e-5
    assert rotation_error_deg(rig.rotations[1]) < 0.03
    # Without the lag, it would pass for a clock offset and bend the rest.
    blind = calibrate_rig([LEFT, RIGHT], obs, OBJ, cols=8, rows=6, estimate_time_offsets=True)
    assert abs(blind.clock_offsets_s[1] - 0.005) > 2e-4
