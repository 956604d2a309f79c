"""AprilGrids (Kalibr's target, issue #22): the grid's corners are Kalibr's, the
simulator's and the printed grid are read by OpenCV at their true IDs, tags are placed
whatever the print's rotation and refused when one is misread, and views from events
calibrate."""

import cv2
from hypothesis import example, given, settings, strategies as st
import numpy as np
import pytest

from ibec3_ros.cli import main
from ibec3_ros.config import Ibec3Config, kalibr_target
from ibec3_ros.core import CalibrationSession, iter_windows
from ibec3_ros.core.corners import seen
from ibec3_ros.core.events import EventWindow
from ibec3_ros.core.markers import (APRILGRID_BORDER_BITS, AprilGridSpec, aprilgrid_points,
                                    aprilgrid_radius_fraction, place_tags, read_aprilgrid,
                                    read_tags, tag_fit_px, tag_images)
from ibec3_ros.core.pipeline import corner_params
from ibec3_ros.errors import ConfigError
from ibec3_ros.pattern import aprilgrid_svg
from ibec3_ros.sim import BoardSpec, preset, simulate
from ibec3_ros.sim.presets import camera_scene

from conftest import paint_svg, still_board
from test_flashing import flashing_events

SPEC = AprilGridSpec(5, 4, 0.04, 0.3)
BOARD = BoardSpec(cols=5, rows=4, square_size_m=0.04, tag_spacing=0.3)


