"""ChArUco boards (issue #22): the simulator's board is OpenCV's, its markers are read on
the image integrated from the IWE, the corners carry their true IDs, and a misread ID
is refused."""

from dataclasses import replace

import cv2
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from ibec3_ros.config import Ibec3Config
from ibec3_ros.core import CalibrationSession, iter_windows
from ibec3_ros.core.corners import seen
from ibec3_ros.core.markers import (CharucoSpec, MarkerReading, _markers_agree, aruco_dictionary,
                                    black_squares, block_corners, intensity_from_iwe,
                                    read_charuco)
from ibec3_ros.core.pipeline import corner_params
from ibec3_ros.errors import ConfigError
from ibec3_ros.pattern import charuco_svg
from ibec3_ros.sim import BoardSpec, preset, simulate
from ibec3_ros.sim.presets import camera_scene
from ibec3_ros.sim.render import _marker_darkness

from conftest import paint_svg, still_board

SPEC = CharucoSpec(6, 4, 0.04, 0.03, '4x4_50')
BOARD = BoardSpec(cols=6, rows=4, square_size_m=0.04, marker_size_m=0.03)


def test_dictionary_names_and_board_checks():
    assert aruco_dictionary('4x4_50').markerSize == 4
    assert aruco_dictionary('DICT_5X5_100').markerSize == 5
    with pytest.raises(ValueError, match='unknown ArUco dictionary'):
        aruco_dictionary('9x9_7')
    with pytest.raises(ValueError, match='smaller than its square'):
        CharucoSpec(6, 4, 0.03, 0.03)
    CharucoSpec(9, 9, 0.03, 0.02, '4x4_50')        # 100 squares: 50 markers, all there are
    with pytest.raises(ValueError, match='needs 55 markers'):
        CharucoSpec(10, 9, 0.03, 0.02, '4x4_50')
    with pytest.raises(ConfigError, match='board_type charuco'):
        Ibec3Config(board_type='charuco', marker_size_m=0.05)
    assert Ibec3Config().charuco is None
    assert Ibec3Config(board_type='charuco').charuco == CharucoSpec(8, 6, 0.03, 0.022)


def test_the_simulated_board_is_opencvs():
    """A still render of the simulator's ChArUco board, read by OpenCV: every marker and
    every corner, each at its true position (rendering and IDs agree with OpenCV's
    layout, and corner ID k is this package's corner k)."""
    _, reflectance, truth = still_board(BOARD, (0.2, -0.1, 0.15), (-0.12, -0.08, 0.4))
    reading = read_charuco((reflectance * 255).astype(np.uint8), SPEC)
    assert sorted(reading.marker_ids) == list(range(17))
    assert seen(reading.corners).all()
    # 0.03-0.04 px mean here; a corner one ID off would be a spacing (about 25 px) away.
    assert np.hypot(*(reading.corners - truth).T).max() < 0.3


def test_pixels_without_a_ray_see_no_marker():
    """Beyond a lens model's fold a pixel has no ray (NaN board coordinates): no marker
    there, and no failure."""
    u = np.array([[np.nan, 0.015, 0.06]], np.float32)
    v = np.array([[0.01, np.nan, -0.02]], np.float32)
    darkness = _marker_darkness(u, v, np.float32(1e-3), np.float32(1e-3), BOARD)
    assert np.isfinite(darkness).all() and darkness[0, 0] == darkness[0, 1] == 0


def test_the_printed_pattern_is_read_as_the_board():
    svg = charuco_svg(SPEC)
    assert 'width="360mm" height="280mm"' in svg     # 7 x 5 squares + a square's margin
    image = paint_svg(svg, 2.0)
    reading = read_charuco(image, SPEC, scale=1)
    assert sorted(reading.marker_ids) == list(range(17))
    # Corner (i, j) at (margin + (i + 1) * square) in millimetres, at 2 px / mm.
    j, i = np.mgrid[0:4, 0:6]
    expected = np.stack([(40 + 40 * (i.ravel() + 1)) * 2.0, (40 + 40 * (j.ravel() + 1)) * 2.0], 1)
    assert np.hypot(*(reading.corners - expected + 0.5).T).max() < 1.0


