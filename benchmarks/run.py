"""Benchmarks of ibec3_ros: ``make bench`` (or ``python -m benchmarks.run [SECTION ...]``).

Sections (all by default):

- ``accuracy``: three simulated 14 s DAVIS346 sequences of hand-like waving (the paper's
  lens, a fisheye, a narrow lens), calibrated fully automatically from events, against
  the simulator's truth, beside frame-based calibration of rendered intensity frames of
  the same motion and the paper's Table 1 errors.
  Then the sensor table: lens x sensor preset (ideal, indoor, dim, flicker, busy), three
  seeds of 16 s each (``IBEC3_BENCH_SEEDS``), mean and range, frames of the same motion
  beside.
- ``speed``: time per 0.1 s window of 100k events (1 M events/s) through motion fit,
  IWE, quality and corner detection on one core, beside a straightforward
  implementation of the paper (``np.add.at`` IWE, BFGS with numeric gradients).
- ``decoders``: ingest throughput of every message type and payload encoding.
- ``offline``: ``ibec3 calibrate`` wall time on a 14 s, 1 M events/s bag.
- ``node``: live against offline: realistic DAVIS346 recordings played in real time into
  the node and calibrated by ``~/calibrate``, beside ``ibec3 calibrate`` on the same bags
  (views, errors, dropped windows, latency).
- ``live``: the node fed 10 M events/s of evt3 in 1 ms packets from simulated
  Prophesee HD (1280x720) and GenX320 sensors: decoded share, drops, latency, memory.
- ``flashing``: the twelve real DVS128 recordings of a flashing board
  (``../shared/data/real_dvs128_flashing``) calibrated fully automatically, against the
  recordings' own reference calibration, beside OpenCV's corners without the symmetry
  refinement.
- ``rig``: two event cameras calibrated together (:mod:`benchmarks.rig`): extrinsics,
  clock offset and rectification against the simulator's truth.
- ``overload``: the node flooded with ten times the rate it sustains for a minute:
  memory, counted drops, recovery, shutdown under load.

Every figure printed is measured in this run on this machine.
"""

from __future__ import annotations

import argparse
import atexit
import json
import os
from pathlib import Path
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time

import cv2
import numpy as np

from benchmarks.rig import (bench_rig, bench_rig_frames_live, bench_rig_frames_realtime,
                            bench_rig_live)
from benchmarks.zoo import (bench_aprilgrid, bench_charuco, bench_partial, bench_partial_zoo,
                            bench_scenarios, bench_zoo)
from ibec3_ros.resources import executable

ROOT = Path(__file__).resolve().parent.parent
CACHE = ROOT / '.cache' / 'bench'
SECONDS = 14.0
PRESETS = (('davis346_paper', 'plumb_bob'), ('davis346_fisheye', 'equidistant'),
           ('davis346_narrow', 'plumb_bob'))

# Paper (IBEC3, Table 1) errors against its frame-based ground truth.
PAPER_ERRORS = {'IBEC3 automatic': (-7.4, 19.0, 11.0), 'E-Calib': (-2.7, 3.6, 2.6)}


def simulation(name: str, seconds: float = SECONDS, seed: int = 1, sensor: str | None = None):
    """A simulated recording (cached, :func:`benchmarks.zoo.cached_simulation`):
    SimulationResult with its trajectory."""
    from ibec3_ros.sim import preset
    from benchmarks.zoo import cached_simulation
    return cached_simulation(preset(name, duration_s=seconds, seed=seed, sensor=sensor))


def thin_to_rate(events, rate_hz: float, seed: int = 0):
    """Keep a random subset of events so that the stream has ``rate_hz`` events/s."""
    from ibec3_ros.core.events import EventBatch
    keep_fraction = min(1.0, rate_hz * events.duration_s / len(events))
    keep = np.random.default_rng(seed).random(len(events)) < keep_fraction
    return EventBatch(events.x[keep], events.y[keep], events.t[keep], events.p[keep],
                      events.t0_ns, events.width, events.height)


def errors(truth, estimate):
    from ibec3_ros.core.camera import ray_error
    e = ray_error(truth, estimate)
    return float(np.max(np.abs(e.focal_error_pct))), e.principal_point_error_px, e.mean_px


# ----------------------------------------------------------------------------- accuracy


