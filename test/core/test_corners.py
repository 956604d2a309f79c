"""Checkerboard corners on IWEs: found, sub-pixel, consistently ordered."""

import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as st

from ibec3_ros import sim as S
from ibec3_ros.core.camera import CameraModel
from ibec3_ros.core.corners import order_grid, detect_board, object_points, seen, warn_if_square
from ibec3_ros.core.iwe import compute_iwe
from ibec3_ros.config import Ibec3Config
from ibec3_ros.core.motion import fit_velocity
from ibec3_ros.core.pipeline import corner_params, motion_params

CONFIG = Ibec3Config()
CORNERS = corner_params(CONFIG)


def _view(roll_deg, velocity, position=(0.0, 0.0), camera=None, seed=4, distance_m=0.6):
    cam = camera or CameraModel(346, 260, np.array([[290., 0, 173], [0, 290, 130], [0, 0, 1]]),
                                np.zeros(5))
    shape = (cam.height, cam.width)
    spec = S.SimulationSpec(camera=cam, duration_s=0.2, seed=seed)
    R = S.rotation_matrix(np.radians(10), np.radians(-8), np.radians(roll_deg))
    vel = np.array([*velocity, 0.0])
    T0 = np.array([*position, distance_m]) - R @ np.array([0.105, 0.075, 0]) - vel * 0.1
    traj = S.LinearTrajectory(spec, R, T0, vel)
    ev = S.simulate(spec, trajectory=traj).events
    lo, hi = np.searchsorted(ev.t, [0.05, 0.15])
    w = ev.slice(lo, hi)
    fit = fit_velocity(w.x, w.y, w.t, w.p, t_ref=0.1, shape=shape,
                       params=motion_params(CONFIG))
    iwe = compute_iwe(w.x, w.y, w.t, w.p, velocity_px_s=fit.velocity_px_s, t_ref=0.1,
                      shape=shape)
    return iwe, traj.project_corners(0.1)


def _match(corners, truth):
    """Detected corners in the order of the truth (allowing the 180-degree ambiguity)."""
    flipped = corners[::-1]
    if np.mean(np.hypot(*(flipped - truth).T)) < np.mean(np.hypot(*(corners - truth).T)):
        return flipped
    return corners


@pytest.mark.parametrize('roll', [25, -30, 70])
def test_corners_subpixel_against_truth(roll):
    iwe, truth = _view(roll, (0.3, 0.2))
    result = detect_board(iwe, cols=8, rows=6, params=CORNERS)
    assert result.ok, result.reason
    c = _match(result.detection.corners, truth)
    err = c - truth
    shape_err = err - err.mean(axis=0)      # a uniform lag along the motion is harmless
    assert np.sqrt(np.mean(np.sum(shape_err ** 2, axis=1))) < 0.1
    assert np.max(np.hypot(*err.T)) < 0.6


def test_order_is_row_major_with_fixed_handedness():
    iwe, truth = _view(25, (0.3, 0.2))
    det = detect_board(iwe, cols=8, rows=6, params=CORNERS).detection
    col, row = det.col_direction, det.row_direction
    assert col[0] * row[1] - col[1] * row[0] > 0       # same handedness as the board's axes
    assert col[0] > 0
    grid = det.grid
    assert np.all(np.sum((grid[:, 1:] - grid[:, :-1]) * col, axis=-1) > 0)


def test_order_handles_any_in_plane_rotation():
    j, i = np.mgrid[0:6, 0:8]
    base = np.stack([i * 10.0, j * 10.0], -1)
    for angle in np.radians(np.arange(0, 360, 15)):
        rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
        g = base @ rot.T + 100
        for variant in (g, g[::-1], g[:, ::-1], g[::-1, ::-1]):
            out = order_grid(variant.copy())
            col = np.mean(out[:, 1:] - out[:, :-1], axis=(0, 1))
            row = np.mean(out[1:] - out[:-1], axis=(0, 1))
            assert col[0] * row[1] - col[1] * row[0] > 0
            assert set(map(tuple, out.reshape(-1, 2).round(6))) == \
                set(map(tuple, g.reshape(-1, 2).round(6)))


