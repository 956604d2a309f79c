"""The benchmarks' own measures (benchmarks/): what their tables report."""

import numpy as np
import pytest

# The repository's benchmarks/ (run from its root, as make test does); a package
# installed by colcon has no benchmarks to test.
pytest.importorskip('benchmarks.rig', reason='the repository\'s benchmarks/ is not on the path')

from benchmarks.rig import _pose_errors  # noqa: E402
from ibec3_ros import sim as S  # noqa: E402
from ibec3_ros.core.camera import ray_error  # noqa: E402
from ibec3_ros.sim.rig import RigCamera  # noqa: E402


def test_pose_errors_in_the_cameras_frames_leave_out_what_the_intrinsics_turn():
    """Cameras whose principal points are off turn their frames; extrinsics estimated
    with those intrinsics are the turned frames' pose: exact there, off against the
    true frames by about the two turns."""
    cam = S.PRESETS['davis346_paper'].camera
    truth = RigCamera(cam, rotation_deg=(0.3, -3.0, 0.4), translation_m=(-0.1, 0.001, 0.002))
    left = ray_error(cam, cam.with_K(cam.K + [[0, 0, 1.5], [0, 0, 0], [0, 0, 0]]), step_px=4)
    right = ray_error(cam, cam.with_K(cam.K + [[0, 0, 0], [0, 0, -2], [0, 0, 0]]), step_px=4)
    a0, a1 = left.rotation, right.rotation
    R, t = a1.T @ truth.rotation @ a0, a1.T @ np.asarray(truth.translation_m)
    errors = _pose_errors(truth, R, t, (left, right))
    assert errors['rotation_err_deg_in_frames'] < 1e-9
    assert errors['translation_err_pct_in_frames'] < 1e-9
    # 1.5 px and 2 px of principal point at f = 292 px: turns of 0.29 and 0.39 deg, about
    # different axes; camera 1's turn is about x, which the baseline (along x) hardly sees.
    assert 0.3 < errors['rotation_err_deg'] < 0.6
    assert 0 < errors['translation_err_pct'] < 0.1
    plain = _pose_errors(truth, truth.rotation, np.asarray(truth.translation_m))
    assert plain == pytest.approx({'rotation_err_deg': 0.0, 'translation_err_pct': 0.0},
                                  abs=1e-9)


def test_a_view_read_with_wrong_marker_ids_is_caught_against_the_truth():
    """benchmarks.zoo.view_id_errors: a view whose corners are the board's as it was a
    few milliseconds before its stamp (a late readout) counts as right and its lag is
    measured; the same corners numbered one square over (a misread marker) as wrong;
    a partial view's unseen corners are left out."""
    from dataclasses import replace
    from types import SimpleNamespace

    from benchmarks.zoo import charuco_board, view_id_errors
    from ibec3_ros.core.views import View
    from ibec3_ros.sim import Trajectory

    spec = S.preset('davis346_paper', duration_s=1.0, seed=3)
    spec = replace(spec, board=charuco_board(spec.board))
    sim = SimpleNamespace(spec=spec, trajectory=Trajectory(spec, np.random.default_rng(3)))
    cols, rows = spec.board.corner_grid

    def view(t_s, corners):
        return View(corners=corners, params=np.zeros(4), sharpness_px=2.0,
                    t_ref_ns=spec.t0_ns + int(round(t_s * 1e9)), window_index=0)
    t_s = 0.4
    late = sim.trajectory.project_corners(t_s - 0.004)
    moved = np.linalg.norm(late - sim.trajectory.project_corners(t_s), axis=1)
    assert np.median(moved) > 0.5          # the board moves: the lag is measurable
    shifted = np.full((rows, cols, 2), np.nan)
    shifted[:, 1:] = late.reshape(rows, cols, 2)[:, :-1]
    partial = late.copy()
    partial[:cols] = np.nan
    result = view_id_errors(sim, [view(t_s, late), view(t_s, partial)], search_s=0.01)
    assert result['views_wrong_id'] == 0 and result['views_off_at_stamp'] == 0
    assert result['view_corner_error_px'] < 0.05
    assert result['view_lag_ms'] == pytest.approx(4.0, abs=0.1)
    result = view_id_errors(sim, [view(t_s, late), view(t_s, shifted.reshape(-1, 2))],
                            search_s=0.01)
    assert result['views_wrong_id'] == 1 and result['views_off_at_stamp'] == 1