def bench_accuracy() -> dict:
    from benchmarks.frames import frame_calibration
    from ibec3_ros.config import Ibec3Config
    from ibec3_ros.core import CalibrationSession, iter_windows
    from benchmarks.zoo import bench_options
    print('\n== accuracy: fully automatic, event-only, against the simulator\'s truth ==')
    rows = []
    for name, model in PRESETS:
        sim = simulation(name)
        cfg = Ibec3Config(distortion_model=model, **bench_options())
        start = time.perf_counter()
        session = CalibrationSession(cfg, sim.camera.width, sim.camera.height)
        for window in iter_windows(sim.events, window_s=cfg.window_s,
                                   overlap=cfg.window_overlap):
            session.process(window)
        paper_like = session.calibrate(require_ready=False, refine_passes=0)
        result = session.calibrate(require_ready=False)
        seconds = time.perf_counter() - start
        ev_err = errors(sim.camera, result.camera)
        a_err = errors(sim.camera, paper_like.camera)
        frames = {}
        for label, exposure in (('frames 5 ms exposure', 0.005), ('frames ideal', 0.0)):
            fr, detected, used = frame_calibration(sim, exposure_s=exposure,
                                                   noise=0.01 if exposure else 0.0,
                                                   model=model)
            frames[label] = (errors(sim.camera, fr.camera), fr, detected, used)
        rows.append(dict(name=name, model=model, events=len(sim.events), views=len(session.views),
                         windows=session.stats.windows_processed, result=result,
                         errors=ev_err, stage_a=a_err, frames=frames, seconds=seconds,
                         truth=sim.camera))
    print(f'{"sequence":18s} {"method":28s} {"views":>6s} {"focal %":>8s} {"pp px":>7s} '
          f'{"ray px":>7s}  std fx / cx (px)')
    for r in rows:
        cam = r['truth']
        print(f'{r["name"]:18s} {"truth":28s} {"":>6s}  fx {cam.fx:.1f} fy {cam.fy:.1f} '
              f'cx {cam.cx:.1f} cy {cam.cy:.1f} ({r["model"]})')
        s = r['result'].std
        print(f'{"":18s} {"events, ibec3_ros":28s} {len(r["result"].views_used):6d} '
              f'{r["errors"][0]:8.3f} {r["errors"][1]:7.2f} {r["errors"][2]:7.3f}  '
              f'{s.get("fx", float("nan")):.2f} / {s.get("cx", float("nan")):.2f}')
        print(f'{"":18s} {"events, one velocity only":28s} {r["views"]:6d} '
              f'{r["stage_a"][0]:8.3f} {r["stage_a"][1]:7.2f} {r["stage_a"][2]:7.3f}')
        for label, (err, fr, detected, used) in r['frames'].items():
            s = fr.std
            print(f'{"":18s} {label:28s} {used:6d} {err[0]:8.3f} {err[1]:7.2f} {err[2]:7.3f}  '
                  f'{s.get("fx", float("nan")):.2f} / {s.get("cx", float("nan")):.2f}'
                  f'   ({detected} frames detected)')
        blurred = r['frames']['frames 5 ms exposure'][0]
        ratio = [e / max(f, 1e-9) for e, f in zip(r['errors'], blurred)]
        ideal = [e / max(f, 1e-9) for e, f in zip(r['errors'], r['frames']['frames ideal'][0])]
        print(f'{"":18s} {"events / frames (5 ms)":28s} {"":6s} {ratio[0]:8.2f} {ratio[1]:7.2f} '
              f'{ratio[2]:7.2f}')
        print(f'{"":18s} {"events / frames (ideal)":28s} {"":6s} {ideal[0]:8.2f} {ideal[1]:7.2f} '
              f'{ideal[2]:7.2f}')
        print(f'{"":18s} ({r["windows"]} windows, {r["events"] / SECONDS / 1e6:.2f} Mev/s, '
              f'{r["seconds"]:.1f} s to process and calibrate)')
    for label, (f, c, ray) in PAPER_ERRORS.items():
        print(f'{"paper (Table 1)":18s} {label:28s} {"":6s} {abs(f):8.1f} {c:7.1f} '
              f'{ray:7.1f}   (ray error moved onto the paper\'s lens)')
    print('targets: focal <= 0.5 %, principal point <= 1.5 px, ray error <= 0.3 px; '
          'events within 1.5x of frames on every error')
    out = {r['name']: {'focal_pct': r['errors'][0], 'pp_px': r['errors'][1],
                       'ray_px': r['errors'][2]} for r in rows}
    out['sensors'] = bench_sensors()
    return out


# Lens x sensor rows of the sensor table (the issue's: every sensor on the paper's lens,
# indoor on the others, ideal beside them).
SENSOR_ROWS = (('davis346_paper', 'plumb_bob', 'ideal'), ('davis346_paper', 'plumb_bob', 'indoor'),
               ('davis346_paper', 'plumb_bob', 'dim'), ('davis346_paper', 'plumb_bob', 'flicker'),
               ('davis346_paper', 'plumb_bob', 'busy'),
               ('davis346_narrow', 'plumb_bob', 'indoor'),
               ('davis346_fisheye', 'equidistant', 'ideal'),
               ('davis346_fisheye', 'equidistant', 'indoor'))


def bench_sensors(seeds: int | None = None, seconds: float = 16.0) -> dict:
    """Lens x sensor preset, ``seeds`` motions each (IBEC3_BENCH_SEEDS, default 3): mean
    and range of every error, events beside frames (5 ms exposure) of the same motion."""
    from benchmarks.frames import frame_calibration
    from ibec3_ros.config import Ibec3Config
    from ibec3_ros.core import CalibrationSession, iter_windows
    from ibec3_ros.errors import CalibrationError
    from benchmarks.zoo import bench_options, bench_seeds
    seed_list = list(range(1, seeds + 1)) if seeds else bench_seeds()
    print(f'\n== accuracy by sensor: {seconds:g} s of waving, seeds {seed_list}, simulated ==')
    print('(the sensor presets of ibec3_ros.sim.SENSOR_PRESETS: ideal DVS; indoor '
          'and dim with v2e-like thresholds, photoreceptor lag, leak, shot noise, jitter, '
          'readout limit, a matte print held by hand; flicker: indoor under a 100 Hz lamp; '
          'busy: indoor with people walking past behind the board; '
          'the paper\'s Table 1 is real data and is not comparable)')
    head = (f'{"lens":17s} {"sensor":7s} {"method":7s} {"views":>9s} {"focal %":>15s} '
            f'{"pp px":>15s} {"ray px":>15s} {"valid %":>8s}')
    print(head)
    table = {}
    for name, model, sensor in SENSOR_ROWS:
        per = {'events': [], 'frames': []}
        for seed in seed_list:
            sim = simulation(name, seconds, seed, sensor)
            cfg = Ibec3Config(distortion_model=model, **bench_options())
            session = CalibrationSession(cfg, sim.camera.width, sim.camera.height)
            for window in iter_windows(sim.events, window_s=cfg.window_s,
                                       overlap=cfg.window_overlap):
                session.process(window)
            try:
                result = session.calibrate(require_ready=False)
                per['events'].append((len(result.views_used), *errors(sim.camera, result.camera),
                                      100 * result.valid_fraction))
            except CalibrationError as err:
                print(f'  {name} {sensor} seed {seed}: {err}')
            frames, _, used = frame_calibration(sim, exposure_s=0.005, noise=0.01, model=model)
            per['frames'].append((used, *errors(sim.camera, frames.camera),
                                  100 * frames.camera.valid_fraction()))
        for method, values in per.items():
            if not values:
                continue
            v = np.array(values, float)

            def cell(k, fmt):
                return (f'{fmt.format(v[:, k].mean())} ({fmt.format(v[:, k].min())}-'
                        f'{fmt.format(v[:, k].max())})')
            print(f'{name[9:]:17s} {sensor:7s} {method:7s} {cell(0, "{:.0f}"):>9s} '
                  f'{cell(1, "{:.2f}"):>15s} {cell(2, "{:.2f}"):>15s} {cell(3, "{:.3f}"):>15s} '
                  f'{v[:, 4].min():8.1f}')
            table[f'{name}/{sensor}/{method}'] = v.mean(0).tolist()
    print('targets: indoor on the paper\'s lens: focal <= 0.2 %, pp <= 1.0 px, ray <= 0.15 px, '
          '>= 30 views; fisheye indoor: ray <= 0.5 px, valid on at least as much of the image '
          'as the frames\' calibration; ideal rows no worse than before')
    return table


