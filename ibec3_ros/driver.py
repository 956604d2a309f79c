"""Event batches to windows to a calibration session: the one driver of every input.

The live node (:mod:`ibec3_ros.live`), bags and other recordings (:mod:`ibec3_ros.offline`)
all turn a camera's event batches into windows and windows into views the same way,
here. A :class:`CalibrationSession` belongs to one sensor: a batch of another size comes
from another camera (a driver restarted with another sensor, two cameras on one topic).
The one rule: the driver keeps the sessions it has, one per sensor size, counts the
change and goes on with a session for the new size; windows of the old size that were
still waiting are not processed. Who calibrates says what several sizes mean: the live
node calibrates the current camera; an offline run refuses (one camera per
calibration), naming the sizes (:meth:`SessionDriver.one_camera`).
"""

from __future__ import annotations

import logging
from typing import Callable

from .config import Ibec3Config
from .core.events import EventBatch, EventWindow, WindowCutter
from .core.pipeline import CalibrationSession, WindowResult, process_window
from .errors import RecordingError

__all__ = ['SessionDriver']

log = logging.getLogger(__name__)


class SessionDriver:
    """One camera's event batches, cut into windows and processed by its session.

    Parameters
    ----------
    config : Ibec3Config
    keep_results : bool
        Sessions keep a light copy of every window's result (for another process's
        session to :meth:`~CalibrationSession.record`, or ``--verbose``).
    origin_ns : int, optional
        A window start of the stream (:class:`~ibec3_ros.core.events.WindowCutter`), for
        a driver that starts within it.
    """

    def __init__(self, config: Ibec3Config, *, keep_results: bool = False,
                 origin_ns: int | None = None) -> None:
        self.config = config
        self.keep_results = keep_results
        self.cutter = WindowCutter(config.window_s, config.window_overlap, origin_ns=origin_ns)
        self.sessions: dict[tuple[int, int], CalibrationSession] = {}
        self.session: CalibrationSession | None = None
        self.size_changes = 0

    def push(self, batch: EventBatch) -> list[EventWindow]:
        """Cut a batch into the windows it completes (of the current session's sensor)."""
        size = (batch.width, batch.height)
        if self.session is None or size != (self.session.width, self.session.height):
            if self.session is not None:
                self.size_changes += 1
                log.warning('the sensor size changed from %dx%d to %dx%d: another camera; '
                            'going on with a session of its own', *self.session_size, *size)
            self.session = self.sessions.get(size)
            if self.session is None:
                self.session = CalibrationSession(self.config, *size,
                                                  keep_results=self.keep_results)
                self.sessions[size] = self.session
        return self.cutter.push(batch)

    @property
    def session_size(self) -> tuple[int, int] | None:
        return None if self.session is None else (self.session.width, self.session.height)

    def process(self, window: EventWindow, run: Callable[..., WindowResult] = process_window
                ) -> WindowResult | None:
        """Process a window in the current session (``run`` as
        :meth:`CalibrationSession.process`'s); None for a window of another sensor (cut
        before the size changed)."""
        session = self.session
        if session is None or (window.events.width, window.events.height) != (
                session.width, session.height):
            return None
        return session.process(window, run)

    def feed(self, batch: EventBatch) -> list[WindowResult]:
        """Cut a batch and process the windows it completes, in order."""
        return [r for r in map(self.process, self.push(batch)) if r is not None]

    def one_camera(self, name: str) -> CalibrationSession | None:
        """The one session of a recording, or None if no events came.

        Raises
        ------
        RecordingError
            The sensor size changed within ``name``: one camera per calibration.
        """
        if len(self.sessions) > 1:
            sizes = ', '.join(f'{w}x{h}' for w, h in self.sessions)
            raise RecordingError(f'the sensor size changes within {name} ({sizes}): one '
                                 'camera per calibration (split the recording, or set '
                                 'sensor_width and sensor_height)')
        return self.session

    def reconfigure(self, config: Ibec3Config) -> None:
        """Apply run-time thresholds to every session (window length and overlap are read
        at start-up)."""
        self.config = config
        for session in self.sessions.values():
            session.reconfigure(config)

    def reset(self) -> None:
        """Forget every session's views (the current session stays, empty)."""
        for session in self.sessions.values():
            session.reset()
