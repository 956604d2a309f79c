"""Frame cameras: corners on rendered frames, corner velocities, windows at frame times."""

from dataclasses import replace

import numpy as np
from hypothesis import given, settings, strategies as st

from ibec3_ros.config import Ibec3Config
from ibec3_ros.core.events import EventBatch
from ibec3_ros.core.frames import (_board_search, _symmetric_corners, find_frame_corners,
                                   frame_velocities)
from ibec3_ros.offline_rig import RigInput, _windows_at
from ibec3_ros.sim import Trajectory, preset
from ibec3_ros.sim.frames import render_frame
from ibec3_ros.sim.rig import SeenFrom, rig_frames, rig_preset


def test_frame_corners_are_where_the_board_is_and_numbered_like_the_iwes():
    spec = preset('davis346_paper', duration_s=2.0, seed=4)
    traj = Trajectory(spec, np.random.default_rng(4))
    rays = spec.camera.pixel_rays().astype(np.float32)
    rng = np.random.default_rng(0)
    found = 0
    for t in np.arange(0.1, 2.0, 0.2):
        truth = traj.project_corners(float(t))
        frame = render_frame(spec, traj, float(t), exposure_s=0.0, noise=0.01, rng=rng,
                             rays=rays)
        corners = find_frame_corners(frame, spec.board.cols, spec.board.rows)
        if corners is None:
            continue
        found += 1
        # order_grid's numbering: the first corner is the board's top-left for rolls
        # under 90 degrees (the simulated hand rolls it by up to 35).
        assert np.median(np.linalg.norm(corners - truth, axis=1)) < 0.1
    assert found >= 6


def _vga_frames(seconds: float, seed: int, noise: float = 0.01):
    """(frame, true corners) of the davis346_frame rig's VGA camera: 20 Hz, 5 ms of
    motion blur, ``noise`` (std, share of full scale)."""
    rig = rig_preset('davis346_frame', duration_s=seconds, seed=seed)
    rig = replace(rig, frames=(replace(rig.frames[0], noise=noise),))
    traj = Trajectory(rig.first, np.random.default_rng(seed))
    fc = rig.frames[0]
    seen = SeenFrom(traj, replace(rig.first, camera=fc.camera), fc.rotation, fc.translation)
    for stamp, frame in rig_frames(rig, traj, 0):
        mid_s = (stamp - rig.first.t0_ns) * 1e-9 - fc.clock_offset_s
        yield frame, seen.project_corners(mid_s)


def test_frame_corners_on_blurred_vga_frames_are_refined_to_hundredths_of_a_pixel():
    cols, rows = 8, 6
    errors = []
    for frame, truth in _vga_frames(2.0, seed=3):
        corners = find_frame_corners(frame, cols, rows)
        if corners is not None:
            errors.append(np.linalg.norm(corners - truth, axis=1))
    assert len(errors) >= 10
    errors = np.concatenate(errors)
    # Searched at half size, refined by symmetry at full size: median 0.018 px, largest
    # 0.09 (OpenCV's own corners, with its accuracy flag: 0.054 and 0.55).
    assert np.median(errors) < 0.035 and errors.max() < 0.3


def test_noisy_frames_keep_their_boards():
    # 15 % of noise: the symmetry check must not refuse the boards the search finds
    # (their corners' least symmetry 0.73-0.9 here; a grid a row off shows none).
    cols, rows = 8, 6
    searched = kept = 0
    for frame, truth in _vga_frames(2.0, seed=3, noise=0.15):
        searched += _board_search(frame, cols, rows) is not None
        corners = find_frame_corners(frame, cols, rows)
        if corners is not None:
            kept += 1
            assert np.median(np.linalg.norm(corners - truth, axis=1)) < 0.3
    assert searched >= 10 and kept == searched


def test_a_grid_that_took_the_boards_edge_for_a_row_is_refused():
    cols, rows = 8, 6
    frame, truth = next((f, t) for f, t in _vga_frames(2.0, seed=3)
                        if find_frame_corners(f, cols, rows) is not None)
    grid = truth.reshape(rows, cols, 2)
    # A rough start refines onto the true corners.
    start = truth + np.random.default_rng(0).uniform(-0.7, 0.7, truth.shape)
    refined = _symmetric_corners(frame, start, cols, rows)
    assert refined is not None and np.linalg.norm(refined - truth, axis=1).max() < 0.1
    # The grid shifted by a row: its last row lies on the board's outer edge, where a
    # square ends and no other begins.
    shifted = np.concatenate([grid[1:], grid[-1:] + (grid[-1:] - grid[-2:-1])])
    assert _symmetric_corners(frame, shifted.reshape(-1, 2), cols, rows) is None


@settings(max_examples=40, deadline=None)
@given(vx=st.floats(-800, 800), vy=st.floats(-800, 800), n=st.integers(2, 8),
       flip=st.lists(st.booleans(), min_size=8, max_size=8))
def test_frame_velocities_of_a_board_gliding_at_constant_speed(vx, vy, n, flip):
    stamps = np.arange(n) * 50_000_000 + 10**18
    base = np.stack(np.meshgrid(np.arange(8) * 20.0, np.arange(6) * 20.0), -1).reshape(-1, 2)
    corners = [base + np.array([vx, vy]) * 0.05 * k for k in range(n)]
    # Some frames numbered from the other end: the velocities must not care.
    corners = [c[::-1] if f else c for c, f in zip(corners, flip)]
    for k, v in enumerate(frame_velocities(stamps, corners)):
        expected = np.array([vx, vy])
        assert v.shape == (48, 2)
        # In frame k's own numbering, every corner moves at (vx, vy).
        assert np.allclose(v, expected, atol=1e-6 * (1 + abs(vx) + abs(vy)))
    # A frame alone (its neighbours too far) has no velocity.
    lone = frame_velocities(np.array([0, 10**9]), corners[:1] * 2)
    assert lone == [None, None]


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10**6), cuts=st.integers(1, 12))
def test_windows_at_frame_times_hold_exactly_the_events_around_them(
        tmp_path_factory, seed, cuts):
    from ibec3_ros.io.bag import write_event_bag
    rng = np.random.default_rng(seed)
    n = 4000
    t_ns = np.sort(rng.integers(0, 1_000_000, n)) * 1000 + 10**18   # microseconds
    events = EventBatch.from_arrays(rng.integers(0, 64, n).astype(np.uint16),
                                    rng.integers(0, 48, n).astype(np.uint16), t_ns,
                                    rng.choice(np.array([-1, 1], np.int8), n),
                                    width=64, height=48)
    bag = write_event_bag(tmp_path_factory.mktemp('w') / 'b', events, rate_hz=cuts * 2.0)
    stamps = sorted(int(s) for s in rng.integers(10**18, 10**18 + 10**9, 6))
    config = Ibec3Config(window_s=0.1)
    got = {w.index: w for w in _windows_at(RigInput(bag), config, stamps)}
    for k, stamp in enumerate(stamps):
        inside = (t_ns >= stamp - 50_000_000) & (t_ns < stamp + 50_000_000)
        if not inside.any():
            assert k not in got
            continue
        w = got[k]
        assert len(w.events) == inside.sum()
        assert np.array_equal(w.events.x, events.x[inside])
        assert w.t_start == 0.0 and abs(w.t_end - 0.1) < 1e-12
        assert w.events.t0_ns == stamp - 50_000_000
