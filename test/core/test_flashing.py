"""A still board flashing on a screen: period, counts, filled-board corners, the pipeline's
choice of stages, and one view per held pose."""

import cv2
import numpy as np
import pytest

from ibec3_ros.config import Ibec3Config
from ibec3_ros.core.events import EventBatch, EventWindow
from ibec3_ros.core.flashing import detect_flashing_board, flash_image, flash_period
from ibec3_ros.core.pipeline import CalibrationSession, process_window
from ibec3_ros.core.views import ViewDatabase

COLS, ROWS = 8, 5
# The flashing detector's options as the configuration sets them.
FLASH = dict(min_contrast=Ibec3Config().flash_min_contrast,
             refine=Ibec3Config().flash_refine_corners)
SHAPE = (180, 240)


def board_homography(angle_deg=8.0, tilt=0.0008, scale=17.3, origin=(41.37, 36.81)):
    """Board plane (squares) to image pixels: rotated, slightly projective, off-grid."""
    a = np.radians(angle_deg)
    return np.array([[scale * np.cos(a), -scale * np.sin(a), origin[0]],
                     [scale * np.sin(a), scale * np.cos(a), origin[1]],
                     [tilt, -0.5 * tilt, 1.0]])


def true_corners(H):
    j, i = np.mgrid[1:ROWS + 1, 1:COLS + 1]
    pts = np.stack([i.ravel(), j.ravel()], 1).astype(np.float64)
    return cv2.perspectiveTransform(pts.reshape(-1, 1, 2), H).reshape(-1, 2)


def toggling_fraction(H, shape=SHAPE, sub=6):
    """Fraction of each pixel covered by the toggling squares (of (COLS+1) x (ROWS+1))."""
    h, w = shape
    o = (np.arange(sub) + 0.5) / sub - 0.5
    yy, xx = np.mgrid[0:h, 0:w]
    px = np.broadcast_to(xx[..., None, None] + o[None, None, None, :], (h, w, sub, sub))
    py = np.broadcast_to(yy[..., None, None] + o[None, None, :, None], (h, w, sub, sub))
    px, py = px.reshape(-1), py.reshape(-1)
    plane = cv2.perspectiveTransform(np.stack([px, py], 1).reshape(-1, 1, 2),
                                     np.linalg.inv(H)).reshape(-1, 2)
    i, j = np.floor(plane[:, 0]), np.floor(plane[:, 1])
    inside = (i >= 0) & (i <= COLS) & (j >= 0) & (j <= ROWS)
    lit = inside & ((i + j) % 2 == 0)
    return lit.reshape(h, w, sub * sub).mean(-1)


def flashing_events(H, *, period_s=1 / 30, duration_s=0.2, events_per_toggle=3.0,
                    noise_hz_px=0.5, rng=None, shape=SHAPE, t0_ns=10**12, lit=None):
    """Events of a screen that toggles its white squares (ON when lit, OFF when dark);
    the refresh sweeps down the image (0.3 ms per 10 rows), times jitter by 0.2 ms.
    ``lit``: each pixel's share of the toggling area, (H, W) (default: the board's
    white squares seen through ``H``)."""
    rng = np.random.default_rng(0) if rng is None else rng
    h, w = shape
    frac = toggling_fraction(H, shape) if lit is None else lit
    xs, ys, ts, ps = [], [], [], []
    for k in range(int(duration_s / (period_s / 2))):
        n = rng.poisson(events_per_toggle * frac)
        y, x = np.nonzero(n)
        reps = n[y, x]
        y, x = np.repeat(y, reps), np.repeat(x, reps)
        t = k * period_s / 2 + 3e-5 * y + rng.normal(0, 2e-4, y.size)
        xs.append(x), ys.append(y), ts.append(t), ps.append(np.full(y.size, k % 2 == 0))
    m = rng.poisson(noise_hz_px * h * w * duration_s)
    xs.append(rng.integers(0, w, m)), ys.append(rng.integers(0, h, m))
    ts.append(rng.uniform(0, duration_s, m)), ps.append(rng.random(m) < 0.5)
    x, y, t, p = (np.concatenate(a) for a in (xs, ys, ts, ps))
    keep = (t >= 0) & (t < duration_s)
    order = np.argsort(t[keep], kind='stable')
    t_ns = t0_ns + np.round(t[keep][order] * 1e9).astype(np.int64)
    return EventBatch.from_arrays(x[keep][order], y[keep][order], t_ns, p[keep][order],
                                  width=w, height=h, t0_ns=t0_ns)


