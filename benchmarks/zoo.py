"""Accuracy over real lenses: the lens zoo, and the recordings an outside check used.

``python -m benchmarks.run zoo`` (``make bench zoo``): every event camera of
``shared/data/lens_zoo/lenses.yaml`` (30 published calibrations of real event cameras,
the frame cameras of their rigs left out) simulated at its own resolution with a board
and distances that suit it (:func:`ibec3_ros.sim.camera_scene`), with the
``ideal`` and ``indoor`` sensors, ``IBEC3_BENCH_SEEDS`` seeds (3); calibrated fully
automatically from events, and from rendered frames of the same motion beside.

``python -m benchmarks.run scenarios``: four recordings of the kind an independent
check found the package worse on than before (the paper's lens whose fitted polynomial
turns back in the image corners with a 6x4 board; the same lens waved 2.5x faster; a
long lens whose board is often cut by the image border; a fisheye whose board stays in
a quarter of the image).

Every error is against the simulator's truth: the mean ray error over the pixels the
board reached (``covered``) and over every pixel where the true model has a ray
(``whole``), focal length and principal point. Each run is written to
``.cache/bench/zoo/<label>.jsonl`` (label: ``IBEC3_BENCH_LABEL``, default the git
commit); ``IBEC3_BENCH_BASELINE=<label>`` prints a baseline run's figures beside.
Simulations are cached in ``.cache/bench`` unless ``IBEC3_BENCH_CACHE=0`` (for a short
disk: a VGA recording takes 0.5-1.3 GB there).
"""

from __future__ import annotations

from dataclasses import replace
import hashlib
import json
import multiprocessing
import os
from pathlib import Path
import subprocess
import time
from typing import Callable

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
CACHE = ROOT / '.cache' / 'bench'
RESULTS = CACHE / 'zoo'
SHARED_DATA = Path(os.environ.get('IBEC3_SHARED_DATA', ROOT.parent / 'shared' / 'data'))
ZOO = SHARED_DATA / 'lens_zoo' / 'lenses.yaml'
ZOO_SECONDS = 8.0
SCENARIO_SECONDS = 12.0
SENSORS = ('ideal', 'indoor')
# The DAVIS346's readout limit of the indoor sensor, scaled to larger sensors' pixel
# counts (their data sheets give more: DVXplorer 165 M, Prophesee Gen4 over 1000 M
# events/s); never below the DAVIS346's 12 M.
_DAVIS346_PIXELS = 346 * 260


def cached_simulation(spec):
    """Simulate ``spec`` once: SimulationResult, cached in ``.cache/bench`` by the spec's
    repr (written atomically). ``IBEC3_BENCH_CACHE=0`` reads the cache but adds nothing to
    it: a VGA recording takes 0.5-1.3 GB there, an HD one more."""
    from ibec3_ros.core.events import EventBatch
    from ibec3_ros.sim import SimulationResult, Trajectory, simulate
    key = hashlib.sha1(repr(spec).encode()).hexdigest()[:10]
    path = CACHE / f'{spec.name}_{spec.seed}_{spec.duration_s:g}s_{key}.npz'
    if path.exists():
        d = np.load(path)
        ev = EventBatch(d['x'], d['y'], d['t'], d['p'], spec.t0_ns, spec.camera.width,
                        spec.camera.height)
        return SimulationResult(ev, spec, Trajectory(spec, np.random.default_rng(spec.seed)),
                                int(d['renders']))
    print(f'  simulating {spec.name} seed {spec.seed} ({spec.duration_s:g} s) ...', flush=True)
    res = simulate(spec)
    if os.environ.get('IBEC3_BENCH_CACHE', '1') == '0':
        return res
    CACHE.mkdir(parents=True, exist_ok=True)
    ev = res.events
    tmp = path.with_name(path.name + f'.{os.getpid()}.tmp.npz')
    np.savez(tmp, x=ev.x, y=ev.y, t=ev.t, p=ev.p, renders=res.renders)
    os.replace(tmp, path)
    return res