def _kalibr_points(spec: AprilGridSpec) -> np.ndarray:
    """Kalibr's createGridPoints, spelled out corner by corner."""
    out = []
    for r in range(2 * spec.rows):
        for c in range(2 * spec.cols):
            out.append(((c // 2) * (1 + spec.tag_spacing) * spec.tag_size_m
                        + (c % 2) * spec.tag_size_m,
                        (r // 2) * (1 + spec.tag_spacing) * spec.tag_size_m
                        + (r % 2) * spec.tag_size_m, 0.0))
    return np.array(out)


def test_the_grid_is_kalibrs():
    assert np.allclose(aprilgrid_points(SPEC), _kalibr_points(SPEC), atol=1e-7)
    cfg = Ibec3Config(board_type='aprilgrid', board_cols=6, board_rows=6, square_size_m=0.088)
    assert cfg.corner_grid == (12, 12) and cfg.board_lattice.shape == (12, 12, 2)
    assert np.allclose(cfg.board_points, _kalibr_points(AprilGridSpec(6, 6, 0.088)), atol=1e-7)
    assert Ibec3Config().board_lattice is None and Ibec3Config().corner_grid == (8, 6)
    # Tag k's corners are Kalibr's 4k.. in its order: bottom-left, bottom-right,
    # top-right, top-left (tag 0's first corner at the origin, y up the rows).
    assert np.allclose(aprilgrid_points(SPEC)[[0, 1, 11, 10], :2],
                       [[0, 0], [0.04, 0], [0.04, 0.04], [0, 0.04]])
    with pytest.raises(ValueError, match='tagSpacing'):
        AprilGridSpec(5, 4, 0.04, 1.5)
    with pytest.raises(ValueError, match='needs 600 tags'):
        AprilGridSpec(30, 20, 0.04)
    with pytest.raises(ConfigError, match='board_type aprilgrid'):
        Ibec3Config(board_type='aprilgrid', board_cols=30, board_rows=20)
    with pytest.raises(ConfigError, match='at least 3'):
        Ibec3Config(board_cols=2)                   # a checkerboard of 2 inner corners
    with pytest.raises(ValueError, match='whole bits'):
        BoardSpec(cols=5, rows=4, tag_spacing=0.25)


def test_the_refinement_disk_stays_in_the_border_and_the_corner_square():
    fraction = corner_params(Ibec3Config(board_type='aprilgrid')).symmetry_radius_fraction
    # The mean step between neighbouring corners of a 8x6 grid: 0.66 of a tag; the
    # border is 0.2 of one, the corner square 0.3.
    radius_tags = fraction * 0.5 * ((8 + 7 * 0.3) / 15 + (6 + 5 * 0.3) / 11)
    assert 0.15 < radius_tags < APRILGRID_BORDER_BITS / SPEC.bits
    wide = AprilGridSpec(5, 4, 0.04, 0.1)              # a gap narrower than the border
    assert aprilgrid_radius_fraction(wide, 0.4) < aprilgrid_radius_fraction(SPEC, 0.4)


def test_the_simulated_grid_is_read_at_its_true_ids():
    """A still render of the simulator's grid, read by OpenCV: every tag, every corner
    at the true corner of its ID (0.02-0.16 px off here; without the sub-pixel search
    some tags' corners are 3 px inside; a wrong ID would be a gap or a tag away, 5-18
    px)."""
    _, reflectance, truth = still_board(BOARD, (0.2, -0.1, 0.15), (-0.12, -0.1, 0.35))
    reading = read_aprilgrid((reflectance * 255).astype(np.uint8), SPEC)
    assert sorted(reading.marker_ids) == list(range(20))
    assert seen(reading.corners).all()
    assert np.hypot(*(reading.corners - truth).T).max() < 0.5


@settings(max_examples=60, deadline=None)
@given(tag=st.integers(0, 19), flips=st.lists(st.integers(0, 35), max_size=5, unique=True),
       turn=st.integers(0, 3))
def test_a_tag_with_up_to_five_bits_wrong_is_read_at_its_id(tag, flips, turn):
    """36h11's codes differ in at least 11 bits, so a tag read with five or fewer wrong
    (noise, blur of an image integrated from events) is still nearer its own code than any
    other's: the reader's second try corrects that many, its first (OpenCV's default)
    three."""
    bits = 6 + 2 * APRILGRID_BORDER_BITS
    image = cv2.aruco.generateImageMarker(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11), tag, bits * 12,
        borderBits=APRILGRID_BORDER_BITS)
    for bit in flips:
        r, c = divmod(bit, 6)
        cell = image[(r + APRILGRID_BORDER_BITS) * 12:(r + APRILGRID_BORDER_BITS + 1) * 12,
                     (c + APRILGRID_BORDER_BITS) * 12:(c + APRILGRID_BORDER_BITS + 1) * 12]
        cell[:] = 255 - cell
    page = np.full((bits * 20, bits * 20), 255, np.uint8)     # on the board's white
    page[bits * 4:bits * 16, bits * 4:bits * 16] = np.rot90(image, turn)
    if len(flips) <= 3:
        assert list(read_tags(page, SPEC, scale=1)[0]) == [tag]
    ids, corners = read_tags(page, SPEC, scale=1, error_correction=1.0)
    assert list(ids) == [tag]
    assert np.abs(np.sort(corners[0].ravel()) - np.sort(
        np.repeat([bits * 4 - 0.5, bits * 16 - 0.5], 4))).max() < 1.5


def test_the_printed_grid_is_kalibrs_layout():
    """The SVG, painted, read by OpenCV: tag 0 at the bottom left, every corner where
    Kalibr's points put it on the page (y up from the bottom row of tags); its tags are
    OpenCV's images turned half a turn, as Kalibr's script prints them."""
    svg = aprilgrid_svg(SPEC)
    image = paint_svg(svg, 4.0)
    reading = read_aprilgrid(image, SPEC, scale=1)
    assert sorted(reading.marker_ids) == list(range(20))
    gap = 0.3 * 40
    height_mm = 4 * 52 + gap + 2 * gap
    x_mm = 2 * gap + aprilgrid_points(SPEC)[:, 0] * 1e3
    y_mm = height_mm - 2 * gap - aprilgrid_points(SPEC)[:, 1] * 1e3
    expected = np.stack([x_mm, y_mm], 1) * 4.0 - 0.5        # pixel centres
    assert np.hypot(*(reading.corners - expected).T).max() < 1.5
    turned = cv2.aruco.generateImageMarker(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11), 7, 10,
        borderBits=APRILGRID_BORDER_BITS)[::-1, ::-1] < 128
    assert np.array_equal(tag_images(SPEC)[1, 2], turned)


@settings(max_examples=40, deadline=None)
@given(tags=st.lists(st.integers(0, 19), min_size=2, max_size=20, unique=True),
       start=st.integers(0, 3), angle=st.floats(-np.pi, np.pi),
       tilt=st.floats(-0.5, 0.5), swap=st.booleans())