def test_the_marker_reading_share_counts_sharp_windows_only():
    from benchmarks.zoo import _marker_reading
    rows = [dict(windows=50, rejections={'blurry': 10, 'slow_motion': 5, 'markers_not_found': 7,
                                         'spacing_irregular': 3}, views_wrong_id=0),
            dict(windows=30, rejections={'markers_not_found': 1}, views_wrong_id=2,
                 views_off_at_stamp=3, view_lag_max_ms=41.6)]
    # 35 + 30 sharp windows, 8 of them unread
    assert _marker_reading(rows) == ('; markers read on 88 % of 65 sharp windows, 2 views '
                                     'kept with a wrong ID (3 off by a step at their stamp: '
                                     'the board as it was up to 42 ms before it)')
    assert _marker_reading([dict(windows=5, rejections={})]) == ''


def test_bench_seeds_take_a_count_a_range_or_a_list_and_refuse_anything_else(monkeypatch):
    from benchmarks.zoo import bench_seeds
    monkeypatch.delenv('IBEC3_BENCH_SEEDS', raising=False)
    assert bench_seeds() == [1, 2, 3]
    for text, seeds in (('2', [1, 2]), ('4-6', [4, 5, 6]), ('4,7', [4, 7]),
                        (' 5 ', [1, 2, 3, 4, 5])):
        monkeypatch.setenv('IBEC3_BENCH_SEEDS', text)
        assert bench_seeds() == seeds
    for bad in ('0', 'four', '6-4', '0,1'):
        monkeypatch.setenv('IBEC3_BENCH_SEEDS', bad)
        with pytest.raises(SystemExit, match='IBEC3_BENCH_SEEDS'):
            bench_seeds()


def test_bench_options_are_a_json_object_and_give_a_run_its_own_label(monkeypatch):
    from benchmarks import zoo
    monkeypatch.delenv('IBEC3_BENCH_LABEL', raising=False)
    monkeypatch.delenv('IBEC3_BENCH_OPTIONS', raising=False)
    assert zoo.bench_options() == {}
    plain = zoo._label()
    monkeypatch.setenv('IBEC3_BENCH_OPTIONS', '{"window_overlap": 0.5}')
    assert zoo.bench_options() == {'window_overlap': 0.5}
    assert zoo._label().startswith(plain) and zoo._label() != plain
    for bad in ('[1]', '{window_overlap: 0.5}'):
        monkeypatch.setenv('IBEC3_BENCH_OPTIONS', bad)
        with pytest.raises(SystemExit, match='IBEC3_BENCH_OPTIONS'):
            zoo.bench_options()


class _DiesWhenSimulated:
    """A recording whose simulation ends the worker process (as the kernel's OOM killer
    does): its repr is the simulation cache's key."""

    name = 'dies'
    camera = type('Camera', (), {'width': 8, 'height': 6})

    def __repr__(self):
        import os
        os._exit(9)


def test_a_zoo_run_outlives_a_worker_that_dies(monkeypatch, tmp_path):
    from benchmarks import zoo
    monkeypatch.setattr(zoo, 'RESULTS', tmp_path)
    monkeypatch.setenv('IBEC3_BENCH_LABEL', 'dies')
    monkeypatch.setenv('IBEC3_BENCH_JOBS', '2')
    tasks = [('zoo', f'lens{k}', 'ideal', 1, _DiesWhenSimulated()) for k in range(3)]
    rows = zoo._run(tasks, 'zoo')
    assert sorted(r['lens'] for r in rows) == ['lens0', 'lens1', 'lens2']
    assert all('worker process died' in r['error'] for r in rows)
    # Kept: a resumed run does not try them again.
    kept = (tmp_path / 'zoo-dies.jsonl').read_text().splitlines()
    assert len(kept) == 3
    assert len(zoo._run(tasks, 'zoo')) == 3
