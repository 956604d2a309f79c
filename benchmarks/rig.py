"""Rigs: two event cameras calibrated together (``make bench rig``).

Simulated pairs of real lenses from the lens zoo (``shared/data/lens_zoo``; without it,
the built-in ``davis346_stereo`` preset's): the HKUST DAVIS346 stereo pair (plumb_bob)
and the MVSEC DAVIS346 pair (equidistant), 10 cm apart, the right camera turned by 3
degrees, one board waved 12 s in front of both (``IBEC3_BENCH_SEEDS`` seeds, 3). The
HKUST pair is run again with the right camera's clock 5 ms ahead (its events' stamps
shifted; the same events otherwise), the offset fitted. And the HKUST left camera with
a VGA frame camera 8 cm beside it (20 Hz, 5 ms exposure, its clock 5 ms ahead), with the
``ideal`` and ``indoor`` sensors and ``indoor`` without its photoreceptor's low-pass
(:data:`NO_LOWPASS`): the latency of a lagging pixel is, to a frame camera, the same as
a later clock, and a fitted offset takes it in.

Each rig goes through ``ibec3 calibrate --rig --json`` on a bag with both event topics,
as a user runs it, and each camera through ``ibec3 calibrate --topic`` alone beside it.
Against the simulator's truth: rotation error (degrees), translation error (% of the
baseline), clock offset error (ms), the epipolar error after rectifying with the
estimate (median over the corners both cameras saw: of the observed corners, and of the
true corners at those instants), and each camera's mean ray error in the rig and alone.
Rows are appended to ``.cache/bench/zoo/rig-<label>.jsonl``.

``make bench rig_live``: the HKUST pair's bag played in real time into one ``ibec3_node``
with ``event_topics`` and calibrated by ``~/calibrate``, beside ``ibec3 calibrate --rig``
on the same bag (``ideal`` and ``indoor``, ``IBEC3_BENCH_SEEDS`` seeds): pose and ray
errors, windows dropped, latency, and how long ``~/calibrate`` took to answer
(``.cache/bench/zoo/rig-live-<label>.jsonl``).
"""

from __future__ import annotations

from dataclasses import replace
import hashlib
import json
import multiprocessing
import os
from pathlib import Path
import shlex
import subprocess
import sys
import tempfile
import time

import numpy as np

from benchmarks.zoo import CACHE, RESULTS, ZOO, _label, bench_seeds

SECONDS = 12.0
OFFSET_S = 0.005
RIG_POSE = dict(rotation_deg=(0.3, -3.0, 0.4), translation_m=(-0.1, 0.001, 0.002))


# A sensor preset's name with this after it: the preset without its photoreceptor's
# low-pass (an instantaneous pixel, the rest of its behaviour kept), to tell the latency
# the low-pass gives the events from an estimator's own error.
NO_LOWPASS = '-no-lowpass'


def rig_specs(sensor: str, seed: int) -> dict:
    """name -> RigSpec of the benchmark's rigs (``sensor``: a preset's name, or one with
    :data:`NO_LOWPASS` after it)."""
    from ibec3_ros.sim import camera_scene, load_lenses
    from ibec3_ros.sim.rig import RigCamera, RigSpec, rig_preset
    if not ZOO.exists():
        return {'davis346_stereo': rig_preset('davis346_stereo', sensor=sensor, seed=seed,
                                              duration_s=SECONDS)}
    lenses = {lens.name: lens.camera for lens in load_lenses(ZOO)}
    preset = sensor.removesuffix(NO_LOWPASS)
    out = {}
    for name, (left, right) in {'hkust_davis346': ('hkust_davis346_left', 'hkust_davis346_right'),
                                'mvsec_davis346': ('mvsec_indoor_flying_davis346_left',
                                                   'mvsec_indoor_flying_davis346_right')}.items():
        first = camera_scene(lenses[left], name=f'rig_{name}_{preset}', sensor=preset,
                             seed=seed, duration_s=SECONDS)
        if preset != sensor:
            first = replace(first, sensor=replace(first.sensor, photoreceptor_hz=0.0),
                            name=f'{first.name}_no_lowpass')
        out[name] = RigSpec(first, (RigCamera(lenses[right], **RIG_POSE),))
    # The HKUST left camera with the davis346_frame preset's VGA frame camera (20 Hz,
    # 5 ms exposure) 8 cm beside it.
    frame = rig_preset('davis346_frame').frames[0]
    out['hkust_davis346+vga'] = RigSpec(out['hkust_davis346'].first, (),
                                        (replace(frame, clock_offset_s=0.0),))
    return out


