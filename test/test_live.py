"""The live feeder without ROS: buffering, drop policy, counters, threads, calibration.

Messages are the serialized bytes a subscription would hand over; time is a fake clock,
so the drop rules are tested exactly.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
import time

import numpy as np
import pytest

from ibec3_ros.config import Ibec3Config
from ibec3_ros.io.cdr import DVS_EVENT_ARRAY, EVENT_PACKET, serialize_event_packet
from ibec3_ros.io.codecs import encode_libcaer_cmp
from ibec3_ros.live import OK, WARN, LiveFeeder
from ibec3_ros.workers import WindowWorkers, WorkerDied, worker_count


class FakeClock:
    def __init__(self):
        self.now = 1000.0

    def __call__(self):
        return self.now


def packets(events, period_s=0.01, width=346, height=260, first_seq=0):
    """An event batch as serialized libcaer_cmp EventPackets of period_s each."""
    t_ns = events.t0_ns + np.round(events.t * 1e9).astype(np.int64)
    edges = np.searchsorted(events.t, np.arange(events.t[0], events.t[-1], period_s))
    out = []
    for k, (a, b) in enumerate(zip(edges[:-1], edges[1:])):
        if b <= a:
            continue
        base = int(t_ns[a]) // 1000 * 1000
        payload = encode_libcaer_cmp(events.x[a:b], events.y[a:b], t_ns[a:b],
                                     events.p[a:b] > 0, time_base=base)
        out.append(serialize_event_packet(int(t_ns[b - 1]), 'cam', width, height,
                                          first_seq + k, base, 'libcaer_cmp', payload))
    return out


@pytest.fixture(scope='module')
def stream(sim_recording):
    """3 s of the simulated recording as 10 ms packets."""
    ev = sim_recording.events
    return packets(ev.slice(0, int(np.searchsorted(ev.t, 3.0))))


def test_windows_are_cut_processed_and_counted(stream):
    clock = FakeClock()
    feeder = LiveFeeder(Ibec3Config(), EVENT_PACKET, clock=clock)
    results = []
    for k, raw in enumerate(stream):
        feeder.push(raw)
        if k % 20 == 19:
            clock.now += 0.02
            results += feeder.step()
    results += feeder.step()
    c = feeder.counters()
    assert c.messages_received == len(stream) and c.messages_dropped == 0
    assert c.windows_received == len(results) >= 35     # 3 s, a window every 75 ms
    assert c.windows_dropped == 0 and c.worker_errors == 0
    assert feeder.session.stats.windows_processed == len(results)
    assert feeder.session.stats.windows_accepted > 0
    report = feeder.status()
    values = dict(report.values)
    assert report.level == OK
    assert values['windows_received'] == str(len(results))
    assert values['sensor'] == '346x260'
    assert float(values['latency_ms_median']) == pytest.approx(20.0, abs=20.0)


def test_a_slow_worker_drops_whole_windows_oldest_first_and_counts_them(stream):
    feeder = LiveFeeder(Ibec3Config(max_pending_windows=3), EVENT_PACKET, clock=FakeClock())
    for raw in stream:
        feeder.push(raw)
    feeder.drain()                     # a worker that cuts but never gets to process
    c = feeder.counters()
    assert feeder.pending_windows == 3
    assert c.windows_dropped == c.windows_received - 3 > 20
    result, window = feeder.process_next()
    assert window.index == c.windows_received - 3     # the newest were kept
    assert feeder.status().level == WARN
    assert feeder.status().level == OK                 # nothing new dropped since


def test_pending_windows_are_bounded_by_their_events_too(stream):
    feeder = LiveFeeder(Ibec3Config(max_pending_windows=1000, buffer_max_events=100_000),
                        EVENT_PACKET, clock=FakeClock())
    for k in range(0, len(stream), 3):     # pushed in small steps: the raw buffer keeps up
        for raw in stream[k:k + 3]:
            feeder.push(raw)
        feeder.drain()
    assert feeder.counters().messages_dropped == 0
    kept = sum(len(p.window.events) for p in feeder._pending)
    assert kept <= 100_000 + max(len(p.window.events) for p in feeder._pending)
    assert feeder.counters().windows_dropped > 0


def test_the_raw_buffer_is_bounded_by_bytes_and_age(stream):
    clock = FakeClock()
    feeder = LiveFeeder(Ibec3Config(buffer_max_events=100_000, buffer_max_s=0.5),
                        EVENT_PACKET, clock=clock)
    for raw in stream:
        feeder.push(raw)
    limit = 100_000 * 4
    assert feeder.buffered_bytes <= limit
    dropped = feeder.counters().messages_dropped
    assert dropped > 0
    clock.now += 1.0
    feeder.push(stream[0])             # everything older than 0.5 s goes
    assert feeder.counters().messages_dropped == len(stream)
    assert feeder.buffered_bytes == len(stream[0])


def test_a_sensor_change_starts_over_and_is_counted(sim_recording):
    ev = sim_recording.events
    part = ev.slice(0, int(np.searchsorted(ev.t, 1.0)))
    small = packets(part)
    # The same events claimed by a larger sensor, later in time.
    later = part.rebased(part.t0_ns - 2_000_000_000)
    large = packets(later, width=640, height=480, first_seq=len(small))
    feeder = LiveFeeder(Ibec3Config(**KEEP_ALL), EVENT_PACKET, clock=FakeClock())
    for raw in small:
        feeder.push(raw)
    feeder.step()
    first = feeder.session
    for raw in large:
        feeder.push(raw)
    feeder.step()
    assert feeder.session is not first
    assert (feeder.session.width, feeder.session.height) == (640, 480)
    assert feeder.counters().sensor_changes == 1
    values = dict(feeder.status().values)
    assert int(values['events_dropped.sensor_size_changed']) > 0


def test_windows_asked_at_given_times_are_cut_from_the_kept_events(stream, sim_recording):
    # A rig's frame camera asks the event camera for windows centred on its frames: each
    # is cut once the stream has passed its end, holds exactly the recording's events of
    # its span, is processed after the grid's windows and answered by centre; one asked
    # too late for the kept events is counted as missed, and none enters the views.
    from ibec3_ros.live import WINDOW_AT_HISTORY_S
    ev = sim_recording.events
    answers = []
    feeder = LiveFeeder(Ibec3Config(**KEEP_ALL), EVENT_PACKET, clock=FakeClock(),
                        on_window_at=lambda centre, result: answers.append((centre, result)))
    t0 = ev.t0_ns
    centres = [t0 + 1_000_000_000, t0 + 1_500_000_000]
    seen = []
    for k, raw in enumerate(stream):
        feeder.push(raw)
        if k == 100:                    # 1 s into the stream: the first not cut yet
            for centre in centres:
                feeder.window_at(centre)
        if k == 280:                    # 2.8 s: 1.8 s after it, past the kept events
            feeder.window_at(t0 + 1_000_000_000 + 1)
        seen += feeder.step()
    assert WINDOW_AT_HISTORY_S < 1.8
    c = feeder.counters()
    assert c.windows_at_asked == 3 and c.windows_at_missed == 1
    assert [centre for centre, _ in answers] == centres
    half = int(Ibec3Config().window_s * 1e9 / 2)
    for centre, result in answers:
        assert result.t_ref_ns == centre
        lo, hi = np.searchsorted(ev.t, [(centre - half - t0) * 1e-9 - 0.5e-9,
                                        (centre + half - t0) * 1e-9 - 0.5e-9])
        assert result.n_events == hi - lo
    assert feeder.session.stats.windows_processed == len(seen)   # asked ones not in it
    feeder.window_at(t0 + 2_900_000_000)
    feeder.reset()
    assert feeder.step() == [] and len(answers) == 2
    # Asked beyond a stream that stopped: bounded, the oldest let go and counted.
    from ibec3_ros.live import _MAX_ASKED
    for k in range(_MAX_ASKED + 5):
        feeder.window_at(t0 + 10_000_000_000 + k)
    assert feeder.counters().windows_at_missed == 1 + 5


# Tests that push a whole stream before processing keep every window waiting.
KEEP_ALL = dict(max_pending_windows=1000)


def test_asked_windows_wait_behind_the_grid_as_long_as_the_buffer_keeps_events(
        stream, sim_recording):
    # A worker that only drains (busy with the grid's windows): asked windows wait, not
    # max_pending_windows of them but those within buffer_max_s of the newest events;
    # older ones are let go and counted, the rest answered in order once there is time.
    answers = []
    feeder = LiveFeeder(Ibec3Config(**KEEP_ALL, buffer_max_s=1.0), EVENT_PACKET,
                        clock=FakeClock(), on_window_at=lambda c, r: answers.append(c))
    first_ns = sim_recording.events.t0_ns
    centres = [first_ns + int(k * 0.1e9) + 30_000_000 for k in range(2, 28)]
    for centre in centres:
        feeder.window_at(centre)
    for raw in stream:
        feeder.push(raw)
        feeder.drain()
    newest_ns = feeder._history[-1].last_ns
    kept = [c for c in centres if c >= newest_ns - 1_000_000_000
            and c + 50_000_000 <= newest_ns]
    assert len(kept) > Ibec3Config().max_pending_windows
    feeder.step()
    c = feeder.counters()
    assert answers == kept
    assert c.windows_at_missed == len([x for x in centres if x + 50_000_000 <= newest_ns]) \
        - len(kept)


def _worked_off(feeder, on_result=None) -> list[Exception]:
    """A worker thread runs until the feeder's pending windows are done; the errors it
    reported."""
    stop = threading.Event()
    errors = []
    worker = threading.Thread(target=feeder.work, args=(stop, on_result, errors.append))
    worker.start()
    feeder.wake()
    deadline = time.monotonic() + 60
    while feeder.pending_windows and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.3)         # the last window, taken from the queue, is finished
    stop.set()
    worker.join(10)
    assert not worker.is_alive()
    return errors


def test_a_failing_window_is_counted_and_the_worker_goes_on(stream, monkeypatch):
    feeder = LiveFeeder(Ibec3Config(**KEEP_ALL), EVENT_PACKET, clock=FakeClock())
    for raw in stream[:150]:
        feeder.push(raw)
    feeder.drain()
    calls = {'n': 0}
    real = feeder.session.process

    def flaky(window, run):
        calls['n'] += 1
        if calls['n'] == 2:
            raise RuntimeError('boom')
        return real(window, run)
    monkeypatch.setattr(feeder.session, 'process', flaky)
    results = []
    errors = _worked_off(feeder, lambda r, w: results.append(r))
    assert feeder.counters().worker_errors == 1 and len(errors) == 1
    assert len(results) == calls['n'] - 1 >= 10


def _fed(feeder, stream):
    for raw in stream:
        feeder.push(raw)
    return feeder.step()


def test_worker_processes_give_the_results_of_this_process_bit_for_bit(stream):
    """A window's events out to a worker process, its result back: the same verdicts,
    velocities, corners and IWEs as the feeder's own thread gives (the warm start of each
    window is the window before's, as here)."""
    part = stream[:120]
    here = _fed(LiveFeeder(Ibec3Config(**KEEP_ALL), EVENT_PACKET, clock=FakeClock()), part)
    with WindowWorkers(1) as workers:
        there = _fed(LiveFeeder(Ibec3Config(**KEEP_ALL), EVENT_PACKET, clock=FakeClock(),
                                workers=workers), part)
    assert len(here) == len(there) >= 12
    assert sum(r.accepted for r, _ in here) >= 3
    for (a, _), (b, _) in zip(here, there):
        assert (a.index, a.reason, a.n_events) == (b.index, b.reason, b.n_events)
        if a.motion is not None:
            assert np.array_equal(a.motion.velocity_px_s, b.motion.velocity_px_s)
        if a.detection is not None:
            assert np.array_equal(a.detection.corners, b.detection.corners, equal_nan=True)
        assert np.array_equal(a.iwe, b.iwe)