@settings(max_examples=25, deadline=None)
@given(angle=st.floats(0, 2 * np.pi), seed=st.integers(0, 2 ** 16))
def test_integrating_an_iwe_recovers_the_intensity(angle, seed):
    """An IWE that is minus the derivative of an image along the motion integrates back
    to that image (up to the offset and the slow drift the solver removes; its
    continuous derivative against the image's central differences costs a little at
    the finest scales: 0.89-0.95 correlation over 60 seeds, -0.9 with the sign wrong)."""
    rng = np.random.default_rng(seed)
    image = cv2.GaussianBlur(rng.uniform(0, 1, (60, 80)).astype(np.float32), (0, 0), 1.5)
    image = cv2.resize(image, (160, 120), interpolation=cv2.INTER_CUBIC)
    direction = np.array([np.cos(angle), np.sin(angle)])
    gy, gx = np.gradient(image.astype(np.float64))
    iwe = -(gx * direction[0] + gy * direction[1])
    recovered = intensity_from_iwe(iwe, 300 * direction)
    inner = (slice(10, -10), slice(10, -10))
    a = image[inner] - cv2.GaussianBlur(image, (0, 0), 8)[inner]
    b = recovered[inner] - cv2.GaussianBlur(recovered, (0, 0), 8)[inner]
    assert np.corrcoef(a.ravel(), b.ravel())[0, 1] > 0.85


def test_block_corners_keeps_the_largest_complete_block():
    corners = np.full((24, 2), np.nan)
    grid = corners.reshape(4, 6, 2)
    grid[1:4, 0:4] = 1.0         # a 4 x 3 block
    grid[0, 5] = 2.0             # a lone corner
    kept = block_corners(corners, 6, 4).reshape(4, 6, 2)
    assert np.isfinite(kept[1:4, 0:4]).all() and seen(kept.reshape(-1, 2)).sum() == 12
    grid[2, 2] = np.nan          # a hole: no complete block of 3 a side is left
    assert block_corners(corners, 6, 4) is None
    assert block_corners(np.full((24, 2), np.nan), 6, 4) is None


def test_a_view_whose_ids_are_a_step_off_is_refused():
    """The markers read must lie where the view's corners put their squares: the same
    corners given IDs one column off are refused."""
    _, reflectance, _ = still_board(BOARD, (0.1, 0.1, 0.05), (-0.12, -0.08, 0.45))
    reading = read_charuco((reflectance * 255).astype(np.uint8), SPEC)
    grid = reading.corners.reshape(4, 6, 2)
    spacing = float(np.median(np.hypot(*np.diff(grid, axis=1).reshape(-1, 2).T)))
    assert _markers_agree(reading, grid[:, :5], 0, 0, SPEC, spacing)
    assert not _markers_agree(reading, grid[:, :5], 1, 0, SPEC, spacing)
    wrong = MarkerReading(reading.corners, (reading.marker_ids + 1) % 17, reading.marker_corners)
    assert not _markers_agree(wrong, grid, 0, 0, SPEC, spacing)


@pytest.fixture(scope='module')
def charuco_session():
    spec = camera_scene(preset('davis346_paper').camera, board=BOARD, sensor='ideal',
                        duration_s=4.0, seed=3)
    sim = simulate(spec)
    cfg = Ibec3Config(board_cols=6, board_rows=4, square_size_m=0.04, board_type='charuco',
                      marker_size_m=0.03)
    session = CalibrationSession(cfg, sim.camera.width, sim.camera.height)
    results = [session.process(w) for w in
               iter_windows(sim.events, window_s=cfg.window_s, overlap=cfg.window_overlap)]
    return spec, sim, session, results


def test_charuco_views_from_events_carry_their_true_ids(charuco_session):
    spec, sim, session, results = charuco_session
    accepted = [r for r in results if r.accepted]
    # Seed 3, 4 s: 53 windows, 19 accepted here (markers read on most sharp windows).
    assert len(accepted) >= 8
    assert session.stats.windows_accepted == len(accepted)
    assert any(not r.detection.partial for r in accepted)
    for r in accepted:
        det = r.detection
        assert det.placed
        mask = seen(det.corners)
        truth = sim.trajectory.project_corners((r.t_ref_ns - spec.t0_ns) * 1e-9)
        distance = np.hypot(*(det.corners[mask][:, None] - truth[None]).transpose(2, 0, 1))
        # Each corner nearest the true corner of its own ID (no flip, no shift: the
        # checkerboard detector's views may be numbered from either end, these may not),
        # within a fraction of a spacing (0.1-0.5 px median here, a spacing 14-30 px).
        assert np.array_equal(distance.argmin(axis=1), np.flatnonzero(mask))
        assert np.median(distance.min(axis=1)) < 0.1 * det.spacing_px