def _window(roll_deg, direction_deg, speed_m_s=0.3, seed=4, tilt_deg=(10, -8), distance_m=0.6,
            truth=False):
    """A 0.1 s window of a board (tilted ``tilt_deg`` about x and y, rolled ``roll_deg``)
    moving at ``direction_deg`` in the image, as the pipeline gets it (and with
    ``truth`` its corners' true positions at the window's centre)."""
    from ibec3_ros.core.events import EventWindow
    cam = CameraModel(346, 260, np.array([[290., 0, 173], [0, 290, 130], [0, 0, 1]]),
                      np.zeros(5))
    spec = S.SimulationSpec(camera=cam, duration_s=0.2, seed=seed)
    R = S.rotation_matrix(*np.radians([*tilt_deg, roll_deg]))
    a = np.radians(direction_deg)
    vel = speed_m_s * np.array([np.cos(a), np.sin(a), 0.0])
    T0 = np.array([0.0, 0.0, distance_m]) - R @ np.array([0.105, 0.075, 0]) - vel * 0.1
    trajectory = S.LinearTrajectory(spec, R, T0, vel)
    ev = S.simulate(spec, trajectory=trajectory).events
    lo, hi = np.searchsorted(ev.t, [0.05, 0.15])
    window = EventWindow(0, 0.05, 0.15, ev.slice(lo, hi))
    return (window, trajectory.project_corners(0.1)) if truth else window


def test_a_board_tilted_beyond_the_papers_orthogonality_is_a_good_view():
    """Tilted 26 and 30 degrees, the board's rows and columns meet at a mean |cos| of
    about 0.23 in the image: the paper's 0.2 refuses the window, the default keeps it,
    and its corners are the true ones but for the events' lag along the motion. Tilted
    views are what fix the focal length."""
    from ibec3_ros.core.pipeline import process_window
    window, truth = _window(0.0, np.degrees(0.6), tilt_deg=(26, 30), distance_m=0.55,
                            truth=True)
    assert process_window(window, CONFIG.updated(tau_orthogonality=0.2)).reason == \
        'not_orthogonal'
    result = process_window(window, CONFIG)
    assert result.accepted, result.reason
    assert 0.2 < result.detection.mean_abs_cos < CONFIG.tau_orthogonality
    err = _match(result.detection.corners, truth) - truth
    assert np.sqrt(np.mean(np.sum((err - err.mean(axis=0)) ** 2, axis=1))) < 0.15


@pytest.mark.parametrize('offset_deg', [0.0, 4.0, -6.0, 90.0])
def test_motion_along_a_board_axis_is_rejected_by_the_pipeline(offset_deg):
    """Moving along one of the board's axes, one set of its edges fires (almost) no events:
    the pipeline finds the board but rejects the window for it, whatever else it would
    have passed."""
    from ibec3_ros.core.pipeline import process_window
    roll = 20.0
    result = process_window(_window(roll, roll + offset_deg), CONFIG)
    assert result.detection is not None        # the board is found (its other edges fire)
    assert result.reason == 'motion_along_board_axis'
    assert result.axis_angle_deg < CONFIG.max_axis_angle_deg


def test_the_same_board_moving_diagonally_is_accepted():
    """The control of the test above: only the direction of motion differs."""
    from ibec3_ros.core.pipeline import process_window
    result = process_window(_window(20.0, 20.0 + 40.0), CONFIG)
    assert result.accepted, result.reason
    assert result.axis_angle_deg > CONFIG.max_axis_angle_deg


def test_noise_is_not_a_board():
    rng = np.random.default_rng(5)
    iwe = rng.normal(0, 1, (260, 346)).astype(np.float32)
    assert not detect_board(iwe, cols=8, rows=6, params=CORNERS).ok
    assert not detect_board(np.zeros((260, 346), np.float32), cols=8, rows=6, params=CORNERS).ok


def test_object_points_and_square_board_warning():
    pts = object_points(8, 6, 0.03)
    assert pts.shape == (48, 3) and np.allclose(pts[9], [0.03, 0.03, 0])
    with pytest.warns(UserWarning, match='square'):
        assert warn_if_square(7, 7)
    assert not warn_if_square(8, 6)


