"""Calibrating from a recorded bag: the same session as the node, fed from rosbags."""

from __future__ import annotations

from dataclasses import dataclass
import logging
from pathlib import Path
import time
from typing import Callable

from .config import Ibec3Config
from .core.calibration import CalibrationResult
from .core.events import WindowCutter
from .core.pipeline import CalibrationSession
from .errors import BagError, CalibrationError
from .io.bag import find_event_topic, iter_event_batches, open_bag
from .io.decode import EventStreamDecoder

__all__ = ['OfflineRun', 'process_bag', 'calibrate_bag']

log = logging.getLogger(__name__)


@dataclass
class OfflineRun:
    """A bag processed window by window.

    Attributes
    ----------
    session : CalibrationSession or None
        Views and counters (None if the bag had no decodable events).
    decoder : EventStreamDecoder
    topic : str
    msgtype : str
    seconds : float
        Wall time spent.
    result : CalibrationResult or None
        Set by :func:`calibrate_bag`.
    read_error : str or None
        Why reading stopped early (a corrupt bag); what was read before is used.
    """

    session: CalibrationSession | None
    decoder: EventStreamDecoder
    topic: str
    msgtype: str
    seconds: float
    result: CalibrationResult | None = None
    read_error: str | None = None


def process_bag(path: str | Path, config: Ibec3Config, *, topic: str | None = None,
                progress: Callable[[int, int, CalibrationSession | None], None] | None = None
                ) -> OfflineRun:
    """Run every window of a bag's event topic through the pipeline.

    Parameters
    ----------
    path : path
        Bag folder, .db3 or .mcap.
    config : Ibec3Config
    topic : str, optional
        Event topic; found automatically when the bag has exactly one.
    progress : callable, optional
        Called with (messages done, messages total, session) after each message.

    Raises
    ------
    BagError
        Unreadable bag, or no usable event topic.
    """
    start = time.perf_counter()
    reader = open_bag(path)
    try:
        info = find_event_topic(reader, topic)
        decoder = EventStreamDecoder(info.msgtype, width=config.sensor_width,
                                     height=config.sensor_height)
        cutter = WindowCutter(config.window_s, config.window_overlap)
        session: CalibrationSession | None = None
        read_error = None
        try:
            for batch in iter_event_batches(reader, info, decoder=decoder):
                if session is None:
                    session = CalibrationSession(config, batch.width, batch.height)
                elif (batch.width, batch.height) != (session.width, session.height):
                    raise BagError(
                        f'the sensor size of {info.name} changes from {session.width}x'
                        f'{session.height} to {batch.width}x{batch.height} after '
                        f'{decoder.counters.messages} messages: one camera per calibration '
                        '(split the bag, or set sensor_width and sensor_height)')
                for window in cutter.push(batch):
                    session.process(window)
                if progress is not None:
                    progress(decoder.counters.messages, info.count, session)
        except BagError as err:
            if session is None or 'corrupt' not in str(err):
                raise
            read_error = str(err)
            log.warning('%s; calibrating from what was read before', err)
    finally:
        reader.close()
    if session is None:
        c = decoder.counters
        raise BagError(f'{info.name} in {path} holds no decodable events '
                       f'({c.messages} messages: {c.bad_messages} bad, '
                       f'{c.unknown_encoding} of unknown encoding, '
                       f'{sum(c.dropped_events.values())} events dropped)')
    return OfflineRun(session, decoder, info.name, info.msgtype, time.perf_counter() - start,
                      read_error=read_error)


def calibrate_bag(path: str | Path, config: Ibec3Config, *, topic: str | None = None,
                  progress: Callable[[int, int, CalibrationSession | None], None] | None = None
                  ) -> OfflineRun:
    """Process a bag and calibrate from its views.

    A recording is what it is, so calibration runs once there are ``min_views`` views
    even if the coverage bars are not full (the caller can warn about it).

    Raises
    ------
    BagError, CalibrationError
    """
    run = process_bag(path, config, topic=topic, progress=progress)
    session = run.session
    start = time.perf_counter()
    if len(session.views) < config.min_views:
        cov = session.coverage()
        raise CalibrationError(f'only {len(session.views)} views from '
                               f'{session.stats.windows_processed} windows: {cov.missing}')
    run.result = session.calibrate(require_ready=False)
    run.seconds += time.perf_counter() - start
    return run