def cached_rig(rig) -> list:
    """Every event camera's SimulationResult, simulated once: each cached by its own
    spec (the first camera's by the first spec alone, so that rigs sharing it share its
    events; the clocks' offsets left out, they only shift the stamps)."""
    from ibec3_ros.core.events import EventBatch
    from ibec3_ros.sim import SimulationResult, Trajectory
    from ibec3_ros.sim.rig import SeenFrom, simulate_rig
    same_clock = replace(rig, others=tuple(replace(c, clock_offset_s=0.0) for c in rig.others),
                         frames=())
    keys = [repr(rig.first)] + [repr((rig.first, c)) for c in same_clock.others]
    specs = rig.specs()
    paths = [CACHE / f'{rig.first.name}_{rig.first.seed}_cam{k}_'
             f'{hashlib.sha1(key.encode()).hexdigest()[:10]}.npz' for k, key in enumerate(keys)]
    if not all(p.exists() for p in paths):
        CACHE.mkdir(parents=True, exist_ok=True)
        for path, res in zip(paths, simulate_rig(same_clock)):
            ev = res.events
            np.savez(path, x=ev.x, y=ev.y, t=ev.t, p=ev.p, renders=res.renders)
    first = Trajectory(specs[0], np.random.default_rng(specs[0].seed))
    out = []
    for k, (path, spec) in enumerate(zip(paths, specs)):
        d = np.load(path)
        ev = EventBatch(d['x'], d['y'], d['t'], d['p'], spec.t0_ns, spec.camera.width,
                        spec.camera.height)
        traj = first if k == 0 else SeenFrom(first, spec, rig.others[k - 1].rotation,
                                             rig.others[k - 1].translation)
        out.append(SimulationResult(ev, spec, traj, int(d['renders'])))
    return out


def _simulate(task):
    name, sensor, seed = task
    cached_rig(rig_specs(sensor, seed)[name])
    return task


def _ibec3(*args) -> dict:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', OPENBLAS_NUM_THREADS='1')
    # IBEC3_BENCH_CLI_OPTIONS: more options for every run (e.g. --partial-boards).
    extra = shlex.split(os.environ.get('IBEC3_BENCH_CLI_OPTIONS', ''))
    out = subprocess.run([sys.executable, '-m', 'ibec3_ros.cli', *map(str, args), '--json',
                          '--no-progress', '--board', '8x6', '--square', '0.03', *extra],
                         capture_output=True, text=True, env=env)
    try:
        return json.loads(out.stdout)
    except json.JSONDecodeError:
        return {'error': (out.stderr or out.stdout).strip().splitlines()[-1:]}


def _camera(summary: dict, like):
    from ibec3_ros.core.camera import CameraModel
    K = np.array([[summary['fx'], 0, summary['cx']], [0, summary['fy'], summary['cy']],
                  [0, 0, 1.0]])
    return CameraModel(like.width, like.height, K, np.array(summary['distortion']),
                       summary['model'])


def _true_epipolar(trajectories, cameras_true, estimates, R, t) -> float:
    """Median |row_0 - row_1| of the true corners every 75 ms the board was in both
    images, in the pair's rectified frame from the estimate, camera 0's pixels."""
    from ibec3_ros.core.rig import rectified_rows, stereo_rectification
    R1, R2, _, _ = stereo_rectification(estimates[0], estimates[1], R, t)
    focal = 0.5 * (estimates[0].fx + estimates[0].fy)
    errors = []
    for time_s in np.arange(0.05, SECONDS, 0.075):
        corners = [traj.project_corners(float(time_s)) for traj in trajectories]
        if all(np.all((c > 0) & (c < [cam.width - 1, cam.height - 1]))
               for c, cam in zip(corners, cameras_true)):
            errors.append(np.abs(rectified_rows(estimates[0], corners[0], R1, focal)
                                 - rectified_rows(estimates[1], corners[1], R2, focal)))
    return float(np.median(np.concatenate(errors)))