@example(tags=[15, 0, 1, 2, 3], start=3, angle=0.0, tilt=0.0, swap=True)
def test_tags_are_placed_whatever_the_print_and_a_misread_is_refused(tags, start, angle,
                                                                     tilt, swap):
    """Tags seen through any homography with OpenCV's corner order starting at any
    corner land at their Kalibr IDs; of three or more, one read with the ID of a tag
    not seen lies farther from where the others put it than a correct read may (two
    are always placed somewhere: a mirror of the grid maps any two tags onto any two).
    Four tags along the bottom row and one three rows up read as its neighbour (15 as
    16) once fitted one homography of them all within a quarter of a tag's side."""
    c, s = np.cos(angle), np.sin(angle)
    H = np.array([[300 * c, -300 * s, 100], [300 * s, 300 * c, 80], [tilt * 0.05, 0.02, 1.0]])
    lattice = aprilgrid_points(SPEC)[:, :2] / SPEC.tag_size_m
    truth = cv2.perspectiveTransform(lattice.reshape(-1, 1, 2), H).reshape(-1, 2)
    ids = np.array(tags)
    row, col = np.divmod(ids, 5)
    base = 2 * row * 10 + 2 * col
    kalibr = base[:, None] + np.array([0, 1, 11, 10])           # BL, BR, TR, TL
    # OpenCV's order is the reverse of Kalibr's, from whichever corner the print puts first.
    opencv = kalibr[:, [(start - k) % 4 for k in range(4)]]
    corners, residual = place_tags(ids, truth[opencv], SPEC)
    # An exact view: findHomography's rounding only (single precision in places, and
    # magnified where two tags predict a third far from them).
    assert residual < 1e-5 * np.abs(truth).max()
    assert np.allclose(corners[kalibr.ravel()], truth[kalibr.ravel()])
    assert not seen(np.delete(corners, kalibr.ravel(), axis=0)).any()
    unseen = sorted(set(range(20)) - set(tags))
    if swap and len(tags) >= 3 and unseen:
        wrong = ids.copy()
        wrong[0] = unseen[(start * 7 + len(tags)) % len(unseen)]
        _, residual = place_tags(wrong, truth[opencv], SPEC)
        side = np.median(np.hypot(*np.diff(truth[opencv], axis=1).reshape(-1, 2).T))
        assert residual > tag_fit_px(SPEC, side)


def test_kalibr_target_files(tmp_path):
    grid = tmp_path / 'april.yaml'
    grid.write_text("target_type: 'aprilgrid'\ntagCols: 6\ntagRows: 6\ntagSize: 0.088\n"
                    "tagSpacing: 0.3\n")
    assert kalibr_target(grid) == {'board_type': 'aprilgrid', 'board_cols': 6, 'board_rows': 6,
                                   'square_size_m': 0.088, 'tag_spacing': 0.3}
    checker = tmp_path / 'checker.yaml'
    checker.write_text("target_type: 'checkerboard'\ntargetCols: 7\ntargetRows: 5\n"
                       "rowSpacingMeters: 0.04\ncolSpacingMeters: 0.04\n")
    assert kalibr_target(checker) == {'board_type': 'checkerboard', 'board_cols': 7,
                                      'board_rows': 5, 'square_size_m': 0.04}
    circles = tmp_path / 'circles.yaml'
    circles.write_text("target_type: 'circlegrid'\ntargetCols: 6\ntargetRows: 7\n")
    with pytest.raises(ConfigError, match='circlegrid'):
        kalibr_target(circles)
    grid.write_text("target_type: 'aprilgrid'\ntagCols: 6\n")
    with pytest.raises(ConfigError, match="needs \\['tagRows', 'tagSize', 'tagSpacing'\\]"):
        kalibr_target(grid)


def test_pattern_writes_the_grid(tmp_path, capsys):
    out = tmp_path / 'grid.svg'
    assert main(['pattern', '--board-type', 'aprilgrid', '--board', '5x4', '--square', '0.04',
                 '-o', str(out)]) == 0
    assert out.read_text() == aprilgrid_svg(SPEC)
    assert '--board-type aprilgrid --tag-spacing 0.3' in capsys.readouterr().out
    assert main(['pattern', '--board', '5x4', '--tag-spacing', '0.3', '-o', str(out)]) == 2


@pytest.fixture(scope='module')
def aprilgrid_session():
    spec = camera_scene(preset('davis346_paper').camera, board=BOARD, sensor='ideal',
                        duration_s=3.0, seed=3)
    sim = simulate(spec)
    cfg = Ibec3Config(board_cols=5, board_rows=4, square_size_m=0.04, board_type='aprilgrid',
                      min_views=6, ready_views=6)
    session = CalibrationSession(cfg, sim.camera.width, sim.camera.height)
    results = [session.process(w) for w in
               iter_windows(sim.events, window_s=cfg.window_s, overlap=cfg.window_overlap)]
    return spec, sim, session, results