def zoo_lenses():
    """The lens zoo's event cameras (PublishedLens), or [] when the file is absent."""
    from ibec3_ros.sim import load_lenses
    return load_lenses(ZOO) if ZOO.exists() else []


def _scaled_sensor(spec):
    sensor = spec.sensor
    pixels = spec.camera.width * spec.camera.height
    if sensor.max_rate_eps > 0 and pixels > _DAVIS346_PIXELS:
        sensor = replace(sensor, max_rate_eps=sensor.max_rate_eps * pixels / _DAVIS346_PIXELS)
    return replace(spec, sensor=sensor)


def zoo_spec(lens, sensor: str, seed: int, seconds: float = ZOO_SECONDS):
    """The simulation of one zoo lens (a PublishedLens) with a sensor preset and seed."""
    from ibec3_ros.sim import camera_scene
    spec = camera_scene(lens.camera, name=f'zoo_{lens.name}', sensor=sensor,
                        duration_s=seconds, seed=seed)
    return _scaled_sensor(spec)


def scenario_specs(seed: int, sensor: str, seconds: float = SCENARIO_SECONDS) -> dict:
    """The four recordings of the outside check, by name: SimulationSpec each."""
    from ibec3_ros.sim import PRESETS, BoardSpec, MotionSpec, camera_scene
    lenses = {lens.name: lens.camera for lens in zoo_lenses()}
    # The paper's own frame-based lens (k3 -0.233: folds in the outermost corners). Without
    # the lens zoo the preset's lens (which does not fold) stands in, under another name:
    # its rows must never be read as, or resumed into, the paper lens's.
    paper = lenses.get('ibec3_paper_davis346_gt_frame')
    lens = 'paper lens'
    if paper is None:
        paper, lens = PRESETS['davis346_paper'].camera, 'preset lens (no lens zoo)'
    common = dict(sensor=sensor, duration_s=seconds, seed=seed)
    fast = MotionSpec(sweep_hz=(1.25, 3.25))
    return {
        f'{lens}, 6x4 board': camera_scene(
            paper, name='scenario_paper_6x4',
            board=BoardSpec(cols=6, rows=4, square_size_m=0.04), **common),
        f'{lens}, 2.5x faster': camera_scene(paper, name='scenario_paper_fast',
                                             motion=fast, **common),
        # A long lens; the board's centre sweeps past the image border.
        'long lens, board cut': camera_scene(
            PRESETS['davis346_narrow'].camera, name='scenario_long_cut', fill=(0.45, 0.8),
            motion=MotionSpec(sweep=1.15), **common),
        # A fisheye whose board stays in the lower right quarter of the image.
        'fisheye, quarter': camera_scene(
            PRESETS['davis346_fisheye'].camera, name='scenario_fisheye_quarter',
            fill=(0.28, 0.38), motion=MotionSpec(sweep=0.25, sweep_center=(0.4, 0.4)),
            **common),
    }


def board_reached(sim, step_s: float = 0.01) -> np.ndarray:
    """Pixels the board's checkered area reached during the recording, (H, W) bool."""
    from ibec3_ros.core.calibration import covered_region
    spec = sim.spec
    corners = []
    for t in np.arange(0.0, spec.duration_s, step_s):
        R, T = sim.trajectory.pose(float(t))
        from ibec3_ros.sim import board_object_points
        pts = board_object_points(spec.board) @ R.T + T
        if np.all(pts[:, 2] > 1e-3):
            corners.append(spec.camera.project(pts))
    return covered_region(corners, *spec.board.corner_grid, spec.camera.size,
                          squares=1)