def test_worker_processes_by_default_for_rigs_only():
    assert worker_count(-1, 1, 1) == 0                  # one camera alone: the node's process
    assert worker_count(-1, 1, 2) == 1                  # an event camera beside a frame camera
    assert 1 <= worker_count(-1, 3, 3) <= min(3, len(os.sched_getaffinity(0)))
    assert worker_count(0, 2, 2) == 0 and worker_count(3, 1, 1) == 3


def test_a_worker_process_that_dies_costs_its_window_only(stream):
    """The worker process killed: the window handed to it next is a counted worker
    error, new workers take the ones after, the views gathered stay."""
    with WindowWorkers(1) as workers:
        feeder = LiveFeeder(Ibec3Config(**KEEP_ALL), EVENT_PACKET, clock=FakeClock(),
                            workers=workers)
        first = _fed(feeder, stream[:60])
        views = len(feeder.session.views)
        assert len(first) >= 5
        for raw in stream[60:120]:
            feeder.push(raw)
        feeder.drain()
        [worker] = multiprocessing.active_children()
        os.kill(worker.pid, signal.SIGKILL)
        errors = _worked_off(feeder)
        assert feeder.counters().worker_errors == 1
        assert [type(e) for e in errors] == [WorkerDied] and workers.restarts == 1
        values = dict(feeder.status().values)
        assert (values['worker_processes'], values['worker_restarts']) == ('1', '1')
        assert feeder.session.stats.windows_processed >= len(first) + 5
        assert len(feeder.session.views) >= views