# ----------------------------------------------------------------------------- speed


def _baseline_fit(x, y, t, p, t_ref, shape, epsilon=0.5):
    """The paper's description done plainly: np.add.at bilinear IWE, R1, BFGS numeric."""
    from scipy.optimize import minimize
    h, w = shape

    def iwe(v):
        xw = x + (t_ref - t) * v[0]
        yw = y + (t_ref - t) * v[1]
        img = np.zeros((h + 1, w + 1))
        ok = (xw >= 0) & (xw < w - 1) & (yw >= 0) & (yw < h - 1)
        xw, yw, pw = xw[ok], yw[ok], p[ok]
        ix, iy = xw.astype(int), yw.astype(int)
        a, b = xw - ix, yw - iy
        np.add.at(img, (iy, ix), pw * (1 - a) * (1 - b))
        np.add.at(img, (iy, ix + 1), pw * a * (1 - b))
        np.add.at(img, (iy + 1, ix), pw * (1 - a) * b)
        np.add.at(img, (iy + 1, ix + 1), pw * a * b)
        return img

    def loss(v):
        img = iwe(v)
        return -(np.sum(img ** 2) + np.sum(epsilon ** np.abs(img)))

    res = minimize(loss, np.zeros(2), method='BFGS', options={'maxiter': 50})
    img = iwe(res.x)
    g = cv2.GaussianBlur(img.astype(np.float32), (0, 0), 1.0)
    gx, gy = np.gradient(g)
    _ = np.sum(np.sqrt(gx ** 2 + gy ** 2))
    return res.x


SPEED_SENSORS = ('ideal', 'indoor', 'dim', 'flicker', 'busy')
STAGES = ('flicker', 'motion', 'iwe', 'quality', 'corners', 'acceleration', 'retry',
          'flashing')


def _window_times(events, cfg) -> dict:
    """Milliseconds per window (median and mean of the whole process) and per stage (mean
    over all windows: a stage that did not run costs 0) of a session fed every window of
    ``events``, as an offline run or the node does."""
    from ibec3_ros.core import CalibrationSession, iter_windows
    session = CalibrationSession(cfg, events.width, events.height)
    total, stages, sizes, accepted = [], {k: [] for k in STAGES}, [], 0
    for w in iter_windows(events, window_s=cfg.window_s, overlap=cfg.window_overlap):
        start = time.perf_counter()
        r = session.process(w)
        total.append(1e3 * (time.perf_counter() - start))
        sizes.append(len(w.events))
        accepted += r.accepted
        for k in STAGES:
            stages[k].append(r.timings_ms.get(k, 0.0))
    return {'windows': len(total), 'events': float(np.median(sizes)),
            'median_ms': float(np.median(total)), 'mean_ms': float(np.mean(total)),
            'accepted': accepted, **{k: float(np.mean(v)) for k, v in stages.items()}}


def bench_speed() -> dict:
    """Time per window, one core, through every stage, on every sensor preset (the
    DAVIS346 with the paper's lens) and the largest sensor."""
    from ibec3_ros.config import Ibec3Config
    from ibec3_ros.core.motion import dithered_subsample
    print('\n== speed: a session fed 0.1 s windows (0.25 overlap), one core, every stage ==')
    cv2.setNumThreads(1)
    cfg = Ibec3Config()
    print(f'{"stream":36s} {"windows":>7s} {"events":>8s} {"median":>7s} {"mean":>6s}  '
          'mean ms per window: ' + ' '.join(f'{k[:7]:>7s}' for k in STAGES))
    out = {}
    rows = [(f'DAVIS346 {sensor}, 1 M events/s', 'davis346_paper', sensor, 1.0e6, 6.0)
            for sensor in SPEED_SENSORS]
    rows += [(f'DAVIS346 {sensor}, as simulated', 'davis346_paper', sensor, None, 6.0)
             for sensor in ('ideal', 'indoor')]
    rows.append(('Prophesee HD indoor, 10 M events/s', 'prophesee_hd', 'indoor', 1.0e7, 2.0))
    for label, name, sensor, rate, seconds in rows:
        sim = simulation(name, seconds, 1, sensor)
        events = thin_to_rate(sim.events, rate) if rate else sim.events
        t = _window_times(events, cfg)
        out[label] = t
        print(f'{label:36s} {t["windows"]:7d} {t["events"]:8.0f} {t["median_ms"]:7.1f} '
              f'{t["mean_ms"]:6.1f}  {"":20s}' + ' '.join(f'{t[k]:7.1f}' for k in STAGES))
    print('targets: a realistic DAVIS346 window (indoor, 100 k events) <= 30 ms median; a '
          'live DAVIS346 has 75 ms per window (0.1 s windows, 0.25 overlap)')
    # The paper done plainly, on the motion fit and IWE alone.
    sim = simulation('davis346_paper', 6.0, 1, 'ideal')
    from ibec3_ros.core import iter_windows
    windows = list(iter_windows(thin_to_rate(sim.events, 1.0e6), window_s=0.1))[5::8][:6]
    base_all, base_sub = [], []
    for w in windows:
        e = w.events
        start = time.perf_counter()
        _baseline_fit(e.x.astype(float), e.y.astype(float), e.t, e.p.astype(float), w.t_ref,
                      (e.height, e.width))
        base_all.append(1e3 * (time.perf_counter() - start))
        sub, _, _ = dithered_subsample(e.x, e.y, cfg.max_fit_events)
        start = time.perf_counter()
        _baseline_fit(e.x[sub].astype(float), e.y[sub].astype(float), e.t[sub],
                      e.p[sub].astype(float), w.t_ref, (e.height, e.width))
        base_sub.append(1e3 * (time.perf_counter() - start))
    ideal = out['DAVIS346 ideal, 1 M events/s']
    ours = ideal['motion'] + ideal['iwe']
    print(f'straightforward paper implementation (np.add.at IWE, BFGS numeric gradients), '
          f'motion fit + IWE: {np.median(base_all):.0f} ms on all events '
          f'({np.median(base_all) / ours:.0f}x ours), {np.median(base_sub):.0f} ms on the '
          f'{cfg.max_fit_events} events our optimizer uses ({np.median(base_sub) / ours:.0f}x)')
    out['baseline_ms'] = float(np.median(base_all))
    return out