def test_a_curved_grid_follows_radial_distortion_and_not_a_misplaced_corner():
    from ibec3_ros.core.corners import CurvedGrid, curved_grid_residual, fit_curved_grid
    j, i = np.mgrid[0:6, 0:8]
    lattice = np.stack([i.ravel(), j.ravel()], 1).astype(float)
    H = np.array([[9.0, 1.5, 250.0], [-1.0, 8.5, 170.0], [0.0005, 0.0008, 1.0]])
    truth = CurvedGrid(H, -0.3, np.array([172.5, 129.5]), 0.5 * np.hypot(346, 260))
    pts = truth.predict(lattice)
    np.testing.assert_allclose(truth.undistort(truth.distort(pts)), pts, atol=1e-9)
    fitted = fit_curved_grid(lattice, pts, (346, 260))
    assert abs(fitted.lam + 0.3) < 0.02   # barrel distortion (a fisheye): lambda < 0
    assert np.max(np.hypot(*(fitted.predict(lattice) - pts).T)) < 0.01
    grid = pts.reshape(6, 8, 2)
    assert curved_grid_residual(grid, (346, 260)) < 0.01
    from ibec3_ros.core.corners import homography_residual
    assert homography_residual(grid) > 0.4          # a plain homography cannot
    moved = grid.copy()
    moved[2, 3] += [1.5, -1.0]                             # one corner out of place
    assert curved_grid_residual(moved, (346, 260)) > 1.0


def test_a_small_board_in_a_fisheye_periphery_is_found():
    """8 px squares in the corner of an equidistant lens (f 168 px on 346 px): a plain
    homography misses its outer corners by more than the snap radius."""
    from ibec3_ros.core.pipeline import process_window
    fisheye = S.PRESETS['davis346_fisheye'].camera
    spec = S.camera_scene(fisheye, duration_s=3.0, seed=1, fill=(0.28, 0.38),
                          motion=S.MotionSpec(sweep=0.25, sweep_center=(0.4, 0.4)))
    sim = S.simulate(spec)
    from ibec3_ros.core import iter_windows
    found, errors = 0, []
    for window in iter_windows(sim.events, window_s=0.1, overlap=0.25):
        result = process_window(window, CONFIG)
        if result.accepted:
            found += 1
            truth = sim.trajectory.project_corners(window.t_ref)
            err = _match(result.detection.corners, truth) - truth
            errors.append(np.sqrt(np.mean(np.sum((err - err.mean(0)) ** 2, 1))))
    assert found >= 4
    assert np.median(errors) < 0.3


def test_points_along_a_large_boards_edges_do_not_set_its_lattice():
    """42 px squares (a VGA sensor's board at 0.4 m) with a weak blob somewhere along
    every edge between two corners, as a large board's long edges give: the blobs
    outnumber the corners and halve the neighbour distance, but they are no
    X-junctions, and the board is found with the corners it has without them."""
    cam = CameraModel(640, 480, np.array([[560., 0, 320], [0, 560, 240], [0, 0, 1]]),
                      np.zeros(5))
    iwe, truth = _view(25, (0.3, 0.2), camera=cam, distance_m=0.4)
    iwe = iwe.astype(np.float64)
    clean = detect_board(iwe, cols=8, rows=6, params=CORNERS)
    assert clean.ok, clean.reason
    truth = truth.reshape(6, 8, 2)
    rng = np.random.default_rng(1)
    along_rows, along_cols = rng.uniform(0.3, 0.7, (6, 7, 1)), rng.uniform(0.3, 0.7, (5, 8, 1))
    blobs = np.concatenate([
        (along_rows * truth[:, 1:] + (1 - along_rows) * truth[:, :-1]).reshape(-1, 2),
        (along_cols * truth[1:] + (1 - along_cols) * truth[:-1]).reshape(-1, 2)])
    yy, xx = np.mgrid[:480, :640]
    for bx, by in blobs:
        iwe += 0.1 * np.abs(iwe).max() * np.exp(-((xx - bx) ** 2 + (yy - by) ** 2) / 4.5)
    result = detect_board(iwe, cols=8, rows=6, params=CORNERS)
    assert result.ok, result.reason
    # Found on the X-junctions alone: the candidates it reports are the corners.
    near = np.min(np.hypot(*(result.candidates[:, None] - truth.reshape(1, -1, 2)).T), 0)
    assert len(result.candidates) >= 48 and np.all(near < 1.5)
    # The blobs reach into the corners' symmetry disks (0.4 of the spacing): a little.
    assert np.max(np.hypot(*(result.detection.corners - clean.detection.corners).T)) < 0.1