def evaluate(task) -> dict:
    """One rig: ``ibec3 calibrate --rig`` and each event camera alone, against the truth."""
    from ibec3_ros.core.camera import ray_error
    from ibec3_ros.io.bag import write_event_bag
    from ibec3_ros.io.cdr import EVENT_PACKET
    from ibec3_ros.sim.rig import SeenFrom, rig_frames
    name, sensor, seed, offset_s = task
    rig = rig_specs(sensor, seed)[name]
    sims = cached_rig(rig)
    shift_ns = int(round(offset_s * 1e9))
    topics = ['/left/events', '/right/events'][:len(sims)]
    streams = {topic: replace(s.events, t0_ns=s.events.t0_ns + (shift_ns if k else 0))
               for k, (topic, s) in enumerate(zip(topics, sims))}
    frame_rig = replace(rig, frames=tuple(replace(f, clock_offset_s=offset_s)
                                          for f in rig.frames))
    images = {f'/frame{k}/image_raw': rig_frames(frame_rig, sims[0].trajectory, k)
              for k in range(len(rig.frames))}
    row = dict(rig=name, sensor=sensor, seed=seed, offset_ms=1e3 * offset_s,
               events=[len(s.events) for s in sims])
    with tempfile.TemporaryDirectory(dir=CACHE) as tmp:
        bag = write_event_bag(Path(tmp) / 'rig', streams, msgtype=EVENT_PACKET, storage='mcap',
                              images=images)
        # The lens model of the rig's cameras (one kind for all of them here).
        model = ('--model', rig.first.camera.model)
        summary = _ibec3('calibrate', bag, '--rig', *[a for t in images
                                                      for a in ('--image-topic', t)],
                         *model, '-o', Path(tmp) / 'out')
        alone = [_ibec3('calibrate', bag, '--topic', topic, *model, '-o',
                        Path(tmp) / f'{k}.yaml') for k, topic in enumerate(streams)]
    if 'error' in summary:
        return dict(row, error=summary['error'])
    truth = (rig.others + rig.frames)[0]
    cameras_true = [s.spec.camera for s in sims] + [f.camera for f in rig.frames]
    trajectories = [s.trajectory for s in sims] + [
        SeenFrom(sims[0].trajectory, replace(rig.first, camera=f.camera), f.rotation,
                 f.translation) for f in rig.frames]
    cams = summary['cameras']
    estimates = [_camera(c, cam) for c, cam in zip(cams, cameras_true)]
    R = np.array(cams[1]['rig']['R_cn_c0'])
    t = np.array(cams[1]['rig']['t_cn_c0_m'])
    pair = next(iter(summary['pairs'].values()))
    rays = [ray_error(truth_cam, c) for truth_cam, c in zip(cameras_true, estimates)]
    row.update(
        **_pose_errors(truth, R, t, rays),
        offset_err_ms=float(1e3 * (cams[1]['rig']['time_offset_s'] - offset_s)),
        std_rotation_deg=max(cams[1]['rig']['std_rotation_deg']),
        std_offset_ms=1e3 * cams[1]['rig']['std_time_offset_s'],
        epipolar_px=pair['epipolar_median_px'],
        epipolar_true_px=_true_epipolar(trajectories, cameras_true, estimates, R, t),
        instants=summary['instants'], views=[c['views'] for c in cams],
        ray_rig_px=[r.mean_px for r in rays],
        ray_alone_px=[None if 'error' in a else
                      ray_error(s.spec.camera, _camera(a, s.spec.camera)).mean_px
                      for s, a in zip(sims, alone)] + [None] * len(rig.frames),
        seconds=summary['seconds'])
    return row


def _cell(rows, key, fmt='.3f') -> str:
    values = [abs(r[key]) for r in rows if r.get(key) is not None]
    if not values:
        return 'failed'
    failed = len(rows) - len(values)
    note = f' ({failed} failed)' if failed else ''
    return f'{np.median(values):{fmt}} / {max(values):{fmt}}{note}'


def _per_camera(rows, key) -> str:
    """Median over seeds of ``key`` (a value per camera), 'cam0, cam1'."""
    values = [[r[key][k] for r in rows if 'error' not in r and r[key][k] is not None]
              for k in range(2)]
    return ', '.join(f'{np.median(v):.3f}' if v else '-' for v in values)