# ----------------------------------------------------------------------------- decoders


SHARED_DATA = Path(os.environ.get('IBEC3_SHARED_DATA', ROOT.parent / 'shared' / 'data'))


def _spread(values, digits: int = 1) -> str:
    """Median and range of repeated measurements."""
    v = np.asarray(values, float)
    return f'{np.median(v):.{digits}f} ({v.min():.{digits}f}-{v.max():.{digits}f})'


def _packets_of(events, per_packet: int, encoding: str | None) -> list[bytes]:
    """Events re-encoded as messages of ``per_packet`` events (dvs_msgs when encoding is
    None)."""
    from ibec3_ros.io.cdr import serialize_dvs_event_array, serialize_event_packet
    from ibec3_ros.io.codecs import (encode_evt3, encode_libcaer, encode_libcaer_cmp,
                                     encode_mono)
    t_ns = events.t0_ns + np.round(events.t * 1e9).astype(np.int64)
    out = []
    for k, a in enumerate(range(0, len(events), per_packet)):
        b = min(a + per_packet, len(events))
        x, y, t, p = events.x[a:b], events.y[a:b], t_ns[a:b], events.p[a:b] > 0
        w, h = events.width, events.height
        if encoding is None:
            out.append(serialize_dvs_event_array(int(t[-1]), 'c', w, h, x, y, t, p))
            continue
        if encoding == 'evt3':
            payload, base = encode_evt3(x, y, t - events.t0_ns, p), 0
        else:
            base = int(t[0])
            payload = {'libcaer_cmp': encode_libcaer_cmp, 'libcaer': encode_libcaer,
                       'mono': encode_mono}[encoding](x, y, t, p, time_base=base)
        out.append(serialize_event_packet(int(t[-1]), 'c', w, h, k, base, encoding, payload))
    return out


def _decode_rate(raws: list[bytes], msgtype: str, native: bool, runs: int,
                 chunk: int = 128) -> tuple[list[float], int]:
    """Events per second from serialized messages to EventBatches, one per run."""
    from ibec3_ros.io.decode import EventStreamDecoder
    rates = []
    for _ in range(runs):
        dec = EventStreamDecoder(msgtype, native=native)
        start = time.perf_counter()
        n = 0
        for k in range(0, len(raws), chunk):
            for batch in dec.decode_many(raws[k:k + chunk]):
                n += len(batch)
        rates.append(n / (time.perf_counter() - start) / 1e6)
    return rates, n