def window_of(batch, index=0):
    return EventWindow(index, 0.0, float(batch.t[-1]) + 1e-6, batch)


def config(**changes):
    return Ibec3Config(board_cols=COLS, board_rows=ROWS, min_events=2000, **changes)


@pytest.mark.parametrize('period_s', [1 / 30, 1 / 24, 1 / 60])
def test_flash_period_of_a_toggling_screen(period_s):
    batch = flashing_events(board_homography(), period_s=period_s, duration_s=0.25)
    found = flash_period(batch.t, 0.0, 0.25)
    assert found.periodic and found.periodicity > 0.7
    # The rate repeats every half period too (ON bursts, OFF bursts); either is a
    # whole number of half periods, which is what accumulation needs.
    ratio = found.period_s / (period_s / 2)
    assert abs(ratio - round(ratio)) < 0.01 and round(ratio) in (1, 2), found


def test_random_events_have_no_flash_period():
    rng = np.random.default_rng(3)
    t = np.sort(rng.uniform(0, 0.2, 50000))
    assert not flash_period(t, 0.0, 0.2).periodic
    assert flash_period(t[:5], 0.0, 0.2).period_s is None       # too few events
    assert flash_period(t, 0.0, 0.0005).period_s is None        # too short a span


@pytest.mark.parametrize('angle_deg,scale', [(8.0, 17.3), (-21.0, 13.1), (3.0, 22.7)])
def test_filled_board_corners_are_sub_pixel(angle_deg, scale):
    H = board_homography(angle_deg=angle_deg, scale=scale)
    batch = flashing_events(H, duration_s=0.2, rng=np.random.default_rng(int(scale)))
    period = flash_period(batch.t, 0.0, 0.2)
    n = int(0.2 / period.period_s + 0.02)
    counts = flash_image(batch.x, batch.y, batch.t, 0.0, period.period_s, n, SHAPE)
    found = detect_flashing_board(counts, COLS, ROWS, **FLASH)
    assert found.reason is None and found.contrast > 0.8
    got = found.detection.corners
    truth = true_corners(H)
    # The same points, in some order (the board's handedness fixes it up to a turn).
    err = np.hypot(*(got[:, None] - truth[None]).transpose(2, 0, 1)).min(1)
    assert np.mean(err) < 0.1 and np.max(err) < 0.3, err
    plain = detect_flashing_board(counts, COLS, ROWS, **{**FLASH, 'refine': False})
    err_plain = np.hypot(*(plain.detection.corners[:, None] - truth[None]).transpose(
        2, 0, 1)).min(1)
    assert np.mean(err) <= np.mean(err_plain) + 0.01   # the symmetry fit does not hurt


def test_weak_flash_and_no_board_are_rejected_by_name():
    H = board_homography()
    batch = flashing_events(H, duration_s=0.2)
    counts = flash_image(batch.x, batch.y, batch.t, 0.0, 1 / 30, 6, SHAPE)
    # The still squares fire nearly as much (a board under flickering light, say).
    weak = detect_flashing_board(counts + 0.8 * counts.max() * (counts < counts.max() / 4),
                                 COLS, ROWS, **FLASH)
    assert weak.reason in ('low_flash_contrast', 'board_not_found')
    if weak.reason == 'low_flash_contrast':
        assert weak.contrast < 0.5
    wrong_size = detect_flashing_board(counts, COLS + 2, ROWS, **FLASH)
    assert wrong_size.reason == 'board_not_found' and wrong_size.detection is None
    blank = detect_flashing_board(np.zeros(SHAPE, np.float32), COLS, ROWS, **FLASH)
    assert blank.reason == 'board_not_found'