def view_id_errors(sim, views, search_s: float = 0.1) -> dict:
    """Each kept view's corners against the board's true corners.

    A marker board's IDs fix which corner is which; a corner read with a wrong ID lands
    at least a square (a ChArUco board) or a tag and its gap (an AprilGrid) from its true
    place. A view's corners are compared with the truth at the instant within
    ``search_s`` of its reference time that fits them best (a saturated readout stamps
    events late: the view then shows the board as it was milliseconds before its stamp,
    rightly numbered); a view with any corner farther from the truth there than half the
    median step between true neighbours (a square; a tag) is counted as wrongly
    identified, and one that far off at its own stamp as off there. (A misread that
    shifts every corner along the motion by what the board moves within ``search_s``
    would pass for a lag.) Returns both counts, the median over views of their median corner error
    at the best instant, px, and the median and largest time between it and the
    reference time, ms (the events' lag)."""
    cols, rows = sim.spec.board.corner_grid
    wrong, off, medians, lags = 0, 0, [], []
    offsets = np.linspace(-search_s, search_s, 201)
    fine = np.linspace(-0.001, 0.001, 41)
    for view in views:
        t_s = (view.t_ref_ns - sim.spec.t0_ns) * 1e-9
        corners = np.asarray(view.corners, float).reshape(-1, 2)
        mask = np.isfinite(corners[:, 0])
        if not mask.any():
            continue

        def error_at(dt):
            return np.linalg.norm(corners[mask] - sim.trajectory.project_corners(t_s + dt)[mask],
                                  axis=1)

        def median_at(dt):
            return float(np.median(error_at(dt)))
        best = min(offsets, key=median_at)
        best = min(best + fine, key=median_at)
        truth = sim.trajectory.project_corners(t_s + best)
        grid = truth.reshape(rows, cols, 2)
        steps = [np.linalg.norm(np.diff(grid, axis=a), axis=2).ravel() for a in (0, 1)]
        step = float(np.median(np.concatenate(steps)))
        error = error_at(best)
        wrong += int(error.max() > 0.5 * step)
        off += int(error_at(0.0).max() > 0.5 * step)
        medians.append(float(np.median(error)))
        lags.append(-1e3 * best)
    if not medians:
        return {'views_wrong_id': 0, 'views_off_at_stamp': 0}
    return {'views_wrong_id': wrong, 'views_off_at_stamp': off,
            'view_corner_error_px': float(np.median(medians)),
            'view_lag_ms': float(np.median(lags)), 'view_lag_max_ms': float(np.max(lags))}


def _errors(truth, estimate, reached) -> dict:
    from ibec3_ros.core.camera import ray_error
    whole = ray_error(truth, estimate)
    covered = ray_error(truth, estimate, region=reached)
    return {'focal_pct': float(np.max(np.abs(whole.focal_error_pct))),
            'pp_px': whole.principal_point_error_px, 'ray_covered_px': covered.mean_px,
            'ray_whole_px': whole.mean_px, 'ray_whole_p95_px': whole.p95_px,
            'valid_pct': 100 * estimate.valid_fraction()}


def evaluate(task: tuple) -> list[dict]:
    """Events and frames calibration of one simulated recording: a row per method.

    ``task``: (group, label, sensor, seed, spec), then optionally the configuration's
    options (a dict) and whether to calibrate from frames too (default True)."""
    import cv2
    from benchmarks.frames import frame_calibration
    from ibec3_ros.config import Ibec3Config
    from ibec3_ros.core import CalibrationSession, iter_windows
    from ibec3_ros.errors import CalibrationError
    cv2.setNumThreads(1)
    group, label, sensor, seed, spec, *more = task
    options = {**(more[0] if more else {}), **bench_options()}
    with_frames = (more[1] if len(more) > 1 else True) and bench_frames()
    start = time.perf_counter()
    sim = cached_simulation(spec)
    simulated = time.perf_counter() - start
    reached = board_reached(sim)
    model = spec.camera.model
    base = dict(group=group, lens=label, sensor=sensor, seed=seed, model=model,
                width=spec.camera.width, height=spec.camera.height,
                reached_pct=100 * float(reached.mean()), events=len(sim.events))
    rows = []
    cfg = Ibec3Config(distortion_model=model, **spec.board.config_params, **options)
    t0 = time.perf_counter()
    session = CalibrationSession(cfg, spec.camera.width, spec.camera.height)
    for window in iter_windows(sim.events, window_s=cfg.window_s, overlap=cfg.window_overlap):
        session.process(window)
    row = dict(base, method='events', windows=session.stats.windows_processed,
               rejections=dict(session.stats.rejections))
    try:
        result = session.calibrate(require_ready=False)
        row.update(_errors(spec.camera, result.camera, reached), views=len(result.views_used),
                   fixed_terms=list(result.fixed_terms),
                   leading=session.stats.leading_event_windows,
                   partial_views=sum(session.views.views[k].partial
                                     for k in result.views_used),
                   support=result.support.as_dict() if getattr(result, 'support', None)
                   else None)
        if getattr(result, 'expected_error', None) is not None:
            row.update(expected_covered_px=result.expected_error.covered_px,
                       expected_valid_px=result.expected_error.valid_px)
        if cfg.marker_board is not None:
            row.update(view_id_errors(sim, session.views.views))
    except CalibrationError as err:
        row.update(error=str(err), views=len(session.views))
    row['seconds'] = time.perf_counter() - t0
    rows.append(row)
    if not with_frames:
        rows[0]['simulated_s'] = simulated
        return rows
    t0 = time.perf_counter()
    try:
        frames, detected, used = frame_calibration(sim, exposure_s=0.005, noise=0.01,
                                                   model=model)
        rows.append(dict(base, method='frames', views=used, detected=detected,
                         fixed_terms=list(frames.fixed_terms),
                         seconds=time.perf_counter() - t0,
                         **_errors(spec.camera, frames.camera, reached)))
    except CalibrationError as err:
        rows.append(dict(base, method='frames', error=str(err)))
    rows[0]['simulated_s'] = simulated
    return rows