def _repeated_bag(path: Path, topic, times: int) -> Path:
    """The bag's event topic written ``times`` times over, one copy after the other (in
    the bag's own storage; cached)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from ibec3_ros.io.bag import iter_raw_messages, open_bag
    from ibec3_ros.io.msgdefs import typestore
    mcap = any(path.glob('*.mcap'))
    out = CACHE / f'{path.name}_x{times}_{"mcap" if mcap else "db3"}'
    if out.exists():
        return out
    reader = open_bag(path)
    messages = [(stamp, bytes(raw)) for stamp, raw in iter_raw_messages(reader, topic.name)]
    reader.close()
    span = messages[-1][0] - messages[0][0] + 10_000_000
    tmp = out.with_name(out.name + '.tmp')
    shutil.rmtree(tmp, ignore_errors=True)
    writer = Writer(tmp, version=8,
                    storage_plugin=StoragePlugin.MCAP if mcap else StoragePlugin.SQLITE3)
    writer.open()
    conn = writer.add_connection(topic.name, topic.msgtype, typestore=typestore())
    for k in range(times):
        for stamp, raw in messages:
            writer.write(conn, stamp + k * span, raw)
    writer.close()
    tmp.rename(out)
    return out


def bench_decoders(runs: int = 5) -> dict:
    """Bytes to EventBatches: real recordings as recorded, and re-encoded at real and large
    packet sizes, numpy beside the compiled kernels."""
    from ibec3_ros.core.events import concatenate
    from ibec3_ros.io.bag import find_event_topic, iter_event_batches, iter_raw_messages, \
        open_bag
    from ibec3_ros.io.cdr import DVS_EVENT_ARRAY, EVENT_PACKET
    from ibec3_ros.io.native import available
    print(f'\n== decoders: M events/s from serialized messages to event batches, one core '
          f'(median and range of {runs} runs; target >= 100) ==')
    if not available():
        print('(compiled decoders not built: numpy only)')
    backends = [('numpy', False)] + ([('compiled', True)] if available() else [])
    out = {}
    print(f'{"messages":46s} {"events/msg":>10s} ' + ' '.join(f'{b:>22s}' for b, _ in backends))

    def row(label, raws, msgtype, events_per_msg):
        cells = []
        for name, native in backends:
            rates, _ = _decode_rate(raws, msgtype, native, runs)
            out[f'{label} / {name}'] = float(np.median(rates))
            cells.append(f'{_spread(rates):>22s}')
        print(f'{label:46s} {events_per_msg:10.0f} ' + ' '.join(cells), flush=True)

    real = {}
    for folder, label in (('real_davis346_libcaer_cmp', 'real DAVIS346 bag, libcaer_cmp'),
                          ('real_prophesee_evt3', 'real Prophesee bag, evt3')):
        path = SHARED_DATA / folder
        if not path.exists():
            print(f'{label}: {path} absent, skipped')
            continue
        reader = open_bag(path)
        topic = find_event_topic(reader)
        raws = [bytes(raw) for _, raw in iter_raw_messages(reader, topic.name)]
        real[folder] = concatenate(list(iter_event_batches(reader, topic)))
        reader.close()
        row(label + ' (as recorded)', raws, EVENT_PACKET, len(real[folder]) / len(raws))
        # The whole way: open the bag, read it, decode it; as recorded (a few hundred
        # thousand events: opening the bag weighs) and repeated 40 times (as issue #21
        # measured it).
        for bag, what in ((path, 'from the bag file'),
                          (_repeated_bag(path, topic, 40), 'repeated 40 times, bag file')):
            rates = []
            for _ in range(runs):
                start = time.perf_counter()
                reader = open_bag(bag)
                n = sum(len(b) for b in iter_event_batches(reader, find_event_topic(reader)))
                reader.close()
                rates.append(n / (time.perf_counter() - start) / 1e6)
            out[f'{label} {what}'] = float(np.median(rates))
            print(f'{"  " + what + " (rosbags reading)":46s} {"":10s} '
                  f'{_spread(rates):>22s}  (default backend)', flush=True)
    events = real.get('real_davis346_libcaer_cmp')
    if events is None:
        events = simulation('davis346_paper').events.slice(0, 600_000)
    for per in (5700, 660, 44000):
        kind = {5700: 'DAVIS346 packet size', 660: 'Prophesee packet size',
                44000: 'large packets'}[per]
        for encoding in (None, 'libcaer_cmp', 'libcaer', 'evt3', 'mono'):
            if per == 660 and encoding not in ('evt3', None):
                continue
            raws = _packets_of(events, per, encoding)
            label = f'{"dvs_msgs" if encoding is None else encoding}, {kind}'
            row(label, raws, DVS_EVENT_ARRAY if encoding is None else EVENT_PACKET, per)
    return out


# ----------------------------------------------------------------------------- offline


def bench_offline() -> dict:
    from ibec3_ros.io.bag import write_event_bag
    from ibec3_ros.io.cdr import EVENT_PACKET
    print('\n== offline: ibec3 calibrate on a 14 s bag of 1 M events/s ==')
    sim = simulation('davis346_paper')
    events = thin_to_rate(sim.events, 1.0e6)
    bag = CACHE / 'offline_1Mevs_packet'
    if not bag.exists():
        write_event_bag(bag, events, msgtype=EVENT_PACKET, encoding='libcaer_cmp',
                        topic='/event_camera/events')
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        out = subprocess.run([sys.executable, '-m', 'ibec3_ros.cli', 'calibrate', str(bag),
                              '--board', '8x6', '--square', '0.03', '-o', f'{tmp}/c.yaml',
                              '--json'], capture_output=True, text=True)
        wall = time.perf_counter() - start
    if out.returncode:
        print(out.stderr)
        return {}
    summary = json.loads(out.stdout)
    windows = summary['windows']
    err = errors(sim.camera, _camera_from_summary(summary, sim.camera))
    print(f'{len(events) / 1e6:.1f} M events, {windows} windows, {summary["views"]} views: '
          f'{wall:.1f} s wall (target <= 4 s); focal {err[0]:.3f} %, pp {err[1]:.2f} px, '
          f'ray {err[2]:.3f} px')
    speed = bench_baseline_per_window(events)
    print(f'straightforward paper implementation on the same windows: {speed:.0f} ms per '
          f'window -> about {speed * windows / 1e3:.0f} s for the motion fits alone '
          f'(extrapolated from a sample of windows)')
    return {'wall_s': wall}


def _camera_from_summary(summary, truth):
    from ibec3_ros.core.camera import CameraModel
    K = np.array([[summary['fx'], 0, summary['cx']], [0, summary['fy'], summary['cy']],
                  [0, 0, 1]])
    return CameraModel(truth.width, truth.height, K, np.array(summary['distortion']),
                       summary['model'])


def bench_baseline_per_window(events) -> float:
    from ibec3_ros.core import iter_windows
    windows = list(iter_windows(events, window_s=0.1, overlap=0.5))
    sample = windows[::max(1, len(windows) // 5)][:5]
    times = []
    for w in sample:
        e = w.events
        start = time.perf_counter()
        _baseline_fit(e.x.astype(float), e.y.astype(float), e.t, e.p.astype(float), w.t_ref,
                      (e.height, e.width))
        times.append(1e3 * (time.perf_counter() - start))
    return float(np.median(times))


# ----------------------------------------------------------------------------- node


def _offline_calibration(bag: Path, sim) -> dict:
    """``ibec3 calibrate`` on a bag: views used (as ``~/calibrate`` reports them) and
    errors against the simulator's truth."""
    with tempfile.TemporaryDirectory() as tmp:
        out = subprocess.run([sys.executable, '-m', 'ibec3_ros.cli', 'calibrate', str(bag),
                              '-o', f'{tmp}/c.yaml', '--json'], capture_output=True, text=True)
    if out.returncode:
        return {'error': out.stderr.strip().splitlines()[-1:]}
    summary = json.loads(out.stdout)
    err = errors(sim.camera, _camera_from_summary(summary, sim.camera))
    return {'views': summary['views_used'], 'focal_pct': err[0], 'pp_px': err[1], 'ray_px': err[2]}


def _live_calibration(bag: Path, sim) -> dict:
    """The bag played in real time into ``ibec3_node``, then ``~/calibrate``: views used,
    errors, dropped windows and latency from the node's last status."""
    from ibec3_ros.core.camera_info import read_camera_info
    run = _LiveRun(['-p', 'event_topic:=/event_camera/events'])
    yaml_path = Path(run.env['ROS_HOME']) / 'c.yaml'
    try:
        play = subprocess.run([sys.executable, '-m', 'ibec3_ros.cli', 'play', str(bag)],
                              env=run.env, capture_output=True, text=True)
        time.sleep(2.0)     # the last windows
        call = subprocess.run([sys.executable, str(ROOT / 'test' / 'helpers' /
                                                   'call_trigger.py'), '/ibec3/calibrate',
                               '120'], env=run.env, capture_output=True, text=True)
    finally:
        rows = run.statuses()
        run.close()
    values = rows[-1]['values'] if rows else {}
    out = {k: values.get(k) for k in ('windows_received', 'windows_processed',
                                      'windows_dropped', 'latency_ms_median', 'views_kept')}
    answer = next((json.loads(ln[len('RESULT '):]) for ln in call.stdout.splitlines()
                   if ln.startswith('RESULT ')), None)
    if play.returncode or answer is None or not answer['success']:
        return dict(out, error=answer['message'] if answer else play.stderr[-300:])
    err = errors(sim.camera, read_camera_info(yaml_path).camera)
    return dict(out, views=int(answer['message'].split(' over ')[1].split()[0]),
                focal_pct=err[0], pp_px=err[1], ray_px=err[2])