def test_views_from_events_carry_their_true_ids_and_calibrate(aprilgrid_session):
    spec, sim, session, results = aprilgrid_session
    accepted = [r for r in results if r.accepted]
    # Seed 3, 3 s: 39 windows, 15 accepted here (8 kept by the views database).
    assert len(accepted) >= 8
    for r in accepted:
        det = r.detection
        mask = seen(det.corners)
        truth = sim.trajectory.project_corners((r.t_ref_ns - spec.t0_ns) * 1e-9)
        distance = np.hypot(*(det.corners[mask][:, None] - truth[None]).transpose(2, 0, 1))
        # Each corner nearest the true corner of its own ID, within a fraction of the
        # tag's border (0.1-0.4 px median here; neighbouring corners 5-18 px apart).
        assert np.array_equal(distance.argmin(axis=1), np.flatnonzero(mask))
        assert np.median(distance.min(axis=1)) < 0.1 * det.spacing_px
    result = session.calibrate(require_ready=False)
    truth = spec.camera
    # 0.01 % and 0.6 px here (8 views): a view with a corner a bit off costs percents.
    assert abs(result.camera.fx / truth.fx - 1) < 0.01
    assert abs(result.camera.cx - truth.cx) < 3.0


@pytest.mark.parametrize('board', [BOARD, BoardSpec(cols=6, rows=4, square_size_m=0.04,
                                                    marker_size_m=0.03)],
                         ids=['aprilgrid', 'charuco'])
def test_a_flashing_marker_board_is_read_on_the_counts(board):
    """A screen toggling a marker board's white (the board held at an angle, partly out
    of the image): the flashing stages read its markers on the counts and give the
    corners they read at their true IDs, one view for the held pose (not a checkerboard
    found among its squares)."""
    spec, reflectance, truth = still_board(board, (0.3, -0.2, 0.1), (-0.25, -0.12, 0.32),
                                           background=board.black)
    lit = (reflectance - board.black) / (board.white - board.black)
    cfg = Ibec3Config(target_motion='flashing', min_events=2000, **board.config_params)
    session = CalibrationSession(cfg, spec.camera.width, spec.camera.height)
    shape = (spec.camera.height, spec.camera.width)
    for k in range(3):
        events = flashing_events(None, lit=np.clip(lit, 0, 1), shape=shape, duration_s=0.1,
                                 rng=np.random.default_rng(k), t0_ns=10**12 + k * 10**8)
        result = session.process(EventWindow(k, 0.0, float(events.t[-1]) + 1e-6, events))
        assert result.accepted, result.reason
        mask = seen(result.detection.corners)
        inside = ((truth > 3) & (truth < [spec.camera.width - 3, spec.camera.height - 3])).all(1)
        assert 0 < mask.sum() < mask.size and not (mask & ~inside).any()
        # At most 0.2-0.3 px here (64 of the AprilGrid's 72 corners in view, 16 of the
        # ChArUco board's 20); a corner one ID off would be a spacing (9-30 px) away.
        assert np.hypot(*(result.detection.corners[mask] - truth[mask]).T).max() < 0.6
    assert len(session.views) == 1


def test_a_params_file_names_a_kalibr_target_and_its_board_parameters_win(tmp_path):
    from ibec3_ros.config import load_config
    target = tmp_path / 'april_6x6.yaml'
    target.write_text("target_type: 'aprilgrid'\ntagCols: 6\ntagRows: 6\ntagSize: 0.088\n"
                      "tagSpacing: 0.3\n")
    params = tmp_path / 'params.yaml'
    params.write_text(f"/**/ibec3:\n  ros__parameters:\n    target_file: '{target}'\n"
                      "    board_rows: 5\n")
    cfg = load_config(params)
    assert (cfg.board_type, cfg.board_cols, cfg.board_rows, cfg.square_size_m) == (
        'aprilgrid', 6, 5, 0.088)
    assert load_config(params, square_size_m=0.05).square_size_m == 0.05
    with pytest.raises(ConfigError, match='cannot read a Kalibr target'):
        load_config(params, target_file=str(tmp_path / 'missing.yaml'))


def test_calibrate_takes_a_kalibr_target(tmp_path):
    """``ibec3 calibrate --target``: the board from Kalibr's YAML, the command line's
    board options over it."""
    from ibec3_ros.cli import _calibration_config, build_parser
    target = tmp_path / 'april_6x6.yaml'
    target.write_text("target_type: 'aprilgrid'\ntagCols: 6\ntagRows: 6\ntagSize: 0.088\n"
                      "tagSpacing: 0.3\n")
    args = build_parser().parse_args(['calibrate', 'x.bag', '--target', str(target)])
    cfg = _calibration_config(args)
    assert (cfg.board_type, cfg.board_cols, cfg.board_rows, cfg.square_size_m,
            cfg.tag_spacing) == ('aprilgrid', 6, 6, 0.088, 0.3)
    assert cfg.corner_grid == (12, 12)
    args = build_parser().parse_args(['calibrate', 'x.bag', '--target', str(target),
                                      '--square', '0.085', '--tag-spacing', '0.25'])
    cfg = _calibration_config(args)
    assert (cfg.square_size_m, cfg.tag_spacing) == (0.085, 0.25)