def _label() -> str:
    label = os.environ.get('IBEC3_BENCH_LABEL')
    if label:
        return label
    options = bench_options()
    if options:     # never resumed into, or read as, the defaults' run
        return _commit_label() + '-' + hashlib.sha1(
            json.dumps(options, sort_keys=True).encode()).hexdigest()[:8]
    return _commit_label()


def _commit_label() -> str:
    try:
        out = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], cwd=ROOT, check=True,
                             capture_output=True, text=True).stdout.strip()
        dirty = subprocess.run(['git', 'status', '--porcelain', '--', 'ibec3_ros'], cwd=ROOT,
                               capture_output=True, text=True).stdout.strip()
        return out + ('-dirty' if dirty else '')
    except (OSError, subprocess.CalledProcessError):
        return 'run'


def _run(tasks: list[tuple], name: str) -> list[dict]:
    """Evaluate tasks in worker processes (``IBEC3_BENCH_JOBS``, default 2), appending
    every row to the run's JSON-lines file as it comes."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f'{name}-{_label()}.jsonl'
    done = {}
    if path.exists():   # resume: tasks already in the file are not run again
        for line in path.read_text().splitlines():
            row = json.loads(line)
            key = (row['group'], row['lens'], row['sensor'], row['seed'])
            done.setdefault(key, []).append(row)
    todo = [t for t in tasks if (t[0], t[1], t[2], t[3]) not in done]
    print(f'  {len(tasks)} recordings, {len(tasks) - len(todo)} already in {path}', flush=True)
    rows = [r for rows in done.values() for r in rows]
    jobs = int(os.environ.get('IBEC3_BENCH_JOBS', '2'))
    with path.open('a') as out:
        def keep(result: list[dict]) -> None:
            for row in result:
                out.write(json.dumps(row) + '\n')
            out.flush()
            ev = result[0]
            print(f'  {ev["lens"]} {ev["sensor"]} seed {ev["seed"]}: '
                  + (f'{ev["views"]} views, ray {ev["ray_covered_px"]:.3f} / '
                     f'{ev["ray_whole_px"]:.3f} px' if 'error' not in ev else ev['error'])
                  + f' ({ev.get("simulated_s", 0):.0f} s simulating, {ev["seconds"]:.0f} s '
                  'calibrating)', flush=True)
            rows.extend(result)

        # A worker that dies (an HD `indoor` simulation outgrows 23 GB) breaks the pool
        # and fails every task in it. Those that had not started go on in a new pool;
        # those that had are run again one at a time, and one that dies alone gets a row
        # saying so (kept, so that a resumed run does not try it again).
        pending, suspects = list(todo), []
        while pending:
            pending, started = _evaluated(pending, jobs, keep)
            if pending and not started:
                raise RuntimeError('the benchmark\'s worker processes die before a task starts')
            suspects += started
        for task in suspects:
            if _evaluated([task], 1, keep)[1]:
                keep([dict(group=task[0], lens=task[1], sensor=task[2], seed=task[3],
                           method='events', width=task[4].camera.width,
                           height=task[4].camera.height, views=0, seconds=0.0,
                           error='the worker process died (out of memory?)')])
    return rows


def _started(marks: str, index: int, task: tuple) -> list[dict]:
    Path(marks, str(index)).touch()
    return evaluate(task)


def _evaluated(tasks: list[tuple], jobs: int, keep: Callable[[list[dict]], None]
               ) -> tuple[list[tuple], list[tuple]]:
    """:func:`evaluate` each task in ``jobs`` worker processes (one task each), passing
    the results to ``keep`` as they come. Returns the tasks a worker's death lost: those
    not started, and those started (one of them killed it)."""
    import tempfile
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool
    lost = []
    with tempfile.TemporaryDirectory() as marks, ProcessPoolExecutor(
            jobs, mp_context=multiprocessing.get_context('spawn'),
            max_tasks_per_child=1) as pool:
        futures = {pool.submit(_started, marks, k, task): k for k, task in enumerate(tasks)}
        for future in as_completed(futures):
            try:
                keep(future.result())
            except BrokenProcessPool:
                lost.append(futures[future])
        started = {int(name) for name in os.listdir(marks)}
    return ([tasks[k] for k in lost if k not in started],
            [tasks[k] for k in lost if k in started])


def _baseline(name: str) -> dict:
    label = os.environ.get('IBEC3_BENCH_BASELINE')
    if not label:
        return {}
    path = RESULTS / f'{name}-{label}.jsonl'
    if not path.exists():
        print(f'  (baseline {path} not found)')
        return {}
    out = {}
    for line in path.read_text().splitlines():
        row = json.loads(line)
        out.setdefault((row['group'], row['lens'], row['sensor'], row['method']), []).append(row)
    return out


def _cell(rows: list[dict], key: str, fmt: str) -> str:
    """Median and worst seed of ``key``: 'median / worst' (failures count as worst)."""
    values = [r[key] for r in rows if key in r]
    failed = len(rows) - len(values)
    if not values:
        return 'fails'
    text = f'{fmt.format(np.median(values))} / {fmt.format(max(values))}'
    return text + (f' ({failed} failed)' if failed else '')


def print_table(rows: list[dict], baseline: dict, title: str) -> None:
    """Per lens, sensor and method: views, focal %, principal point, ray error over the
    reached pixels and the whole image, and (events) the ray error the calibration
    expects of itself where its views were; median / worst seed."""
    seeds = sorted({r['seed'] for r in rows})
    print(f'\n{title}: median / worst of seeds {", ".join(map(str, seeds))} '
          '(ray error in px at the true focal length)')
    head = (f'{"lens":40s} {"sensor":7s} {"method":9s} {"views":>9s} {"focal %":>13s} '
            f'{"pp px":>13s} {"ray covered":>15s} {"ray whole":>15s}'
            + (f' {"expected":>15s}' if any('expected_covered_px' in r for r in rows) else ''))
    print(head)
    groups: dict = {}
    for r in rows:
        groups.setdefault((r['group'], r['lens'], r['sensor'], r['method']), []).append(r)
    order = sorted(groups, key=lambda k: (k[0], groups[k][0]['width'] * groups[k][0]['height'],
                                          k[1], k[2], k[3]))
    for key in order:
        sel = groups[key]
        print(_table_line(key[1], key[2], key[3], sel))
        if key in baseline:
            print(_table_line('', '', 'before', baseline[key]))
    ratios = {}
    for r in rows:
        if r.get('expected_covered_px') and 'ray_covered_px' in r:
            ratios.setdefault(r['sensor'], []).append(r['ray_covered_px']
                                                      / r['expected_covered_px'])
    for sensor, values in sorted(ratios.items()):
        print(f'{sensor}: true ray error / expected over {len(values)} recordings: median '
              f'{np.median(values):.2f}, {min(values):.2f}-{max(values):.2f}, above 2: '
              f'{sum(v > 2 for v in values)}')


def _table_line(lens: str, sensor: str, method: str, rows: list[dict]) -> str:
    views = [r.get('views', 0) for r in rows]
    return (f'{lens[:40]:40s} {sensor:7s} {method:9s} {int(np.median(views)):4d} '
            f'({min(views):2d}) {_cell(rows, "focal_pct", "{:.2f}"):>13s} '
            f'{_cell(rows, "pp_px", "{:.2f}"):>13s} '
            f'{_cell(rows, "ray_covered_px", "{:.3f}"):>15s} '
            f'{_cell(rows, "ray_whole_px", "{:.3f}"):>15s}'
            + (f' {_cell(rows, "expected_covered_px", "{:.3f}"):>15s}'
               if any('expected_covered_px' in r for r in rows) else ''))


def bench_seeds(default: int = 3) -> list[int]:
    """The seeds a bench runs: ``IBEC3_BENCH_SEEDS`` as a count (``3``: seeds 1-3), a range
    (``4-6``) or a list (``4,7``). Seeds 1-3 are the ones choices were made on; a change is
    judged on seeds it was not tuned on as well."""
    text = os.environ.get('IBEC3_BENCH_SEEDS', '').strip() or str(default)
    try:
        if ',' in text:
            seeds = [int(s) for s in text.split(',')]
        elif '-' in text:
            first, last = (int(s) for s in text.split('-'))
            seeds = list(range(first, last + 1))
        else:
            seeds = list(range(1, int(text) + 1))
    except ValueError:
        seeds = []
    if not seeds or min(seeds) < 1:
        raise SystemExit(f'IBEC3_BENCH_SEEDS={text!r}: a count, a range (4-6) or a list '
                         '(4,7) of seeds >= 1')
    return seeds


def bench_frames() -> bool:
    """Whether the zoo benches calibrate from frames beside the events
    (``IBEC3_BENCH_FRAMES=0``: events only, for a before/after of the events' side)."""
    return os.environ.get('IBEC3_BENCH_FRAMES', '1') != '0'


def bench_options() -> dict:
    """Configuration parameters every zoo recording is calibrated with on top of its
    own: ``IBEC3_BENCH_OPTIONS``, a JSON object (e.g. ``{"window_overlap": 0.5}``)."""
    text = os.environ.get('IBEC3_BENCH_OPTIONS', '').strip()
    if not text:
        return {}
    try:
        options = json.loads(text)
    except json.JSONDecodeError as err:
        raise SystemExit(f'IBEC3_BENCH_OPTIONS is not JSON: {err}') from err
    if not isinstance(options, dict):
        raise SystemExit('IBEC3_BENCH_OPTIONS must be a JSON object of parameters')
    return options


def _selected_lenses() -> list:
    """The zoo's lenses a bench runs, smallest sensor first: ``IBEC3_ZOO_LENSES`` (names,
    comma-separated) and ``IBEC3_ZOO_MAX_PIXELS`` (a sensor's pixels) select some."""
    lenses = zoo_lenses()
    only = os.environ.get('IBEC3_ZOO_LENSES')
    if only:
        lenses = [lens for lens in lenses if lens.name in only.split(',')]
    max_pixels = int(os.environ.get('IBEC3_ZOO_MAX_PIXELS', '0'))
    if max_pixels:
        lenses = [le for le in lenses if le.camera.width * le.camera.height <= max_pixels]
    return sorted(lenses, key=lambda le: le.camera.width * le.camera.height)


def bench_zoo() -> dict:
    lenses = _selected_lenses()
    print(f'\n== lens zoo: {len(lenses)} real event-camera lenses, simulated at their own '
          f'resolutions, {ZOO_SECONDS:g} s each ==')
    if not lenses:
        print(f'{ZOO} is absent (or no lens selected): skipped')
        return {}
    tasks = [('zoo', lens.name, sensor, seed, zoo_spec(lens, sensor, seed))
             for lens in lenses for seed in bench_seeds() for sensor in SENSORS]
    rows = _run(tasks, 'zoo')
    print_table(rows, _baseline('zoo'), 'lens zoo')
    print('targets (indoor): median ray error <= 0.1 px and worst seed <= 0.3 px for every '
          'plumb_bob lens, 0.3 / 0.6 px for every fisheye; focal <= 0.2 %; never worse than '
          'the frames')
    return {'rows': len(rows)}


def bench_scenarios() -> dict:
    print('\n== four recordings of an outside check (simulated): the paper\'s folding lens '
          'with a 6x4 board, 2.5x faster waving, a long lens cut by the border, a fisheye '
          'in a quarter of the image ==')
    tasks = [('scenario', name, sensor, seed, spec)
             for seed in bench_seeds() for sensor in SENSORS
             for name, spec in scenario_specs(seed, sensor).items()]
    rows = _run(tasks, 'scenarios')
    print_table(rows, _baseline('scenarios'), 'outside-check recordings')
    print('targets: <= 0.05 px covered on the paper\'s lens at both speeds; fisheye <= 0.15 '
          'px covered and <= 1 px over the whole image')
    return {'rows': len(rows)}


def bench_partial_zoo() -> dict:
    """partial_boards off and on over the lens zoo's lenses (:func:`_selected_lenses`),
    events only: whether the option may become the default."""
    lenses = _selected_lenses()
    print('\n== partial boards over the lens zoo: partial_boards off and on, events only ==')
    if not lenses:
        print(f'{ZOO} is absent (or no lens selected): skipped')
        return {}
    # 'off' first: two workers never simulate one recording at once.
    tasks = [(f'zoo partial {state}', lens.name, sensor, seed, zoo_spec(lens, sensor, seed),
              {'partial_boards': state == 'on'}, False)
             for state in ('off', 'on') for lens in lenses
             for seed in bench_seeds() for sensor in SENSORS]
    rows = _run(tasks, 'partial_zoo')
    for row in rows:
        row['method'] = 'partial' if row['group'].endswith('on') else 'events'
        row['group'] = 'zoo partial'
    print_table(rows, {}, 'partial boards over the lens zoo (events: whole boards only; '
                'partial: partial_boards on)')
    return {'rows': len(rows)}


def bench_partial() -> dict:
    print('\n== partial boards: the four outside-check recordings (the long lens\'s board '
          'leaves the image, the fisheye\'s stays in a corner), partial_boards off and on ==')
    # 'off' first: two workers never simulate one recording at once (the second finds it
    # cached).
    tasks = [(f'partial {state}', name, sensor, seed, spec, {'partial_boards': state == 'on'},
              state == 'off')
             for state in ('off', 'on') for seed in bench_seeds() for sensor in SENSORS
             for name, spec in scenario_specs(seed, sensor).items()]
    rows = _run(tasks, 'partial')
    for row in rows:
        if row['group'] == 'partial on':
            row['method'] = 'partial'
    print_table(rows, {}, 'partial boards (events: whole boards only; partial: partial_boards '
                'on; frames: of the same motion, whole boards)')
    for name in scenario_specs(1, SENSORS[0]):
        for sensor in SENSORS:
            used = [r.get('partial_views', 0) for r in rows if r['lens'] == name
                    and r['sensor'] == sensor and r['method'] == 'partial']
            if used:
                print(f'  {name}, {sensor}: partial views used {int(np.median(used))} '
                      f'(median of {len(used)} seeds, {min(used)}-{max(used)})')
    print('targets (#22): long lens at least 3x the views with ray error no worse')
    return {'rows': len(rows)}


def charuco_board(board):
    """``board`` as a ChArUco board of the same squares, markers three quarters of a
    square (calib.io's boards: 0.7-0.75) from OpenCV's 4x4_50."""
    return replace(board, marker_size_m=0.75 * board.square_size_m, aruco_dictionary='4x4_50')


def aprilgrid_board(board):
    """An AprilGrid (Kalibr's, spacing 0.3) over about the area of ``board``'s squares:
    half as many tags a side as squares, so twice the corners a side."""
    cols, rows = (board.cols + 2) // 2, (board.rows + 2) // 2
    tag = (board.cols + 1) * board.square_size_m / (cols + 0.3 * (cols - 1))
    return replace(board, cols=cols, rows=rows, square_size_m=round(tag, 4), tag_spacing=0.3)


def _bench_marker_board(kind: str, board_of, about: str) -> dict:
    """The four outside-check recordings with the board ``board_of`` makes of the
    checkerboard (same motion), events and frames, beside the checkerboard."""
    print(f'\n== {about} (#22): the four outside-check recordings with the checkerboard '
          'and with it, events and frames (OpenCV\'s marker detector on the frames) ==')
    tasks = []
    for seed in bench_seeds():
        for sensor in SENSORS:
            for name, spec in scenario_specs(seed, sensor).items():
                tasks.append((f'{kind} off', name, sensor, seed, spec))
                tasks.append((f'{kind} on', name, sensor, seed,
                              replace(spec, board=board_of(spec.board),
                                      name=f'{spec.name}_{kind}')))
    rows = _run(tasks, kind)
    for row in rows:
        if row['group'] == f'{kind} on':
            row['method'] = f'{kind} ' + row['method']
        row['group'] = kind
    print_table(rows, {}, f'{kind} (events, frames: checkerboard; {kind} events, {kind} '
                'frames: the other board)')
    for name in scenario_specs(1, SENSORS[0]):
        for sensor in SENSORS:
            for method in ('events', f'{kind} events'):
                sel = [r for r in rows if r['lens'] == name and r['sensor'] == sensor
                       and r['method'] == method and r.get('support')]
                if sel:
                    covered = [r['support']['covered_pct'] for r in sel]
                    partial = [r.get('partial_views', 0) for r in sel]
                    print(f'  {name}, {sensor}, {method}: image covered by views '
                          f'{np.median(covered):.0f} %, partial views {int(np.median(partial))}'
                          f' (median of {len(sel)} seeds)' + _marker_reading(sel))
    print('targets (#22): long lens at least 3x the views, ray error no worse; fisheye: '
          'covered share up by half, whole-image ray error <= 0.5 px on every seed; markers '
          'read on >= 95 % of sharp windows, no view with a wrong ID')
    return {'rows': len(rows)}


# Verdicts given before a window's IWE is found sharp (the marker reading comes after).
_BEFORE_SHARP = ('too_few_events', 'slow_motion', 'no_motion_gain', 'blurry', 'not_flashing',
                 'low_flash_contrast')


def _marker_reading(rows: list[dict]) -> str:
    """How a marker board's reading did over ``rows`` (seeds): the share of sharp windows
    whose markers were read, and views kept with a wrong ID (:func:`view_id_errors`)."""
    if not any('views_wrong_id' in r for r in rows):
        return ''
    sharp = sum(r['windows'] - sum(r['rejections'].get(k, 0) for k in _BEFORE_SHARP)
                for r in rows)
    unread = sum(r['rejections'].get('markers_not_found', 0) for r in rows)
    wrong = sum(r.get('views_wrong_id', 0) for r in rows)
    off = sum(r.get('views_off_at_stamp', 0) for r in rows)
    lag = max((r.get('view_lag_max_ms', 0.0) for r in rows), default=0.0)
    return (f'; markers read on {100 * (1 - unread / max(sharp, 1)):.0f} % of {sharp} sharp '
            f'windows, {wrong} views kept with a wrong ID ({off} off by a step at their '
            f'stamp: the board as it was up to {lag:.0f} ms before it)')


def bench_charuco() -> dict:
    """ChArUco boards of the checkerboard's squares (markers 0.75 of a square, 4x4_50)."""
    return _bench_marker_board('charuco', charuco_board, 'ChArUco boards of the same squares '
                               '(markers 0.75 of a square, 4x4_50)')


def bench_aprilgrid() -> dict:
    """AprilGrids over the checkerboard's area (:func:`aprilgrid_board`)."""
    return _bench_marker_board('aprilgrid', aprilgrid_board, 'AprilGrids over the same area '
                               '(half the squares a side as 36h11 tags, spacing 0.3)')