def bench_node(seeds: int = 3, seconds: float = 12.0) -> dict:
    """Live against offline: each seed's realistic (``indoor``) recording played in real
    time into the node and calibrated by ``~/calibrate``, and the same bag through
    ``ibec3 calibrate``."""
    from ibec3_ros.io.bag import write_event_bag
    from ibec3_ros.io.cdr import EVENT_PACKET
    print(f'\n== node: live against offline, {seconds:g} s DAVIS346 indoor recordings '
          'played in real time (EventPacket libcaer_cmp) ==')
    rows = {}
    for seed in range(1, seeds + 1):
        sim = simulation('davis346_paper', seconds, seed, 'indoor')
        bag = CACHE / f'node_indoor_{seed}_{seconds:g}s'
        if not bag.exists():
            write_event_bag(bag, sim.events, msgtype=EVENT_PACKET, encoding='libcaer_cmp',
                            topic='/event_camera/events')
        rows[seed] = {'offline': _offline_calibration(bag, sim),
                      'live': _live_calibration(bag, sim)}
        rate = len(sim.events) / sim.events.duration_s / 1e6
        print(f'seed {seed} ({rate:.1f} M events/s):')
        for mode in ('offline', 'live'):
            r = rows[seed][mode]
            if 'error' in r:
                print(f'  {mode:8s} failed: {r["error"]}')
                continue
            line = (f'  {mode:8s} {r["views"]:3d} views used, focal {r["focal_pct"]:.3f} %, '
                    f'pp {r["pp_px"]:.2f} px, ray {r["ray_px"]:.3f} px')
            if mode == 'live':
                line += (f'; windows {r["windows_processed"]}/{r["windows_received"]} '
                         f'processed, {r["windows_dropped"]} dropped (target 0), median '
                         f'latency {r["latency_ms_median"]} ms (target <= 100)')
            print(line)
    for mode in ('offline', 'live'):
        done = [r[mode] for r in rows.values() if 'error' not in r[mode]]
        if done:
            print(f'{mode:8s} over {len(done)} seeds: focal '
                  f'{_spread([r["focal_pct"] for r in done], 3)} %, ray '
                  f'{_spread([r["ray_px"] for r in done], 3)} px')
    return rows


# ----------------------------------------------------------------------------- overload


def _stream_pool(factors, *, name='davis346_paper', packet_s=0.01, encoding='libcaer_cmp',
                 sim_seconds=SECONDS, rate_hz=None):
    """Pre-encoded payloads at multiples of a rate (the recording's, or ``rate_hz``), named
    by the multiple (cached). Pools last a multiple of 4096 us (see stream_publisher)."""
    from benchmarks.stream_publisher import build_pool
    path = CACHE / (f'pool_{name}_{encoding}_{packet_s:g}_{rate_hz or 0:g}_'
                    f'{"_".join(map(str, factors))}.npz')
    if not path.exists():
        sim = simulation(name, seconds=sim_seconds)
        base = rate_hz or len(sim.events) / sim.spec.duration_s
        seconds = 2.56 if packet_s >= 0.01 else 2.048
        print(f'  encoding a stream pool at {factors} x {base / 1e6:.1f} M events/s (cached in '
              f'{CACHE}) ...', flush=True)
        pool = build_pool(sim.events, {str(f): f * base for f in factors}, packet_s=packet_s,
                          seconds=seconds, encoding=encoding)
        np.savez(path, width=sim.camera.width, height=sim.camera.height, encoding=encoding,
                 packet_s=packet_s, base_rate=base, **pool)
    return path


class _LiveRun:
    """A node, a status echo and a publisher, all on loopback in a domain of their own."""

    def __init__(self, params: list[str]):
        self.env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                        ROS_DOMAIN_ID=str(random.SystemRandom().randint(1, 100)),
                        ROS_HOME=tempfile.mkdtemp(prefix='ibec3-bench-'))
        # Read after close() (the YAML, the status echo): removed when the bench exits.
        atexit.register(shutil.rmtree, self.env['ROS_HOME'], ignore_errors=True)
        # IBEC3_BENCH_NODE_PARAMS: more node parameters (e.g. worker_processes:=0, the
        # pipeline in the node's own process), space-separated.
        extra = [a for p in os.environ.get('IBEC3_BENCH_NODE_PARAMS', '').split()
                 for a in ('-p', p)]
        args = [executable('ibec3_node'), '--ros-args', '-p',
                'event_topic:=/bench/events', '-p',
                f'camera_info_url:=file://{self.env["ROS_HOME"]}/c.yaml', *params, *extra]
        self.node = subprocess.Popen(args, env=self.env, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL)
        self.status_file = Path(self.env['ROS_HOME']) / 'status.jsonl'
        self._status_out = open(self.status_file, 'w')
        self.status = subprocess.Popen(
            [sys.executable, str(ROOT / 'test' / 'helpers' / 'echo_status.py'),
             '/ibec3/status'], env=self.env, stdout=self._status_out, text=True)
        time.sleep(3)

    def publish(self, pool: Path, phases: str) -> tuple[float, list[str]]:
        start = time.monotonic()
        out = subprocess.run([sys.executable, '-m', 'benchmarks.stream_publisher', str(pool),
                              '/bench/events', phases], env=self.env, capture_output=True,
                             text=True, cwd=ROOT)
        return start, [ln for ln in out.stdout.splitlines() if ln.startswith('PHASE')]

    def statuses(self) -> list[dict]:
        rows = []
        for line in self.status_file.read_text().splitlines():
            if line.startswith('STATUS '):
                rows.append(json.loads(line[len('STATUS '):]))
        return rows

    def rss_mb(self) -> float:
        """Resident memory of the node and its worker processes, MB."""
        pids = [self.node.pid]
        children = Path(f'/proc/{self.node.pid}/task/{self.node.pid}/children')
        if children.exists():
            pids += [int(p) for p in children.read_text().split()]
        total = 0.0
        for pid in pids:
            try:
                lines = Path(f'/proc/{pid}/status').read_text().splitlines()
            except OSError:
                continue
            total += sum(int(ln.split()[1]) / 1024 for ln in lines if ln.startswith('VmRSS:'))
        return total if total else float('nan')

    def close(self) -> float:
        """Stop everything; return the node's exit time after SIGINT, seconds."""
        start = time.monotonic()
        if self.node.poll() is None:
            self.node.send_signal(signal.SIGINT)
            try:
                self.node.wait(10)
            except subprocess.TimeoutExpired:
                self.node.kill()
                self.node.wait()
        took = time.monotonic() - start
        self.status.send_signal(signal.SIGINT)
        self.status.wait(10)
        self._status_out.close()
        return took


