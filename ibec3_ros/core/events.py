"""Event batches and their time windows (stage 1 of IBEC3).

An :class:`EventBatch` holds events as four parallel numpy arrays. Timestamps are
seconds (float64) relative to an integer base time in nanoseconds, so a batch keeps
sub-nanosecond resolution however long the recording is (float32 seconds would lose
microseconds after a few minutes).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator

import numpy as np

from ..errors import ArgumentError, EventDataError
from .kernels import kernels

__all__ = ['EventBatch', 'EventWindow', 'WindowCutter', 'iter_windows', 'concatenate',
           'window_between',
           'Bursts', 'find_bursts', 'leading_events']


@dataclass(frozen=True)
class EventBatch:
    """Events of one sensor, sorted by time.

    Attributes
    ----------
    x, y : (N,) uint16 ndarray
        Pixel column and row.
    t : (N,) float64 ndarray
        Time in seconds relative to ``t0_ns``; non-decreasing.
    p : (N,) int8 ndarray
        Polarity, +1 (ON, brighter) or -1 (OFF, darker).
    t0_ns : int
        Base time in nanoseconds (ROS time or sensor time) that ``t`` is relative to.
    width, height : int
        Sensor size in pixels.
    """

    x: np.ndarray
    y: np.ndarray
    t: np.ndarray
    p: np.ndarray
    t0_ns: int
    width: int
    height: int

    @classmethod
    def from_arrays(
        cls,
        x: np.ndarray,
        y: np.ndarray,
        t_ns: np.ndarray,
        polarity: np.ndarray,
        *,
        width: int,
        height: int,
        t0_ns: int | None = None,
        check: bool = True,
    ) -> 'EventBatch':
        """Build a batch from raw arrays with absolute integer-nanosecond times.

        Parameters
        ----------
        x, y : (N,) array_like of int
            Pixel coordinates.
        t_ns : (N,) array_like of int
            Absolute times in nanoseconds.
        polarity : (N,) array_like of bool or int
            ON (true, 1, +1) or OFF (false, 0, -1).
        width, height : int
            Sensor size in pixels.
        t0_ns : int, optional
            Base time; defaults to the first event's time.
        check : bool
            Validate coordinates and time order (raises :class:`EventDataError`).
        """
        t_ns = np.asarray(t_ns, dtype=np.int64)
        x = np.asarray(x)
        y = np.asarray(y)
        polarity = np.asarray(polarity)
        n = t_ns.shape[0]
        if not (x.shape == y.shape == polarity.shape == (n,)):
            raise EventDataError(
                f'x, y, t and polarity must be 1-D arrays of one length, got shapes '
                f'{x.shape}, {y.shape}, {t_ns.shape}, {polarity.shape}')
        if width <= 0 or height <= 0:
            raise EventDataError(f'sensor size must be positive, got {width}x{height}')
        if t0_ns is None:
            t0_ns = int(t_ns[0]) if n else 0
        if polarity.dtype == np.bool_:  # the decoders' output: 0/1 -> -1/+1 in two passes
            p = polarity.view(np.int8) * np.int8(2) - np.int8(1)
        else:
            p = np.where(polarity > 0, 1, -1).astype(np.int8)
        batch = cls(
            x=x.astype(np.uint16, copy=False),
            y=y.astype(np.uint16, copy=False),
            t=(t_ns - np.int64(t0_ns)).astype(np.float64) * 1e-9,
            p=p,
            t0_ns=int(t0_ns),
            width=int(width),
            height=int(height),
        )
        if check:
            batch.validate()
        return batch

    @classmethod
    def empty(cls, width: int, height: int, t0_ns: int = 0) -> 'EventBatch':
        """Return a batch without events."""
        return cls(
            x=np.zeros(0, np.uint16), y=np.zeros(0, np.uint16), t=np.zeros(0, np.float64),
            p=np.zeros(0, np.int8), t0_ns=int(t0_ns), width=int(width), height=int(height))

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def first_ns(self) -> int:
        """Time of the first event, integer nanoseconds (the batch must not be empty)."""
        return self.t0_ns + int(round(float(self.t[0]) * 1e9))

    @property
    def last_ns(self) -> int:
        """Time of the last event, integer nanoseconds (the batch must not be empty)."""
        return self.t0_ns + int(round(float(self.t[-1]) * 1e9))

    @property
    def duration_s(self) -> float:
        """Time from the first to the last event in seconds (0 for fewer than 2 events)."""
        return float(self.t[-1] - self.t[0]) if len(self) > 1 else 0.0

    def validate(self) -> None:
        """Raise :class:`EventDataError` for out-of-sensor pixels or decreasing time."""
        if len(self) == 0:
            return
        if int(self.x.max()) >= self.width or int(self.y.max()) >= self.height:
            raise EventDataError(
                f'events outside the {self.width}x{self.height} sensor '
                f'(max x {int(self.x.max())}, max y {int(self.y.max())})')
        if np.any(np.diff(self.t) < 0):
            raise EventDataError('event timestamps decrease; sort the events or split the stream')
        if not np.all(np.isfinite(self.t)):
            raise EventDataError('event timestamps are not finite')

    def slice(self, start: int, stop: int) -> 'EventBatch':
        """Return events ``start:stop`` as a batch sharing memory with this one."""
        return EventBatch(self.x[start:stop], self.y[start:stop], self.t[start:stop],
                          self.p[start:stop], self.t0_ns, self.width, self.height)

    def select(self, mask: np.ndarray | slice) -> 'EventBatch':
        """Return the events where ``mask`` (an (N,) bool array) is true, or those of a
        slice, as a new batch."""
        if isinstance(mask, np.ndarray) and mask.dtype == bool:
            if mask.shape != self.t.shape:
                raise IndexError(f'a mask of shape {mask.shape} for {len(self)} events')
            # Indexing by a mask branches on every element; finding the indices once and
            # gathering each column by them is 5x faster on a random mask (1 M events).
            mask = np.flatnonzero(mask)
        return EventBatch(self.x[mask], self.y[mask], self.t[mask], self.p[mask], self.t0_ns,
                          self.width, self.height)

    def rebased(self, t0_ns: int) -> 'EventBatch':
        """Return the same events with times relative to another base ``t0_ns``."""
        shift_s = (self.t0_ns - int(t0_ns)) * 1e-9
        return EventBatch(self.x, self.y, self.t + shift_s, self.p, int(t0_ns),
                          self.width, self.height)


@dataclass(frozen=True)
class EventWindow:
    """The events of one time window.

    Attributes
    ----------
    index : int
        Running number of the window in its stream.
    t_start, t_end : float
        Window bounds in seconds relative to ``events.t0_ns``.
    events : EventBatch
        Events with ``t_start <= t < t_end``.
    """

    index: int
    t_start: float
    t_end: float
    events: EventBatch

    @property
    def t_ref(self) -> float:
        """Reference time of the window (its middle), seconds relative to ``events.t0_ns``."""
        return 0.5 * (self.t_start + self.t_end)

    @property
    def t_ref_ns(self) -> int:
        """Reference time of the window as absolute integer nanoseconds."""
        return self.events.t0_ns + int(round(self.t_ref * 1e9))


def iter_windows(
    batch: EventBatch,
    *,
    window_s: float,
    overlap: float = 0.0,
    start_s: float | None = None,
    first_index: int = 0,
    max_gap_s: float = 1.0,
) -> Iterator[EventWindow]:
    """Cut a batch into fixed windows, optionally overlapping (sliding windows).

    Parameters
    ----------
    batch : EventBatch
        Time-sorted events.
    window_s : float
        Window duration in seconds (> 0).
    overlap : float
        Fraction of a window shared with the next one, in [0, 1). 0.5 starts a new
        window every half window.
    start_s : float, optional
        Start of the first window (seconds relative to ``batch.t0_ns``); defaults to
        the first event's time.
    first_index : int
        Index given to the first window.
    max_gap_s : float
        A gap between events longer than this (and than a window) ends the windows
        before it; the next ones go on at the grid's last start before the event after
        it, with the index they have there (:class:`WindowCutter`'s rule).

    Yields
    ------
    EventWindow
        Every window that ends at or before the last event; the last partial window is
        not yielded (a live stream completes it later).
    """
    if window_s <= 0:
        raise ArgumentError(f'window_s must be positive, got {window_s}')
    if not 0.0 <= overlap < 1.0:
        raise ArgumentError(f'overlap must be in [0, 1), got {overlap}')
    if len(batch) == 0:
        return
    # Bounds in integer nanoseconds, so that an event on a boundary falls in the same
    # window here and in WindowCutter, whatever the float rounding.
    window_ns = int(round(window_s * 1e9))
    step_ns = max(1, int(round(window_s * (1.0 - overlap) * 1e9)))
    gap_ns = int(round(max_gap_s * 1e9))
    t_ns = _relative_ns(batch.t)
    first = int(t_ns[0]) if start_s is None else int(round(start_s * 1e9))
    # Gaps longer than max_gap_s (the clock jumped) start the windows over after them, as
    # WindowCutter does: a stray time stamp never makes billions of empty windows.
    breaks = np.flatnonzero(np.diff(t_ns) > max(gap_ns, window_ns))
    for seg_lo, seg_hi in zip(np.r_[0, breaks + 1], np.r_[breaks + 1, len(t_ns)]):
        skipped = 0 if seg_lo == 0 else (int(t_ns[seg_lo]) - first) // step_ns
        seg_first = first + skipped * step_ns
        # Before a gap, every window with an event in it (time went past them); at the
        # end, those that end by the last event (a live stream completes the rest).
        reach = 0 if seg_hi == len(t_ns) else window_ns - 1
        n_windows = (int(t_ns[seg_hi - 1]) - seg_first - window_ns + reach) // step_ns + 1
        if n_windows <= 0:
            continue
        starts = seg_first + step_ns * np.arange(n_windows, dtype=np.int64)
        lo = np.searchsorted(t_ns, starts, side='left')
        hi = np.searchsorted(t_ns, starts + window_ns, side='left')
        for k in range(n_windows):
            yield EventWindow(first_index + skipped + k, starts[k] * 1e-9,
                              (starts[k] + window_ns) * 1e-9,
                              batch.slice(int(lo[k]), int(hi[k])))


def _relative_ns(t: np.ndarray) -> np.ndarray:
    """Relative times in seconds back to integer nanoseconds (exact below 52 days)."""
    return np.round(t * 1e9).astype(np.int64)


# A burst's events come closer together than this many times a window's typical
# spacing of one pixel's events of one polarity (measured, simulated DAVIS346: a median
# of 1.2 ms in a lit room, 6 ms at 15 % of the light, where 20 ms gaps kept 20 views
# of one recording, 5 ms gaps 2 and 60 ms gaps 10).
BURST_SPACING_FACTOR = 3.0


@dataclass(frozen=True)
class Bursts:
    """A batch's events grouped into bursts: a pixel's events of one polarity that follow
    the previous one by the burst gap or less (see :func:`find_bursts`).

    Attributes
    ----------
    leading : (N,) bool ndarray
        True for the first event of each burst, in the batch's order.
    gap_s : float
        The burst gap used, seconds.
    duration_s : float
        Median duration (first to last event) of the bursts of two or more events,
        seconds; 0 when there are none.
    """

    leading: np.ndarray
    gap_s: float
    duration_s: float


def _median_in_place(values: np.ndarray) -> float:
    """``np.median`` of finite values (N,) float64, N > 0, to the last bit, reordering
    ``values``. numpy partitions an even count around both middle positions at once,
    which costs four times a single one (a 1280x720 window's 700 k burst spacings: 6.6
    against 1.5 ms); the lower middle value is the largest below the upper one."""
    n = values.size
    k = n // 2
    values.partition(k)
    upper = float(values[k])
    if n % 2:
        return upper
    return (float(values[:k].max()) + upper) / 2.0


def find_bursts(batch: EventBatch, gap_s: float) -> Bursts:
    """Group each pixel's events of one polarity into bursts.

    An edge passing a pixel fires several events of one polarity. An ideal pixel fires
    them while the edge crosses it (under a pixel's travel); a photoreceptor that lags
    (dark pixels, dim light) spreads them over milliseconds, which the warp turns into a
    smear behind the edge, and the first of them lags least. The burst gap is
    ``gap_s``, or :data:`BURST_SPACING_FACTOR` times the median time between a pixel's
    consecutive events of one polarity in the batch if that is longer (the dimmer the
    light, the slower the photoreceptor and the sparser its bursts).

    Parameters
    ----------
    batch : EventBatch
        Time-sorted events.
    gap_s : float
        Smallest burst gap: the largest time between two events of one burst, seconds.

    Returns
    -------
    Bursts
    """
    compiled = kernels()
    if compiled is not None and len(batch):
        columns = (np.ascontiguousarray(batch.x, np.uint16),
                   np.ascontiguousarray(batch.y, np.uint16),
                   np.ascontiguousarray(batch.p, np.int8),
                   np.ascontiguousarray(batch.t, np.float64), batch.width, batch.height)
        previous, spacings = compiled.burst_links(*columns)
        if spacings.size:
            gap_s = max(gap_s, BURST_SPACING_FACTOR * _median_in_place(spacings))
        leading, durations = compiled.burst_leading(previous, columns[3], float(gap_s))
        duration = _median_in_place(durations) if durations.size else 0.0
        return Bursts(leading, float(gap_s), duration)
    key = (batch.y.astype(np.int64) * batch.width + batch.x) * 2 + (batch.p > 0)
    # Time order within a pixel: events are time-sorted, so their index breaks the ties
    # (a unique key's quicksort is three times a stable sort's speed).
    order = np.argsort(key * max(1, key.size) + np.arange(key.size))
    k, t = key[order], batch.t[order]
    same_pixel = k[1:] == k[:-1]
    spacing = t[1:] - t[:-1]
    if same_pixel.any():
        gap_s = max(gap_s, BURST_SPACING_FACTOR * _median_in_place(spacing[same_pixel]))
    first = np.ones(k.size, bool)
    first[1:] = ~same_pixel | (spacing > gap_s)
    starts = np.flatnonzero(first)
    ends = np.append(starts[1:], k.size) - 1
    several = ends > starts
    duration = (_median_in_place(t[ends[several]] - t[starts[several]]) if several.any()
                else 0.0)
    leading = np.empty(k.size, bool)
    leading[order] = first
    return Bursts(leading, float(gap_s), duration)


def leading_events(batch: EventBatch, gap_s: float) -> EventBatch:
    """The first event of each burst (:func:`find_bursts`), in time order."""
    return batch.select(find_bursts(batch, gap_s).leading)


def concatenate(batches: list[EventBatch]) -> EventBatch:
    """Join time-ordered batches of one sensor into one batch (times rebased to the first)."""
    if not batches:
        raise EventDataError('nothing to concatenate')
    first = batches[0]
    for other in batches[1:]:
        if (other.width, other.height) != (first.width, first.height):
            raise EventDataError('cannot join batches of different sensor sizes')
    t0 = first.t0_ns
    return EventBatch(
        x=np.concatenate([b.x for b in batches]),
        y=np.concatenate([b.y for b in batches]),
        t=np.concatenate([b.t + (b.t0_ns - t0) * 1e-9 for b in batches]),
        p=np.concatenate([b.p for b in batches]),
        t0_ns=t0, width=first.width, height=first.height)


def window_between(batches: list[EventBatch], start_ns: int, stop_ns: int, index: int
                   ) -> EventWindow | None:
    """The events of time-ordered ``batches`` with ``start_ns <= t < stop_ns`` as a
    window of their own: times from ``start_ns``, a copy (it keeps none of the batches
    alive, which may hold seconds of events); None when there are none."""
    parts = []
    for b in batches:
        start, stop = np.searchsorted(b.t, [(start_ns - b.t0_ns) * 1e-9 - 0.5e-9,
                                            (stop_ns - b.t0_ns) * 1e-9 - 0.5e-9])
        if stop > start:
            parts.append(b.slice(int(start), int(stop)).rebased(start_ns))
    if not parts:
        return None
    return EventWindow(index, 0.0, (stop_ns - start_ns) * 1e-9, concatenate(parts))


class WindowCutter:
    """Cut a live stream of event batches into (sliding) windows.

    Batches arrive in time order; each :meth:`push` returns the windows that became
    complete. Events are appended once to a growing buffer and every window is a view of
    it (no copy per window; a window keeps its part of the buffer alive). Bad timing is
    handled, never fatal:

    - events out of order inside a batch, or up to ``backwards_tolerance_s`` before the
      end of the previous one, are sorted into place (counted in ``unsorted_batches``);
      so that they land in their window, a window is cut only once the stream has gone
      ``backwards_tolerance_s`` past its end;
    - a batch that starts further back (the driver restarted, or a bag looped) resets the
      cutter (counted in ``time_resets``);
    - a gap longer than ``max_gap_s`` skips the empty windows it would make (counted in
      ``time_jumps``).

    Windows start on a grid, ``origin_ns + k * step`` with index ``k``; the origin is
    the first event's time unless given. Cutters that start anywhere in one stream with
    its origin cut the same windows, with the same indices, from where they began (the
    offline workers' time ranges of one bag). After a gap the windows go on at the grid's
    last start before the next event.

    Parameters
    ----------
    window_s : float
        Window duration, seconds.
    overlap : float
        Fraction of a window shared with the next one, in [0, 1).
    max_gap_s : float
        Gaps longer than this restart the windows at the next event.
    backwards_tolerance_s : float
        Jitter tolerated between batches before time counts as going backwards.
    origin_ns : int, optional
        A window start of the stream (ns, the stream's clock), e.g. its first event's
        time. A reset (time going back, another sensor) starts a grid of its own.
    """

    def __init__(self, window_s: float, overlap: float = 0.0, *, max_gap_s: float = 1.0,
                 backwards_tolerance_s: float = 1e-3, origin_ns: int | None = None) -> None:
        if window_s <= 0 or not 0.0 <= overlap < 1.0:
            raise ArgumentError('window_s must be positive and overlap in [0, 1)')
        self.window_ns = int(round(window_s * 1e9))
        self.step_ns = max(1, int(round(window_s * (1.0 - overlap) * 1e9)))
        self.max_gap_ns = int(max_gap_s * 1e9)
        self.tolerance_ns = int(backwards_tolerance_s * 1e9)
        self.origin_ns = origin_ns
        self.next_index = 0
        self._index_base = 0
        self.unsorted_batches = 0
        self.time_resets = 0
        self.time_jumps = 0
        self._buffer: EventBatch | None = None   # capacity-sized arrays, t from _t0_ns
        self._t0_ns: int | None = None
        self._first = 0                          # buffer rows before this are done with
        self._n = 0                              # rows filled
        self._start_ns: int | None = None
        self._last_ns: int | None = None

    def reset(self) -> None:
        """Forget pending events; the next batch starts new windows."""
        self._buffer = None
        self._t0_ns: int | None = None
        self.origin_ns = None       # another stream (or the same one over again)
        self._first = self._n = 0
        self._start_ns = None
        self._last_ns = None

    @property
    def pending_events(self) -> int:
        return self._n - self._first

    def _seconds(self, t_ns: int) -> float:
        """``t_ns`` in the buffer's seconds, half a nanosecond early: an event exactly on
        a bound is after it whatever the float rounding of the buffer's time base (which
        depends on where a cutter started), as in :func:`iter_windows`' integer bounds."""
        return (t_ns - self._buffer.t0_ns) * 1e-9 - 0.5e-9

    def _start_at(self, t_ns: int) -> None:
        """The next window is the grid's last start at or before event time ``t_ns``."""
        if self.origin_ns is None or t_ns < self.origin_ns:
            # A grid of its own; its indices go on from the last window's.
            self.origin_ns, self._index_base = t_ns, self.next_index
        k = (t_ns - self.origin_ns) // self.step_ns
        self._start_ns = self.origin_ns + k * self.step_ns
        self.next_index = self._index_base + int(k)

    def _append(self, batch: EventBatch) -> None:
        """Copy a batch into the buffer (a new, larger one when it is full)."""
        n = len(batch)
        buf = self._buffer
        if buf is not None and (batch.width, batch.height) != (buf.width, buf.height):
            self.reset()
            buf = None
        if buf is None or self._n + n > len(buf):
            live = self.pending_events
            capacity = max(2 * (live + n), 1 << 16)
            if self._t0_ns is None:
                # One time base from the stream's start on (float64 seconds keep whole
                # nanoseconds for 52 days): the same events get the same times wherever
                # the cutter started and however its buffer grew.
                self._t0_ns = (self.origin_ns if self.origin_ns is not None else
                               batch.first_ns)
            t0 = self._t0_ns
            new = EventBatch(np.empty(capacity, np.uint16), np.empty(capacity, np.uint16),
                             np.empty(capacity, np.float64), np.empty(capacity, np.int8),
                             t0, batch.width, batch.height)
            if live:
                lo, hi = self._first, self._n
                new.x[:live], new.y[:live], new.p[:live] = buf.x[lo:hi], buf.y[lo:hi], \
                    buf.p[lo:hi]
                new.t[:live] = buf.t[lo:hi]
            self._buffer, self._first, self._n = new, 0, live
            buf = new
        lo, hi = self._n, self._n + n
        buf.x[lo:hi], buf.y[lo:hi], buf.p[lo:hi] = batch.x, batch.y, batch.p
        # Through whole nanoseconds: a time gets one float whichever base its batch had
        # (a decoder started mid-stream picks its own).
        t_ns = _relative_ns(batch.t)
        t_ns += batch.t0_ns - buf.t0_ns
        np.multiply(t_ns, 1e-9, out=buf.t[lo:hi])
        if n and lo > self._first and buf.t[lo] < buf.t[lo - 1]:
            # Late events (within the tolerance): sort the overlap into place.
            at = self._first + int(np.searchsorted(buf.t[self._first:lo], buf.t[lo],
                                                   side='right'))
            order = np.argsort(buf.t[at:hi], kind='stable') + at
            for name in ('x', 'y', 't', 'p'):
                column = getattr(buf, name)
                column[at:hi] = column[order]
            self.unsorted_batches += 1
        self._n = hi

    def push(self, batch: EventBatch) -> list[EventWindow]:
        """Add a batch; return the windows it completed."""
        if len(batch) == 0:
            return []
        if np.any(np.diff(batch.t) < 0):
            order = np.argsort(batch.t, kind='stable')
            batch = EventBatch(batch.x[order], batch.y[order], batch.t[order], batch.p[order],
                               batch.t0_ns, batch.width, batch.height)
            self.unsorted_batches += 1
        first_ns, last_ns = batch.first_ns, batch.last_ns
        if self._last_ns is not None and first_ns < self._last_ns - self.tolerance_ns:
            self.time_resets += 1
            self.reset()
        if self._start_ns is None:
            self._start_at(first_ns)
        self._append(batch)
        if self._start_ns is None:      # the size changed: _append started over
            self._start_at(first_ns)
        self._last_ns = max(last_ns, self._last_ns or last_ns)
        windows: list[EventWindow] = []
        buf = self._buffer
        ready_ns = self._last_ns - self.tolerance_ns
        while self._start_ns + self.window_ns <= ready_ns:
            lo_s = (self._start_ns - buf.t0_ns) * 1e-9
            hi_s = (self._start_ns + self.window_ns - buf.t0_ns) * 1e-9
            t = buf.t[self._first:self._n]
            bounds = [self._seconds(self._start_ns),
                      self._seconds(self._start_ns + self.window_ns)]
            lo, hi = (self._first + int(k) for k in np.searchsorted(t, bounds))
            if lo == hi and hi < self._n:
                # A gap inside the batch (the clock jumped): skip its empty windows.
                next_ns = buf.t0_ns + int(round(float(buf.t[hi]) * 1e9))
                if next_ns - (self._start_ns + self.window_ns) > self.max_gap_ns:
                    self.time_jumps += 1
                    self._start_at(next_ns)
                    self._first = hi
                    continue
            windows.append(EventWindow(self.next_index, lo_s, hi_s, buf.slice(lo, hi)))
            self.next_index += 1
            self._start_ns += self.step_ns
            self._first = lo
        self._first += int(np.searchsorted(buf.t[self._first:self._n],
                                           self._seconds(self._start_ns)))
        return windows

    def drop_before(self, t_ns: int) -> int:
        """Drop pending events older than ``t_ns`` (bounded memory); return how many."""
        buf = self._buffer
        if buf is None or not self.pending_events:
            return 0
        cut = int(np.searchsorted(buf.t[self._first:self._n], self._seconds(t_ns)))
        self._first += cut
        if cut and self._start_ns is not None and self._start_ns < t_ns:
            steps = -(-(t_ns - self._start_ns) // self.step_ns)
            self._start_ns += steps * self.step_ns
        return cut