def _evaluated(name: str, evaluate_one, tasks: list, show=json.dumps) -> list[dict]:
    """``evaluate_one`` of every task, each row appended to
    ``.cache/bench/zoo/<name>-<label>.jsonl`` and printed (``show``) as it comes."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    rows = []
    with (RESULTS / f'{name}-{_label()}.jsonl').open('a') as out:
        for task in tasks:
            row = evaluate_one(task)
            out.write(json.dumps(row) + '\n')
            out.flush()
            print('  ' + show(row), flush=True)
            rows.append(row)
    return rows


def bench_rig() -> dict:
    seeds = bench_seeds()
    names = list(rig_specs('ideal', 1))
    runs = [(names[0], 'ideal', 0.0), (names[0], 'indoor', 0.0), (names[0], 'indoor', OFFSET_S)]
    runs += [(n, 'indoor', 0.0) for n in names[1:] if '+' not in n]
    # The event + frame rig also without the sensor's latency: what a fitted clock offset
    # takes in from it, against the estimator's own error.
    runs += [(n, sensor, OFFSET_S) for n in names if '+' in n
             for sensor in ('ideal', 'indoor', 'indoor' + NO_LOWPASS)]
    print(f'\n== rig: {", ".join(names)}; {len(seeds)} seeds of {SECONDS:g} s ==', flush=True)
    sims = sorted({(n.split('+')[0], s, seed) for n, s, _ in runs
                   for seed in seeds})
    jobs = int(os.environ.get('IBEC3_BENCH_JOBS', '2'))
    with multiprocessing.get_context('spawn').Pool(jobs, maxtasksperchild=1) as pool:
        for done in pool.imap_unordered(_simulate, sims):
            print(f'  simulated {done}', flush=True)
    rows = _evaluated('rig', evaluate, [(name, sensor, seed, offset)
                                        for name, sensor, offset in runs
                                        for seed in seeds],
                      show=lambda row: ' '.join(f'{k}={v}' for k, v in row.items()))
    print('\nmedian / worst seed; targets: rotation <= 0.05 deg, translation <= 0.5 % of the '
          'baseline, epipolar <= 0.2 px, offset within 0.2 ms')
    print('(in the cameras\' frames: against the pose of the frames the estimated intrinsics '
          'define, each turned by the rotation its ray error leaves out)')
    print('(std: the largest component of the rotation\'s standard deviation the rig reports, '
          'and the offset\'s)')
    print('| rig | sensor | clock offset | rotation deg | std deg | translation % | the same in '
          'the cameras\' frames | offset error ms | std ms | epipolar px (observed / true '
          'corners) | ray px in the rig (cam0, cam1) | alone |')
    print('|---|---|---|---|---|---|---|---|---|---|---|---|')
    out_table = {}
    for name, sensor, offset in runs:
        group = [r for r in rows if (r['rig'], r['sensor'], r['offset_ms']) ==
                 (name, sensor, 1e3 * offset)]
        ray, alone = _per_camera(group, 'ray_rig_px'), _per_camera(group, 'ray_alone_px')
        print(f'| {name} | {sensor} | {1e3 * offset:g} ms | {_cell(group, "rotation_err_deg")} | '
              f'{_cell(group, "std_rotation_deg")} | '
              f'{_cell(group, "translation_err_pct", ".2f")} | '
              f'{_cell(group, "rotation_err_deg_in_frames")} deg, '
              f'{_cell(group, "translation_err_pct_in_frames", ".2f")} % | '
              f'{_cell(group, "offset_err_ms") if offset else "(estimated, 0)"} | '
              f'{_cell(group, "std_offset_ms")} | '
              f'{_cell(group, "epipolar_px")} / {_cell(group, "epipolar_true_px")} | {ray} | '
              f'{alone} |')
        out_table[f'{name}/{sensor}/{1e3 * offset:g}ms'] = group
    return out_table


# ----------------------------------------------------------------------------- live


def _pose_errors(truth, R, t, frames=None) -> dict:
    """Rotation (degrees) and translation (% of the baseline) errors of camera 1's pose
    ``R``, ``t`` (x_c1 = R x_c0 + t) against ``truth`` (a RigCamera).

    ``frames``: the RayError of each camera's intrinsics (cam0, cam1). A camera's
    estimated frame is its true one turned by the rotation that best aligns its rays
    (the ray error leaves it out: a principal point a little off turns the frame, which
    harms no user of the one camera); extrinsics estimated with those intrinsics are
    those of the turned frames, x_c1' = A1^T R A0 x_c0' + A1^T t. The errors against
    that pose are also given (``..._in_frames``): the extrinsics' own error, apart from
    the part each camera's intrinsics already carry.
    """
    from scipy.spatial.transform import Rotation

    def errors(R_true, t_true, suffix=''):
        return {f'rotation_err_deg{suffix}': float(np.degrees(Rotation.from_matrix(
                    R @ R_true.T).magnitude())),
                f'translation_err_pct{suffix}': float(100 * np.linalg.norm(t - t_true)
                                                      / np.linalg.norm(t_true))}
    out = errors(truth.rotation, truth.translation)
    if frames is not None:
        a0, a1 = frames[0].rotation, frames[1].rotation
        out.update(errors(a1.T @ truth.rotation @ a0, a1.T @ truth.translation, '_in_frames'))
    return out


def _played_into_node(bag: Path, topics: list[str], rate: float, params: list[str]
                      ) -> tuple[Path, dict, dict, float]:
    """``bag``'s ``topics`` played at ``rate`` into an ``ibec3_node`` started with
    ``params`` (each camera's YAML in its ROS_HOME), then ``~/calibrate``: (ROS_HOME,
    the last diagnostics values by camera name, the answer, seconds it took)."""
    from benchmarks.run import ROOT, _LiveRun
    run = _LiveRun(['-p', 'camera_info_url:=file://${ROS_HOME}/${NAME}.yaml', *params])
    try:
        subprocess.run([sys.executable, '-m', 'ibec3_ros.cli', 'play', str(bag),
                        *[a for t in topics for a in ('--topic', t)], '--rate', str(rate)],
                       env=run.env, capture_output=True, text=True)
        time.sleep(2.0)     # the last windows
        start = time.monotonic()
        call = subprocess.run([sys.executable, str(ROOT / 'test' / 'helpers' /
                                                   'call_trigger.py'), '/ibec3/calibrate',
                               '300'], env=run.env, capture_output=True, text=True)
        took = time.monotonic() - start
    finally:
        statuses = run.statuses()
        run.close()
    last = {status['hardware_id']: status['values'] for status in statuses}
    answer = next((json.loads(ln[len('RESULT '):]) for ln in call.stdout.splitlines()
                   if ln.startswith('RESULT ')), None)
    return (Path(run.env['ROS_HOME']), last,
            answer or {'success': False, 'message': call.stderr[-300:]}, took)


def _second_camera(home: Path, answer: dict) -> dict | None:
    """Camera 1's entry of the rig.yaml ``~/calibrate`` wrote in ``home`` (T_cn_c0,
    time_offset_s, ...), or None where the calibration failed."""
    import yaml
    path = home / 'rig.yaml'
    if not answer.get('success') or not path.exists():
        return None
    return yaml.safe_load(path.read_text())['cam1']


def evaluate_live(task) -> dict:
    """One rig's bag (both event topics) played in real time into ``ibec3_node`` with
    ``event_topics``, ``~/calibrate`` called once it is played; beside it the same bag
    through ``ibec3 calibrate --rig``. Pose and ray errors, windows dropped, latency,
    how long ``~/calibrate`` took to answer."""
    from ibec3_ros.core.camera import ray_error
    from ibec3_ros.core.camera_info import read_camera_info
    from ibec3_ros.io.bag import write_event_bag
    from ibec3_ros.io.cdr import EVENT_PACKET
    name, sensor, seed, rate = task
    rig = rig_specs(sensor, seed)[name]
    sims = cached_rig(rig)
    topics = ['/left/events', '/right/events']
    truth = [s.spec.camera for s in sims]
    model = rig.first.camera.model
    row = dict(rig=name, sensor=sensor, seed=seed, play_rate=rate,
               rate_mev_s=[round(rate * len(s.events) / SECONDS / 1e6, 2) for s in sims])
    with tempfile.TemporaryDirectory(dir=CACHE) as tmp:
        bag = write_event_bag(Path(tmp) / 'rig', {t: s.events for t, s in zip(topics, sims)},
                              msgtype=EVENT_PACKET, storage='mcap')
        offline = _ibec3('calibrate', bag, '--rig', '--model', model, '-o', Path(tmp) / 'out')
        home, last, answer, row['calibrate_s'] = _played_into_node(
            bag, topics, rate, ['-p', f'event_topics:=[{", ".join(topics)}]',
                                '-p', f'distortion_model:={model}'])
        for camera in ('left', 'right'):
            values = last.get(camera, {})
            row[camera] = {k: values.get(k) for k in ('windows_received', 'windows_dropped',
                                                      'windows_skipped', 'latency_ms_median',
                                                      'process_ms_median', 'views_kept')}
        second = _second_camera(home, answer)
        if second is None:
            row['live_error'] = answer['message'][-300:]
        else:
            T = np.array(second['T_cn_c0'])
            cams = [read_camera_info(home / f'{n}.yaml').camera for n in ('left', 'right')]
            rays = [ray_error(c0, c) for c0, c in zip(truth, cams)]
            row['live'] = dict(_pose_errors(rig.others[0], T[:3, :3], T[:3, 3], rays),
                               ray_px=[r.mean_px for r in rays])
    if 'error' in offline:
        row['offline_error'] = offline['error']
    else:
        cams = offline['cameras']
        rays = [ray_error(c0, _camera(c, c0)) for c0, c in zip(truth, cams)]
        row['offline'] = dict(_pose_errors(rig.others[0], np.array(cams[1]['rig']['R_cn_c0']),
                                           np.array(cams[1]['rig']['t_cn_c0_m']), rays),
                              ray_px=[r.mean_px for r in rays])
    return row


def bench_rig_live() -> dict:
    """``make bench rig_live``: the HKUST pair live against offline (module doc); also
    played at half speed (half the event rate: where this machine's ceiling is)."""
    seeds = bench_seeds()
    name = next(iter(rig_specs('ideal', 1)))
    print(f'\n== rig live: {name}, {len(seeds)} seeds of {SECONDS:g} s played into one ibec3_node '
          '(event_topics) against ibec3 calibrate --rig ==', flush=True)
    runs = [('ideal', 1.0), ('indoor', 1.0), ('ideal', 0.5)]
    rows = _evaluated('rig-live', evaluate_live, [(name, sensor, seed, rate)
                                                  for sensor, rate in runs
                                                  for seed in seeds])
    print('\nmedian / worst seed; targets: no window dropped, ~/calibrate within 30 s, the '
          'live rig as the offline one')
    print('| sensor | played at | M events/s per camera | mode | rotation deg | translation % '
          '| ray px (left, right) | windows dropped / skipped (left, right) | latency ms '
          '| ~/calibrate s |')
    print('|---|---|---|---|---|---|---|---|---|---|')
    for sensor, rate in runs:
        group = [r for r in rows if (r['sensor'], r['play_rate']) == (sensor, rate)]
        events = np.median([np.mean(r['rate_mev_s']) for r in group])
        for mode in ('offline', 'live'):
            done = [dict(r[mode], ray0=r[mode]['ray_px'][0], ray1=r[mode]['ray_px'][1])
                    for r in group if mode in r]
            failed = len(group) - len(done)
            cells = (f'{_cell(done, "rotation_err_deg")} | '
                     f'{_cell(done, "translation_err_pct", ".2f")} | '
                     f'{_cell(done, "ray0")}, {_cell(done, "ray1")}') if done else \
                'failed | | '
            extra = ' | | | |'
            if mode == 'live':
                dropped = ', '.join(
                    '/'.join(str(int(np.median([int(r[c].get(k) or 0) for r in group])))
                             for k in ('windows_dropped', 'windows_skipped'))
                    for c in ('left', 'right'))
                latency = np.median([float(r['left']['latency_ms_median'] or 'nan')
                                     for r in group])
                took = np.median([r['calibrate_s'] for r in group])
                extra = f' | {dropped} | {latency:.0f} | {took:.1f} |'
            print(f'| {sensor} | {rate:g}x | {events:.2f} | {mode}'
                  f'{f" ({failed} failed)" if failed else ""} | {cells}{extra}')
    return {'rows': rows}


FRAME_RIG_TOPICS = ['/left/events', '/frame0/image_raw']


def _frame_rig_bag(sensor: str, seed: int, folder: Path):
    """The event + frame rig (``hkust_davis346+vga``, the frame clock ``OFFSET_S``
    ahead) and its bag in ``folder`` (:data:`FRAME_RIG_TOPICS`)."""
    from ibec3_ros.io.bag import write_event_bag
    from ibec3_ros.io.cdr import EVENT_PACKET
    from ibec3_ros.sim.rig import rig_frames
    rig = rig_specs(sensor, seed)['hkust_davis346+vga']
    sims = cached_rig(rig)
    frame_rig = replace(rig, frames=tuple(replace(f, clock_offset_s=OFFSET_S)
                                          for f in rig.frames))
    events, frames = FRAME_RIG_TOPICS
    bag = write_event_bag(folder / 'rig', {events: sims[0].events}, msgtype=EVENT_PACKET,
                          storage='mcap',
                          images={frames: rig_frames(frame_rig, sims[0].trajectory, 0)})
    return rig, bag


def evaluate_frames_live(task) -> dict:
    """The event + frame rig (``hkust_davis346+vga``, the frame clock ``OFFSET_S``
    ahead): ``ibec3 calibrate --rig --image-topic`` on its bag, and the bag's messages
    handed to a :class:`~ibec3_ros.live_rig.LiveRig` in recorded order (every window
    and frame processed: the pairing, not this machine's speed). Pose and offset errors,
    instants."""
    from ibec3_ros.config import Ibec3Config
    from ibec3_ros.live_rig import LiveRig, replay_bag
    sensor, seed = task
    topics = FRAME_RIG_TOPICS
    row = dict(rig='hkust_davis346+vga', sensor=sensor, seed=seed, offset_ms=1e3 * OFFSET_S)
    with tempfile.TemporaryDirectory(dir=CACHE) as tmp:
        rig, bag = _frame_rig_bag(sensor, seed, Path(tmp))

        def errors(R, t, offset_s, instants):
            return dict(_pose_errors(rig.frames[0], np.asarray(R), np.asarray(t)),
                        offset_err_ms=1e3 * (offset_s - OFFSET_S), instants=instants)
        summary = _ibec3('calibrate', bag, '--rig', '--image-topic', topics[1], '--model',
                         rig.first.camera.model, '-o', Path(tmp) / 'out')
        if 'error' in summary:
            row['offline'] = {'error': summary['error']}
        else:
            cam = summary['cameras'][1]['rig']
            row['offline'] = errors(cam['R_cn_c0'], cam['t_cn_c0_m'], cam['time_offset_s'],
                                    summary['instants'])
        cfg = Ibec3Config(distortion_model=rig.first.camera.model, board_cols=8, board_rows=6,
                          square_size_m=0.03)
        live = LiveRig(cfg, ['left', 'frame0'], topics, frame_cameras=1)
        replay_bag(live, bag, topics)
        outcome = live.calibrate([Path(tmp) / 'live' / 'left.yaml',
                                  Path(tmp) / 'live' / 'frame0.yaml'])
    if outcome.success:
        fit = outcome.rig
        row['live'] = errors(fit.rotations[1], fit.translations[1],
                             float(fit.time_offsets_s[1]), len(fit.instants))
    else:
        row['live'] = {'error': outcome.message}
    return row


def bench_rig_frames_live() -> dict:
    """``make bench rig_frames_live``: a frame camera live (``image_topics``' pairing)
    against offline, ``indoor``, ``IBEC3_BENCH_SEEDS`` seeds."""
    seeds = bench_seeds()
    print(f'\n== rig with a frame camera, live (LiveRig, every message) against offline: '
          f'hkust_davis346+vga, frame clock {1e3 * OFFSET_S:g} ms ahead, {len(seeds)} seeds ==',
          flush=True)
    rows = _evaluated('rig-frames-live', evaluate_frames_live,
                      [('indoor', seed) for seed in seeds])
    print('\nmedian / worst seed; targets (#23): offset within 0.2 ms, rotation <= 0.1 deg, '
          'translation <= 1 %')
    print('| mode | rotation deg | translation % | offset error ms | instants |')
    print('|---|---|---|---|---|')
    for mode in ('offline', 'live'):
        done = [r[mode] for r in rows if 'error' not in r[mode]]
        failed = f' ({len(rows) - len(done)} failed)' if len(done) < len(rows) else ''
        print(f'| {mode}{failed} | {_cell(done, "rotation_err_deg")} | '
              f'{_cell(done, "translation_err_pct", ".2f")} | {_cell(done, "offset_err_ms")} | '
              f'{_cell(done, "instants", ".0f")} |')
    return {'rows': len(rows)}


def evaluate_frames_realtime(task) -> dict:
    """The event + frame rig's bag played in real time into ``ibec3_node``
    (``event_topic`` and ``image_topics``), ``~/calibrate`` once played: pose and
    offset errors, instants, and what the frame camera kept up with (frames received,
    dropped, with the board found; its median ms a frame) and the event camera's
    windows dropped and latency."""
    import re
    sensor, seed = task
    topics = FRAME_RIG_TOPICS
    row = dict(rig='hkust_davis346+vga', sensor=sensor, seed=seed, offset_ms=1e3 * OFFSET_S)
    with tempfile.TemporaryDirectory(dir=CACHE) as tmp:
        rig, bag = _frame_rig_bag(sensor, seed, Path(tmp))
        home, last, answer, row['calibrate_s'] = _played_into_node(
            bag, topics, 1.0, ['-p', f'event_topic:={topics[0]}',
                               '-p', f'image_topics:=[{topics[1]}]',
                               '-p', f'distortion_model:={rig.first.camera.model}'])
        events, frames = last.get('left', {}), last.get('frame0', {})
        row['left'] = {k: events.get(k) for k in ('windows_received', 'windows_dropped',
                                                  'windows_at_asked', 'windows_at_missed',
                                                  'latency_ms_median', 'process_ms_median')}
        row['frame0'] = {k: frames.get(k) for k in ('frames_received', 'frames_dropped',
                                                    'frames_detected', 'process_ms_median')}
        second = _second_camera(home, answer)
        instants = re.search(r'([0-9]+) shared instants', answer['message'])
        if second is None or instants is None:
            row['live'] = {'error': answer['message'][-300:]}
        else:
            T = np.array(second['T_cn_c0'])
            row['live'] = dict(_pose_errors(rig.frames[0], T[:3, :3], T[:3, 3]),
                               offset_err_ms=1e3 * (second['time_offset_s'] - OFFSET_S),
                               instants=int(instants.group(1)))
    return row


def bench_rig_frames_realtime() -> dict:
    """``make bench rig_frames_realtime``: the event + frame rig played in real time
    into the node, ``indoor``, ``IBEC3_BENCH_SEEDS`` seeds (this machine's speed decides
    how many frames and windows are processed)."""
    seeds = bench_seeds()
    print(f'\n== rig with a frame camera in real time: hkust_davis346+vga played at 1x into '
          f'ibec3_node (event_topic, image_topics), {len(seeds)} seeds ==', flush=True)
    rows = _evaluated('rig-frames-realtime', evaluate_frames_realtime,
                      [('indoor', seed) for seed in seeds])
    done = [r['live'] for r in rows if 'error' not in r['live']]
    print('\nmedian / worst seed; targets (#23): offset within 0.2 ms, rotation <= 0.1 deg, '
          'translation <= 1 %')
    print('| rotation deg | translation % | offset error ms | instants | frames found / '
          'dropped / received | ms a frame | windows dropped | latency ms |')
    print('|---|---|---|---|---|---|---|---|')

    def median(camera, key):
        values = [float(r[camera][key]) for r in rows if r[camera].get(key) is not None]
        return f'{np.median(values):.0f}' if values else '-'
    failed = f' ({len(rows) - len(done)} failed)' if len(done) < len(rows) else ''
    print(f'| {_cell(done, "rotation_err_deg")}{failed} | '
          f'{_cell(done, "translation_err_pct", ".2f")} | {_cell(done, "offset_err_ms")} | '
          f'{_cell(done, "instants", ".0f")} | {median("frame0", "frames_detected")} / '
          f'{median("frame0", "frames_dropped")} / {median("frame0", "frames_received")} | '
          f'{median("frame0", "process_ms_median")} | {median("left", "windows_dropped")} | '
          f'{median("left", "latency_ms_median")} |')
    return {'rows': rows}