def _value(row, key, default=0):
    return int(row['values'].get(key, default))


def _phase_rows(rows, start, end):
    return [r for r in rows if start <= r['t'] <= end]


def bench_overload(flood_s: float = 60.0) -> dict:
    """The node flooded with ten times the rate it sustains: bounded, counted, recovering."""
    print('\n== overload: ten times the sustainable rate for a minute ==')
    ramp = (1, 2, 4, 8)
    run = _LiveRun([])
    try:
        pool = _stream_pool(ramp)
        base = float(np.load(pool)['base_rate'])
        start, phases = run.publish(pool, ','.join(f'{f}:8' for f in ramp))
        rows = run.statuses()
        sustained = 0
        for k, f in enumerate(ramp):
            sel = _phase_rows(rows, start + 8 * k + 2, start + 8 * (k + 1) + 1)
            if len(sel) >= 2 and _value(sel[-1], 'windows_dropped') == _value(
                    sel[0], 'windows_dropped') and _value(sel[-1], 'windows_processed') > \
                    _value(sel[0], 'windows_processed'):
                sustained = f
        print('ramp: ' + '; '.join(phases))
    finally:
        run.close()
    if not sustained:
        print('the node dropped windows even at the base rate: no flood measured')
        return {}
    flood = 10 * sustained
    print(f'sustained: {sustained} x = {sustained * base / 1e6:.1f} M events/s without a '
          f'dropped window; flooding with {flood} x')
    pool = _stream_pool((1, flood))
    run = _LiveRun([])
    rss = []
    try:
        import threading
        stop = threading.Event()

        def sample():
            while not stop.is_set():
                rss.append((time.monotonic(), run.rss_mb()))
                time.sleep(0.5)
        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        start, phases = run.publish(pool, f'{flood}:{flood_s:g},1:10')
        # A second flood, stopped by SIGINT half-way: shutdown under load.
        publisher = subprocess.Popen([sys.executable, '-m', 'benchmarks.stream_publisher',
                                      str(pool), '/bench/events', f'{flood}:20'],
                                     env=run.env, cwd=ROOT, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL)
        time.sleep(6)
        stop.set()
        rows = run.statuses()
        exit_s = run.close()
        publisher.terminate()
        publisher.wait(10)
    except BaseException:
        run.close()
        raise
    flood_rows = _phase_rows(rows, start, start + flood_s)
    calm = _phase_rows(rows, start + flood_s, start + flood_s + 10)
    first, last = flood_rows[0], flood_rows[-1]
    received = _value(last, 'windows_received') - _value(first, 'windows_received')
    processed = _value(last, 'windows_processed') - _value(first, 'windows_processed')
    dropped = _value(last, 'windows_dropped') - _value(first, 'windows_dropped')
    pending = _value(last, 'windows_pending')
    in_flood = [m for t, m in rss if start + 5 <= t <= start + flood_s]
    recovered = next((r['t'] - start - flood_s for r in calm
                      if _value(r, 'windows_pending') <= 1 and all(
                          _value(q, 'windows_dropped') == _value(r, 'windows_dropped')
                          for q in calm if q['t'] >= r['t'])), float('nan'))
    print('; '.join(phases))
    # A window may be in a worker's hands (neither pending nor processed yet).
    waiting = pending - _value(first, 'windows_pending')
    balance = abs(received - (processed + dropped + waiting)) <= 1
    print(f'flood {flood_s:.0f} s: windows received {received}, processed {processed}, '
          f'dropped {dropped} (counted), pending at the end {pending}; every window '
          f'accounted for: {balance}')
    print(f'  messages dropped (raw buffer) {_value(last, "messages_dropped")}, packets lost '
          f'before the node (DDS, counted from seq) {_value(last, "lost_packets")}, events '
          f'dropped waiting for a window {_value(last, "events_dropped.buffer_full")}')
    print(f'  memory: RSS {min(in_flood):.0f}-{max(in_flood):.0f} MB over the flood (first and '
          f'last 10 s: {np.median(in_flood[:20]):.0f} / {np.median(in_flood[-20:]):.0f} MB)')
    print(f'recovery: windows no longer dropped {recovered:.1f} s after the flood ended')
    print(f'shutdown under a flood: {exit_s:.2f} s after SIGINT (target <= 2), exit code '
          f'{run.node.returncode}')
    return {'flood_factor': flood, 'windows_dropped': dropped, 'recovery_s': recovered,
            'exit_s': exit_s, 'rss_mb': [min(in_flood), max(in_flood)]}


# ----------------------------------------------------------------------------- live


def bench_live(seconds: float = 20.0) -> dict:
    """The node fed the largest sensors' streams in 1 ms evt3 packets, as metavision_driver
    sends them: what it decodes, drops and how late it is."""
    import threading
    print(f'\n== live: evt3 in 1 ms packets at 10 M events/s, {seconds:.0f} s, into ibec3_node ==')
    out = {}
    for name, label in (('prophesee_hd', 'Prophesee HD 1280x720'),
                        ('prophesee_genx320', 'GenX320 320x320')):
        pool = _stream_pool((1,), name=name, packet_s=0.001, encoding='evt3', sim_seconds=2.048,
                            rate_hz=10e6)
        width = int(np.load(pool)['width'])
        # Image speeds scale with the resolution: the HD sensor's board moves ~4x faster.
        max_speed = 2500.0 * max(1.0, width / 346)
        run = _LiveRun(['-p', f'max_speed_px_s:={max_speed:.0f}'])
        rss = []
        stop = threading.Event()

        def sample():
            while not stop.is_set():
                rss.append(run.rss_mb())
                time.sleep(0.5)
        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        try:
            start, phases = run.publish(pool, f'1:{seconds:g}')
            time.sleep(2.0)
        finally:
            stop.set()
            rows = run.statuses()
            run.close()
        sent = int(phases[0].rsplit('(', 1)[1].split()[0]) if phases else 0
        last = rows[-1]['values'] if rows else {}
        decoded = int(last.get('events_decoded', 0))
        values = {k: last.get(k) for k in ('windows_received', 'windows_processed',
                                           'windows_dropped', 'messages_dropped',
                                           'lost_packets', 'latency_ms_median',
                                           'process_ms_median', 'views_kept')}
        print(f'{label}: {phases[0] if phases else "nothing sent"}')
        print(f'  decoded {decoded / max(sent, 1):.1%} of the events sent (target >= 95 %); '
              f'packets lost before the node {values["lost_packets"]}, dropped in it '
              f'{values["messages_dropped"]}')
        print(f'  windows received {values["windows_received"]}, processed '
              f'{values["windows_processed"]}, dropped {values["windows_dropped"]} (target 0); '
              f'median latency from the message completing a window to its result '
              f'{values["latency_ms_median"]} ms (target <= 200); processing '
              f'{values["process_ms_median"]} ms per window; views {values["views_kept"]}')
        if rss:
            print(f'  node memory (RSS): {min(rss):.0f}-{max(rss):.0f} MB')
        out[name] = dict(values, decoded_fraction=decoded / max(sent, 1))
    return out