def test_reset_wins_over_a_window_started_before_it(stream, monkeypatch):
    """A window whose processing began before ~/reset is counted, but its view is not
    kept and its velocity is not the next window's warm start."""
    feeder = LiveFeeder(Ibec3Config(**KEEP_ALL), EVENT_PACKET, clock=FakeClock())
    for raw in stream:
        feeder.push(raw)
    feeder.drain()
    started, release = threading.Event(), threading.Event()
    real = feeder.run

    def slow(window, config, **options):
        started.set()
        release.wait(10)
        return real(window, config, **options)
    monkeypatch.setattr(feeder, 'run', slow)
    results = []
    worker = threading.Thread(target=lambda: results.append(feeder.process_next()))
    worker.start()
    assert started.wait(10)
    feeder.reset()
    release.set()
    worker.join(20)
    session = feeder.session
    assert results and results[0] is not None
    assert session.stats.windows_processed == 1
    assert session._previous_velocity is None and len(session.views) == 0
    monkeypatch.setattr(feeder, 'run', real)
    while feeder.process_next() is not None and not len(session.views):
        pass
    assert len(session.views) == 1     # windows after the reset are kept again


def test_one_calibration_at_a_time_and_nothing_written_on_failure(
        stream, tmp_path, monkeypatch):
    feeder = LiveFeeder(Ibec3Config(min_views=4, ready_views=4, **KEEP_ALL), EVENT_PACKET,
                        clock=FakeClock())
    out = tmp_path / 'cam.yaml'
    assert not feeder.calibrate(out, 'cam').success          # no events yet
    for raw in stream:
        feeder.push(raw)
    feeder.step()
    started, release = threading.Event(), threading.Event()
    real = feeder.session.calibrate

    def slow(**kwargs):
        started.set()
        release.wait(10)
        return real(**kwargs)
    monkeypatch.setattr(feeder.session, 'calibrate', slow)
    outcomes = []
    first = threading.Thread(target=lambda: outcomes.append(feeder.calibrate(out, 'cam')))
    first.start()
    assert started.wait(10)
    busy = feeder.calibrate(out, 'cam')
    assert not busy.success and 'already running' in busy.message
    release.set()
    first.join(60)
    assert outcomes[0].success, outcomes[0].message
    assert out.exists() and str(out) in outcomes[0].message