def test_pipeline_takes_the_flashing_stages_when_the_target_is_still():
    batch = flashing_events(board_homography(), duration_s=0.1)
    window = window_of(batch)
    for mode in ('flashing', 'auto'):
        result = process_window(window, config(target_motion=mode))
        assert result.accepted and result.target == 'flashing', (mode, result.reason)
        assert result.flash.periodic and result.flash_contrast > 0.8
        assert result.iwe.min() >= 0    # event counts, not a signed IWE
    moving = process_window(window, config(target_motion='moving'))
    assert moving.target == 'moving' and moving.reason in ('slow_motion', 'no_motion_gain')
    # Random events in flashing mode: named, not a crash.
    rng = np.random.default_rng(1)
    t_ns = 10**12 + np.sort(rng.integers(0, 10**8, 20000))
    noise = EventBatch.from_arrays(rng.integers(0, 240, 20000), rng.integers(0, 180, 20000),
                                   t_ns, rng.random(20000) < 0.5, width=240, height=180)
    assert process_window(window_of(noise), config(target_motion='flashing')).reason == \
        'not_flashing'


def test_moving_board_stays_on_the_moving_stages_in_auto(sim_recording, monkeypatch):
    from ibec3_ros.core import pipeline
    from ibec3_ros.core.events import iter_windows
    tried = []

    def spy(window, config):
        tried.append(window.index)
        return flashing_stages(window, config)
    flashing_stages = pipeline._process_flashing
    monkeypatch.setattr(pipeline, '_process_flashing', spy)
    cfg = Ibec3Config(target_motion='auto')
    windows = [w for _, w in zip(range(60), iter_windows(
        sim_recording.events, window_s=cfg.window_s, overlap=cfg.window_overlap))]
    results = [process_window(w, cfg) for w in windows]
    assert any(r.accepted for r in results)
    assert all(r.target == 'moving' for r in results if r.accepted)
    # A board's lattice found on a sharp IWE: its squares passing by make the event rate
    # periodic, which is no flashing screen's (such windows exist here, or this proves
    # nothing), and the flashing stages are not tried on them.
    seen = {w.index for w, r in zip(windows, results)
            if r.reason in pipeline.MOVING_BOARD_SEEN
            and flash_period(w.events.t, w.t_start, w.t_end).periodic}
    assert seen and not seen & set(tried)


def test_one_view_per_held_pose():
    H1, H2 = board_homography(), board_homography(angle_deg=-15.0, origin=(60.2, 50.9))
    session = CalibrationSession(config(target_motion='flashing'), SHAPE[1], SHAPE[0])
    k = 0
    for H, seed in ((H1, 1), (H1, 2), (H1, 3), (H2, 4), (H2, 5), (H1, 6)):
        batch = flashing_events(H, duration_s=0.1, rng=np.random.default_rng(seed))
        assert session.process(window_of(batch, k)).accepted
        k += 1
    assert len(session.views) == 2
    assert [v.windows for v in session.views.views] == [4, 2]
    assert session.stats.views_added == 2 and session.stats.views_merged == 4
    # Averaging brings the corners closer to the truth than one window's.
    truth = true_corners(H1)
    err = np.hypot(*(session.views.views[0].corners[:, None] - truth[None]).transpose(
        2, 0, 1)).min(1)
    assert np.mean(err) < 0.06


def test_held_pose_views_respect_max_views():
    db = ViewDatabase(COLS, ROWS, SHAPE[1], SHAPE[0], min_distance=0.2, min_views=4,
                      ready_views=40, max_views=4)

    class Detection:
        def __init__(self, shift):
            self.corners = true_corners(board_homography()) + shift
    outcomes = [db.offer_held_pose(Detection(np.array([3.0 * k, 0.0])), t_ref_ns=k,
                                   window_index=k) for k in range(6)]
    assert outcomes == ['added'] * 4 + ['redundant'] * 2
    assert db.offer_held_pose(Detection(np.array([0.3, 0.0])), t_ref_ns=9,
                              window_index=9) == 'merged'
    assert db.views[0].windows == 2