@pytest.mark.parametrize('position, roll', [((0.0, 0.2), -30), ((-0.3, 0.1), 70),
                                            ((0.25, 0.15), 10)])
def test_a_board_partly_out_of_view_is_a_partial_view(position, roll):
    from dataclasses import replace
    iwe, truth = _view(roll, (0.3, 0.2), position=position)
    assert detect_board(iwe, cols=8, rows=6, params=CORNERS).reason == 'grid_incomplete'
    result = detect_board(iwe, cols=8, rows=6, params=replace(CORNERS, partial=True))
    assert result.ok and result.detection.partial, result.reason
    corners = result.detection.corners
    mask = seen(corners)
    assert 12 <= mask.sum() < 48
    # Every corner seen is a true corner, each a different one, to a fraction of a pixel.
    dist = np.hypot(*(corners[mask][:, None] - truth[None]).transpose(2, 0, 1))
    nearest = dist.argmin(axis=1)
    assert dist.min(axis=1).max() < 0.6 and len(set(nearest)) == mask.sum()
    # Its numbering is the board's, moved and turned in the board's plane (a lattice
    # rotation: the same handedness, so one pose explains it), never mirrored.
    ids = np.argwhere(mask.reshape(6, 8))
    true_ids = np.stack([nearest // 8, nearest % 8], axis=1)
    affine, *_ = np.linalg.lstsq(np.c_[ids, np.ones(len(ids))], true_ids, rcond=None)
    assert np.allclose(affine, np.round(affine), atol=1e-6)
    assert round(np.linalg.det(affine[:2])) == 1


def test_partial_boards_leave_a_whole_board_as_it_was():
    from dataclasses import replace
    iwe, _ = _view(25, (0.3, 0.2))
    whole = detect_board(iwe, cols=8, rows=6, params=CORNERS)
    also = detect_board(iwe, cols=8, rows=6, params=replace(CORNERS, partial=True))
    assert whole.ok and also.ok and not also.detection.partial
    assert np.array_equal(whole.detection.corners, also.detection.corners)


def test_a_block_that_fits_the_board_only_turned_keeps_its_handedness():
    from ibec3_ros.core.corners import BoardDetection, _placed, seen_block
    # 7 rows of 4: on an 8 x 6 board only as 4 rows of 7.
    grid = np.stack(np.mgrid[0:7, 0:4][::-1], axis=-1) * 10.0 + [50.0, 40.0]
    block = BoardDetection(grid.reshape(-1, 2), 4, 7, 10.0, 0.0, 0.0, 0.0, 1.0,
                           np.array([1.0, 0.0]), np.array([0.0, 1.0]))
    placed = _placed(block, 8, 6)
    seen_grid = seen_block(placed.corners, 8, 6)
    assert placed.partial and seen_grid.shape == (4, 7, 2)
    assert sorted(map(tuple, seen_grid.reshape(-1, 2))) == sorted(map(tuple, grid.reshape(-1, 2)))
    col, row = placed.col_direction, placed.row_direction
    assert col[0] * row[1] - col[1] * row[0] > 0


def _block_of(grid, r0, c0, n_rows, n_cols, turns, mirror=False):
    """A block of a (6, 8, 2) board grid as the detector gives it: turned as
    ``order_grid`` may number it (``turns`` quarter turns; ``mirror``: transposed, a
    numbering that no pose explains), then placed in the board's first rows and
    columns."""
    from ibec3_ros.core.corners import BoardDetection, _placed
    block = np.rot90(grid[r0:r0 + n_rows, c0:c0 + n_cols], turns)
    if mirror:
        block = block.transpose(1, 0, 2)
    rows, cols = block.shape[:2]
    if not ((rows <= 6 and cols <= 8) or (rows <= 8 and cols <= 6)):
        return None
    detection = BoardDetection(np.ascontiguousarray(block).reshape(-1, 2), cols, rows, 10.0,
                               0.0, 0.0, 0.0, 1.0, np.array([1.0, 0.0]), np.array([0.0, 1.0]))
    return _placed(detection, 8, 6).corners


@settings(max_examples=150, deadline=None)
@given(angle=st.floats(-np.pi, np.pi), spacing=st.floats(8.0, 30.0),
       shift=st.tuples(st.floats(-60, 60), st.floats(-60, 60)),
       error=st.tuples(st.floats(-1, 1), st.floats(-1, 1)),
       r0=st.integers(0, 3), c0=st.integers(0, 5), n_rows=st.integers(3, 6),
       n_cols=st.integers(3, 8), turns=st.integers(0, 3), seed=st.integers(0, 2 ** 16))
def test_a_tracked_block_gets_its_ids_on_the_board(angle, spacing, shift, error, r0, c0,
                                                   n_rows, n_cols, turns, seed):
    from ibec3_ros.core.corners import place_by_track
    n_rows, n_cols = min(n_rows, 6 - r0), min(n_cols, 8 - c0)
    assume(n_rows >= 3 and n_cols >= 3 and n_rows * n_cols < 48)
    rng = np.random.default_rng(seed)
    c, s = np.cos(angle), np.sin(angle)
    j, i = np.mgrid[0:6, 0:8]
    board = np.stack([i, j], axis=-1) * spacing @ np.array([[c, s], [-s, c]]) + [170, 130]
    now = board + shift + rng.normal(0, 0.02 * spacing, board.shape)
    corners = _block_of(now, r0, c0, n_rows, n_cols, turns)
    assume(corners is not None)
    # The previous window's view: the whole board, or a block of it already placed.
    previous = board.reshape(-1, 2).copy()
    if rng.random() < 0.5:
        previous.reshape(6, 8, 2)[:, :2] = np.nan
    ids = np.zeros((6, 8), bool)
    ids[r0:r0 + n_rows, c0:c0 + n_cols] = True
    off = np.hypot(*error)
    placed = place_by_track(corners, 8, 6, previous,
                            np.array(shift) + np.array(error) * 0.3 * spacing)
    if off * 0.3 < 0.2:
        # A prediction good to a fifth of a spacing: every corner at its own ID.
        assert placed is not None
        assert np.array_equal(seen(placed), ids.ravel())
        assert np.allclose(placed[ids.ravel()], now[ids])
    if placed is not None:
        # Never misplaced while the prediction is less than 0.7 spacings off (here up
        # to 0.42): placed means right.
        assert np.array_equal(seen(placed), ids.ravel())
    # A mirrored numbering fits no turn of the board: refused.
    mirrored = _block_of(now, r0, c0, n_rows, n_cols, turns, mirror=True)
    if mirrored is not None:
        assert place_by_track(mirrored, 8, 6, previous, np.array(shift)) is None


@settings(max_examples=60, deadline=None)
@given(rows=st.integers(1, 9), cols=st.integers(1, 9), seed=st.integers(0, 2**32 - 1),
       spacing=st.floats(2.0, 80.0))
def test_the_compiled_grid_loss_is_the_numpy_one(rows, cols, seed, spacing):
    """The grid model's loss and gradient, compiled, against the numpy statement of its
    terms: any grid shape, perturbed grids, any snap weights (a wrong index or sign in
    any term shows)."""
    from ibec3_ros.core.corners import _grid_loss
    from ibec3_ros.core.kernels import kernels
    if kernels() is None:
        pytest.skip('the compiled kernels are not built')
    rng = np.random.default_rng(seed)
    j, i = np.mgrid[0:rows, 0:cols]
    grid = spacing * np.stack([i, j], -1) + rng.normal(0, 0.2 * spacing, (rows, cols, 2))
    targets = grid + rng.normal(0, 0.1 * spacing, grid.shape)
    weight = (rng.random((rows, cols)) > 0.3).astype(float)
    want, want_grad = _grid_loss(grid.ravel(), (rows, cols), targets, weight, spacing, 0.05, 0.02)
    got, got_grad = kernels().grid_loss(grid.ravel().copy(), rows, cols, targets, weight,
                                        spacing, 0.05, 0.02)
    assert got == pytest.approx(want, rel=1e-12, abs=1e-15)
    scale = max(1e-12, float(np.max(np.abs(want_grad))))
    assert np.max(np.abs(got_grad - want_grad)) <= 1e-12 * scale