def test_corner_params_keep_the_disk_off_the_markers():
    cfg = Ibec3Config(board_type='charuco', square_size_m=0.04, marker_size_m=0.03)
    fraction = corner_params(cfg).symmetry_radius_fraction
    # The margin is an eighth of a square: the nearest marker corner sqrt(2)/8 away.
    assert 0.1 < fraction < np.sqrt(2) / 8
    assert corner_params(Ibec3Config()).symmetry_radius_fraction == 0.4
    small = cfg.updated(marker_size_m=0.01)      # a wide margin: the checkerboard's disk
    assert corner_params(small).symmetry_radius_fraction == 0.4


def test_the_legacy_layout():
    """OpenCV's layout before 4.6 (calib.io's boards): with an even number of rows of
    squares the top-left square is white. The simulator's and the printed legacy board
    are read with charuco_legacy at their true corners, and not at all without it (the
    two layouts' corners are told apart, not confused)."""
    legacy = CharucoSpec(6, 5, 0.035, 0.026, legacy=True)
    board = BoardSpec(cols=6, rows=5, square_size_m=0.035, marker_size_m=0.026,
                      charuco_legacy=True)
    assert board.charuco == legacy
    assert Ibec3Config(board_type='charuco', board_rows=5, charuco_legacy=True).charuco.legacy
    assert not black_squares(legacy)[0, 0] and black_squares(replace(legacy, legacy=False))[0, 0]
    _, reflectance, truth = still_board(board, (0.2, -0.1, 0.15), (-0.1, -0.09, 0.4))
    image = (reflectance * 255).astype(np.uint8)
    reading = read_charuco(image, legacy)
    assert seen(reading.corners).all()
    assert np.hypot(*(reading.corners - truth).T).max() < 0.3
    assert not seen(read_charuco(image, replace(legacy, legacy=False)).corners).any()
    printed = paint_svg(charuco_svg(legacy), 2.0)
    assert printed[2 * 37, 2 * 37] == 255     # the top-left square, beside its marker
    assert seen(read_charuco(printed, legacy, scale=1).corners).all()


def test_markers_are_read_again_with_a_shorter_integral_when_none_are_read():
    """A moving board's markers are read on the integrated IWE with each reach of
    :data:`_DECAYS_PX` in turn until one reads markers; the verdict is that reading's."""
    from ibec3_ros.core import markers
    from ibec3_ros.core.corners import DetectionResult
    from ibec3_ros.core.quality import Verdict
    rng = np.random.default_rng(5)
    iwe = rng.normal(size=(60, 80)).astype(np.float32)
    velocity = np.array([300.0, -120.0])
    seen_images = []

    def detect(reasons):
        def stand_in(intensity, refine_on, spec, params, symmetric):
            assert refine_on is iwe and not symmetric
            seen_images.append(intensity)
            return DetectionResult(None, reasons[len(seen_images) - 1], np.empty((0, 2)))
        return stand_in
    expected = [intensity_from_iwe(iwe, velocity, decay_px=d) for d in markers._DECAYS_PX]
    assert len(expected) == 2 and not np.allclose(expected[0], expected[1])
    result = markers._read_moving(detect([Verdict.markers_not_found, Verdict.not_orthogonal]),
                                  iwe, velocity, SPEC, None)
    assert result.reason == Verdict.not_orthogonal
    for got, want in zip(seen_images, expected, strict=True):
        np.testing.assert_array_equal(got, want)
    seen_images.clear()
    result = markers._read_moving(detect([Verdict.spacing_irregular]), iwe, velocity, SPEC,
                                  None)
    assert result.reason == Verdict.spacing_irregular and len(seen_images) == 1
    seen_images.clear()
    result = markers._read_moving(detect([Verdict.markers_not_found] * 2), iwe, velocity, SPEC,
                                  None)
    assert result.reason == Verdict.markers_not_found and len(seen_images) == 2