FLASHING_REFERENCE = {'fx': 91.16, 'fy': 91.25, 'cx': 66.96, 'cy': 67.58}


def _recording_number(path: Path) -> int:
    digits = ''.join(c for c in path.stem if c.isdigit())
    return int(digits) if digits else 0


def bench_flashing() -> dict:
    """The real DVS128 recordings, fully automatic: all twelve, and the two halves the
    thresholds were chosen on (the six lowest-numbered) and checked on (the others)."""
    from ibec3_ros.config import load_config
    from ibec3_ros.offline import calibrate_run, process_inputs
    print('\n== flashing: twelve real DVS128 recordings of a flashing board, fully automatic ==')
    files = sorted((SHARED_DATA / 'real_dvs128_flashing').glob('*.aedat'), key=_recording_number)
    if not files:
        print(f'{SHARED_DATA / "real_dvs128_flashing"} is absent: skipped')
        return {}
    config = load_config(board_cols=8, board_rows=4, square_size_m=0.0055)
    from ibec3_ros.io.recordings import summarize_recording
    ref = FLASHING_REFERENCE
    print(f'reference (the recordings\' own MATLAB calibration over 26 recordings): '
          f'fx {ref["fx"]} fy {ref["fy"]} cx {ref["cx"]} cy {ref["cy"]} (std 0.6 px in f, '
          '0.3-0.4 px in the principal point)')
    half = len(files) // 2
    sets = {'all twelve': files, 'tuning half (' + ' '.join(
        str(_recording_number(f)) for f in files[:half]) + ')': files[:half],
        'held-out half (' + ' '.join(str(_recording_number(f)) for f in files[half:]) + ')':
        files[half:]}
    print(f'{"recordings":30s} {"corners":34s} {"views":>5s} {"RMS px":>7s} {"fx %":>7s} '
          f'{"fy %":>7s} {"pp px":>6s} {"s":>5s} {"x real time":>11s} {"std fx, cx, cy":>17s} '
          f'{"expected px":>11s}')
    out = {}
    for set_name, chosen in sets.items():
        duration = sum(summarize_recording(f).duration_s for f in chosen)
        # One still pose per recording: a half gives at most six views.
        config = config.updated(min_views=min(10, len(chosen)))
        for name, refine in (('symmetry-refined (ibec3_ros)', True),
                             ('OpenCV findChessboardCornersSB', False)):
            chosen_config = config.updated(flash_refine_corners=refine)
            start = time.perf_counter()
            run = calibrate_run(process_inputs(chosen, chosen_config), chosen_config)
            wall = time.perf_counter() - start
            cam, res = run.result.camera, run.result
            fx, fy = 100 * (cam.fx / ref['fx'] - 1), 100 * (cam.fy / ref['fy'] - 1)
            pp = float(np.hypot(cam.cx - ref['cx'], cam.cy - ref['cy']))
            std = ', '.join(f'{res.std.get(k, float("nan")):.2f}' for k in ('fx', 'cx', 'cy'))
            expected = res.expected_error.covered_px if res.expected_error else float('nan')
            print(f'{set_name:30s} {name:34s} {len(run.session.views):5d} {res.rms_px:7.3f} '
                  f'{fx:+7.2f} {fy:+7.2f} {pp:6.2f} {wall:5.1f} {duration / wall:11.1f} '
                  f'{std:>17s} {expected:11.3f}')
            out[f'{set_name}/{name}'] = {'views': len(run.session.views), 'rms_px': res.rms_px,
                                         'fx_pct': fx, 'fy_pct': fy, 'pp_px': pp,
                                         'wall_s': wall}
    print('targets: >= 10 views (one per recording: 6 of 6 for a half), fx and fy within '
          '1.5 %, principal point within 1.5 px (a half has six views: its figures are '
          'looser); std: the calibration\'s own standard deviations, px (the reference\'s '
          'are 0.6 in f, 0.3-0.4 in the principal point); expected: the ray error it '
          'expects of itself where its views were')
    return out


SECTIONS = {'accuracy': bench_accuracy, 'zoo': bench_zoo, 'scenarios': bench_scenarios,
            'speed': bench_speed, 'decoders': bench_decoders,
            'offline': bench_offline, 'node': bench_node, 'live': bench_live,
            'overload': bench_overload, 'flashing': bench_flashing, 'rig': bench_rig,
            'rig_live': bench_rig_live, 'rig_frames_live': bench_rig_frames_live,
            'rig_frames_realtime': bench_rig_frames_realtime,
            'partial': bench_partial,
            'partial_zoo': bench_partial_zoo, 'charuco': bench_charuco,
            'aprilgrid': bench_aprilgrid}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='python -m benchmarks.run', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('sections', nargs='*', metavar='SECTION',
                        help=f'any of {", ".join(SECTIONS)} (default: all)')
    args = parser.parse_args(argv)
    unknown = sorted(set(args.sections) - set(SECTIONS))
    if unknown:
        parser.error(f'unknown sections {unknown}')
    from ibec3_ros.runtime import keep_freed_memory
    keep_freed_memory()
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    for name in args.sections or list(SECTIONS):
        SECTIONS[name]()
    return 0


if __name__ == '__main__':
    sys.exit(main())
