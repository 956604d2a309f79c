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