def test_dvs_messages_feed_the_same_way(sim_recording):
    from ibec3_ros.io.cdr import serialize_dvs_event_array
    ev = sim_recording.events
    t_ns = ev.t0_ns + np.round(ev.t * 1e9).astype(np.int64)
    edges = np.searchsorted(ev.t, np.arange(0, 1.0, 1 / 30))
    feeder = LiveFeeder(Ibec3Config(**KEEP_ALL), DVS_EVENT_ARRAY, clock=FakeClock())
    for a, b in zip(edges[:-1], edges[1:]):
        feeder.push(serialize_dvs_event_array(int(t_ns[b - 1]), 'c', 346, 260, ev.x[a:b],
                                              ev.y[a:b], t_ns[a:b], ev.p[a:b] > 0))
    out = feeder.step()
    assert len(out) >= 10
    assert feeder.decoder.counters.events == int(edges[-1])


def test_results_are_stamped_in_ros_time_whatever_the_stream_clock(stream, sim_recording):
    """A stream in ROS time keeps its stamps; a sensor's own clock (evt3 counts from the
    camera's start, i.e. 1970) is shifted by the offset seen at arrival."""
    import dataclasses
    ros_now = [0]
    first_event_ns = sim_recording.events.t0_ns
    in_ros_time = LiveFeeder(Ibec3Config(**KEEP_ALL), EVENT_PACKET, clock=FakeClock(),
                             ros_clock=lambda: ros_now[0])
    ros_now[0] = first_event_ns + 3 * 10**9 + 5 * 10**6    # 5 ms after the last event
    for raw in stream:
        in_ros_time.push(raw)
    in_ros_time.drain()
    assert in_ros_time.ros_time_ns(first_event_ns + 10**9) == first_event_ns + 10**9

    ev = sim_recording.events
    sensor = dataclasses.replace(ev.slice(0, int(np.searchsorted(ev.t, 1.0))), t0_ns=12345)
    feeder = LiveFeeder(Ibec3Config(**KEEP_ALL), EVENT_PACKET, clock=FakeClock(),
                        ros_clock=lambda: ros_now[0])
    boot_ns = 1_765_000_000 * 10**9        # ROS time of the sensor's t = 0
    for k, raw in enumerate(packets(sensor)):
        # Each packet arrives 2-7 ms after its last event (a transport delay).
        ros_now[0] = boot_ns + 12345 + int(0.01 * (k + 1) * 1e9) + (2 + k % 6) * 10**6
        feeder.push(raw)
        feeder.drain()
    got = feeder.ros_time_ns(12345 + 5 * 10**8)
    assert abs(got - (boot_ns + 12345 + 5 * 10**8)) < 3 * 10**6     # the smallest delay
    assert in_ros_time.ros_time_ns(0) == 0 and got > 10**18


