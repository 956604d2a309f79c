"""The one driver of every input (batches -> windows -> session) and the worker pool."""

import os

import numpy as np
import pytest

from ibec3_ros.config import Ibec3Config
from ibec3_ros.core.events import EventBatch
from ibec3_ros.driver import SessionDriver
from ibec3_ros.errors import RecordingError


def _batch(width, height, t0_s, seconds=0.5, n=20000, seed=0):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0, seconds, n))
    return EventBatch(rng.integers(0, width, n).astype(np.uint16),
                      rng.integers(0, height, n).astype(np.uint16), t,
                      rng.choice(np.array([-1, 1], np.int8), n), int(t0_s * 1e9), width, height)


def test_another_sensor_size_is_another_camera():
    driver = SessionDriver(Ibec3Config())
    first = driver.feed(_batch(346, 260, 0.0))
    assert first and driver.session_size == (346, 260)
    assert driver.one_camera('rec') is driver.session
    driver.feed(_batch(640, 480, 0.5))
    assert driver.size_changes == 1 and driver.session_size == (640, 480)
    assert set(driver.sessions) == {(346, 260), (640, 480)}
    old = driver.sessions[(346, 260)]
    assert old.stats.windows_processed == len(first)          # kept, not started over
    with pytest.raises(RecordingError, match=r'346x260, 640x480.*one camera'):
        driver.one_camera('rec')
    driver.feed(_batch(346, 260, 1.0))                         # back to the first camera
    assert driver.session is old and driver.size_changes == 2


def test_a_window_cut_for_another_sensor_is_not_processed():
    driver = SessionDriver(Ibec3Config())
    windows = driver.push(_batch(346, 260, 0.0))
    driver.push(_batch(640, 480, 0.5))
    assert windows and driver.process(windows[0]) is None


def _dies(item):
    if item == 1:
        os._exit(3)
    return item


def test_a_worker_that_dies_fails_the_run_instead_of_hanging():
    from ibec3_ros.offline import WorkerPool
    with WorkerPool(2) as pool:
        assert pool.parallel
        assert pool.map(abs, [-1, -2, 3]) == [1, 2, 3]
        with pytest.raises(RecordingError, match='worker process died'):
            pool.map(_dies, [0, 1, 2])
    with WorkerPool(1) as single:
        assert not single.parallel and single.map(abs, [-4]) == [4]


def test_two_workers_make_the_windows_of_one_pass(sim_bags):
    """A bag split between two workers (each from a lead-in before its share) gives the
    windows, verdicts, velocities and views of one pass over it: the same calibration."""
    from ibec3_ros.offline import WorkerPool, process_bag
    cfg = Ibec3Config()
    runs = {}
    for jobs in (1, 2):
        with WorkerPool(jobs) as pool:
            runs[jobs] = process_bag(sim_bags['packet'], cfg, pool=pool, keep_results=True)
    one, two = ({r.index: r for r in runs[j].session.take_results()} for j in (1, 2))
    assert one.keys() == two.keys() and len(one) > 50
    for index, a in one.items():
        b = two[index]
        assert (a.reason, a.n_events, a.t_ref_ns) == (b.reason, b.n_events, b.t_ref_ns)
        if a.motion is not None:
            np.testing.assert_array_equal(a.motion.velocity_px_s, b.motion.velocity_px_s)
    views = [[v.corners for v in runs[j].session.views.views] for j in (1, 2)]
    assert len(views[0]) == len(views[1]) >= 10
    for a, b in zip(*views):
        np.testing.assert_array_equal(a, b)
    counted = [runs[j].decoder.counters for j in (1, 2)]
    assert counted[0].messages == counted[1].messages           # each message counted once
    assert counted[0].events == counted[1].events