def test_calibrates_from_min_views_whatever_the_coverage_unless_strict(stream, tmp_path):
    from conftest import check_calibration_archive
    feeders = {}
    for strict in (False, True):
        feeder = LiveFeeder(Ibec3Config(min_views=6, ready_views=40, require_full_coverage=strict,
                                        **KEEP_ALL), EVENT_PACKET, clock=FakeClock())
        for raw in stream:
            feeder.push(raw)
        feeder.step()
        feeders[strict] = feeder
        cov = feeder.session.coverage()
        assert 6 <= cov.views < 40 and not cov.ready      # the case this test is about
        assert feeder.status().ready is not strict
    out = tmp_path / 'strict' / 'cam.yaml'
    refused = feeders[True].calibrate(out, 'cam')
    assert not refused.success and 'not ready' in refused.message and not out.exists()
    out = tmp_path / 'lenient' / 'cam.yaml'
    done = feeders[False].calibrate(out, 'cam')
    assert done.success and out.exists()
    assert 'coverage incomplete' in done.message and '+-' in done.message
    # The answer and the status say what the calibration expects of its own error.
    assert 'expected ray error' in done.message
    values = dict(feeders[False].status().values)
    assert 0 < float(values['expected_ray_error_covered_px']) < 1.0
    assert float(values['expected_ray_error_valid_px']) > 0
    saved = feeders[False].save(out, 'cam')
    assert saved.success, saved.message
    summary = check_calibration_archive(out.with_name('calibrationdata.tar.gz'), out)
    assert summary['views'] == len(feeders[False].session.last_views)
    # ~/save before any ~/calibrate calibrates first; the strict feeder cannot.
    assert not feeders[True].save(tmp_path / 'strict' / 'cam.yaml', 'cam').success


def test_a_rigs_windows_wait_for_another_camera_and_the_shared_ones_are_bounded(monkeypatch):
    """A window one camera accepted waits SHARE_HORIZON_S for another camera to accept
    its instant; instants two cameras accepted are kept up to MAX_SHARED_INSTANTS."""
    from ibec3_ros import live_rig
    from ibec3_ros.core.pipeline import WindowResult
    from ibec3_ros.core.quality import Verdict
    monkeypatch.setattr(live_rig, 'MAX_SHARED_INSTANTS', 3)
    rig = live_rig.LiveRig(Ibec3Config(), ['a', 'b', 'c'], ['/a', '/b', '/c'])
    moving = object()    # any motion: only its presence matters here

    def result(index, reason=None):
        return WindowResult(index=index, t_ref_ns=index, n_events=1, motion=moving,
                            reason=reason)
    step_s = rig.config.window_s * (1 - rig.config.window_overlap)
    horizon = int(live_rig.SHARE_HORIZON_S / step_s) + 1
    rig.on_result(0, result(10))
    rig.on_result(1, result(10))
    rig.on_result(2, result(10))            # a third camera joins the shared instant
    rig.on_result(1, result(11, Verdict.blurry))   # rejected: never kept
    rig.on_result(1, result(12))
    assert rig.shared_instants() == 1 and set(rig._shared[10]) == {0, 1, 2}
    rig.on_result(0, result(12 + horizon + 1))      # camera 1's window 12 has waited too long
    rig.on_result(0, result(12))
    assert rig.shared_instants() == 1
    for index in range(100, 104):
        rig.on_result(1, result(index))
        rig.on_result(0, result(index))
    assert list(rig._shared) == [101, 102, 103] and rig.instants_forgotten == 2


def test_a_rigs_cameras_skip_the_same_instants_when_they_cannot_keep_up():
    """A camera that dropped windows since the last look: one more instant skipped by
    all of them; empty queues and a time per window that fits: one fewer, down to what
    fits."""
    from types import SimpleNamespace
    from ibec3_ros import live_rig
    from ibec3_ros.live import FeederCounters
    rig = live_rig.LiveRig(Ibec3Config(), ['a', 'b'], ['/a', '/b'])
    step_ms = 1e3 * rig.config.window_s * (1 - rig.config.window_overlap)

    def feeder(process_ms):
        counts = FeederCounters()
        return SimpleNamespace(pending_windows=0, process_ms_median=process_ms,
                               counts=counts, counters=lambda: FeederCounters(**vars(counts)))
    slow, fast = feeder(2.5 * step_ms), feeder(0.5 * step_ms)
    rig.feeders = [slow, fast]
    rig._update_decimation()                # the first look: nothing dropped before it
    for _ in range(5):
        slow.counts.windows_dropped += 2
        rig._update_decimation()
    assert rig.decimation == 6
    assert [i for i in range(13) if rig._keep_window(i)] == [0, 6, 12]
    slow.pending_windows = 1                # a window waiting: not lowered yet
    rig._update_decimation()
    assert rig.decimation == 6
    slow.pending_windows = 0
    for _ in range(10):
        rig._update_decimation()
    assert rig.decimation == int(np.ceil(live_rig.DECIMATION_MARGIN * 2.5))   # what fits
    slow.process_ms_median = 0.5 * step_ms
    for _ in range(10):
        rig._update_decimation()
    assert rig.decimation == 1
