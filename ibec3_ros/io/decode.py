"""From serialized event messages to :class:`~ibec3_ros.core.events.EventBatch`.

One :class:`EventStreamDecoder` per topic: it parses either message type from its CDR
bytes, keeps the payload decoders' state from packet to packet, and counts what was
wrong instead of failing. Every message is judged on its own, and every event that is
not passed on is counted by reason:

- a message that cannot be parsed or decoded (truncated, another type, an odd-length
  payload, a time base beyond int64 nanoseconds, big-endian) is a bad message, counted
  by reason in ``errors``; the stream goes on with the next one;
- gaps in ``seq`` are lost packets; a jump of more than :data:`MAX_SEQ_GAP` or a step
  back is a restart of the sender (``seq_resets``), not a loss;
- the sensor size is the configured one, else the first size a message declares whose
  events (90 % of them) fit in it (at most :data:`MAX_SENSOR_SIDE` per side and what
  the encoding can express). A different size takes over once
  :data:`SIZE_CONFIRMATIONS` messages in a row declare it and fit it
  (``size_changes``); until then their events are dropped as ``sensor_size_changed``.
  Events outside the sensor are dropped as ``outside_sensor``, events before any size
  is known as ``no_sensor_size``.

Many messages are handled in one call (:meth:`EventStreamDecoder.decode_many`): their
headers are parsed into one table (by the compiled kernels when they are built, else
message by message), the bookkeeping above runs on the table's columns, and the
payloads of each run of one encoding are decoded in one call, straight out of the
message buffers. Real packets are small (a few hundred events for a Prophesee camera);
per-message work in Python would cost more than decoding them.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field, fields
import re
from typing import Sequence

import numpy as np

from ..config import MAX_SENSOR_SIDE, check_sensor_size
from ..core.events import EventBatch
from ..errors import DecodeError
from .cdr import (DVS_EVENT_ARRAY, EVENT_PACKET, PARSE_REASONS, parse_dvs_event_array,
                  parse_event_packet)
from .codecs import (COORDINATE_LIMITS, ENCODINGS, PAYLOAD_REASONS, DecodedBatch, DecodedEvents,
                     make_decoder)
from .native import native as _native

__all__ = ['EventStreamDecoder', 'StreamCounters', 'EVENT_MESSAGE_TYPES', 'MAX_SEQ_GAP',
           'SIZE_CONFIRMATIONS']

EVENT_MESSAGE_TYPES = (DVS_EVENT_ARRAY, EVENT_PACKET)

# Packets lost in a row before a jump in seq counts as the sender restarting.
MAX_SEQ_GAP = 100_000
# Messages in a row that must declare (and fit) a new sensor size before it is used.
SIZE_CONFIRMATIONS = 10
# Share of a message's events that must lie inside a size it declares for that size to
# be believed (a few stray events are a sensor's; most outside are a wrong size).
_FIT_FRACTION = 0.9

_DVS_LIMIT = (65536, 65536)


@dataclass
class StreamCounters:
    """What a stream decoder has seen.

    ``dropped_events`` counts events not passed on, by reason (``outside_sensor``,
    ``sensor_size_changed``, ``no_sensor_size``); ``errors`` counts bad messages by
    reason (their events are unknown); ``invalid_sizes`` counts messages that declared
    an impossible sensor size (their events are judged by the size in use).
    """

    messages: int = 0
    events: int = 0
    on_events: int = 0
    off_events: int = 0
    triggers: Counter = field(default_factory=Counter)
    bad_messages: int = 0
    unknown_encoding: int = 0
    lost_packets: int = 0
    seq_resets: int = 0
    size_changes: int = 0
    invalid_sizes: int = 0
    dropped_events: Counter = field(default_factory=Counter)
    errors: Counter = field(default_factory=Counter)
    encodings: Counter = field(default_factory=Counter)
    first_t_ns: int | None = None
    last_t_ns: int | None = None

    @property
    def outside_sensor(self) -> int:
        return int(self.dropped_events['outside_sensor'])

    def add(self, other: 'StreamCounters') -> None:
        """Add the counts of another stream's part (the times span both)."""
        for f in fields(self):
            mine, theirs = getattr(self, f.name), getattr(other, f.name)
            if f.name in ('first_t_ns', 'last_t_ns'):
                pick = min if f.name == 'first_t_ns' else max
                setattr(self, f.name, theirs if mine is None else
                        mine if theirs is None else pick(mine, theirs))
            elif isinstance(mine, Counter):
                mine.update(theirs)
            else:
                setattr(self, f.name, mine + theirs)


@dataclass
class _PacketTable:
    """The headers of a list of EventPacket messages, one row each.

    ``status`` indexes :data:`~ibec3_ros.io.cdr.PARSE_REASONS` (0: parsed); ``encoding``
    indexes :data:`~ibec3_ros.io.codecs.ENCODINGS` (-1: unknown); ``offset`` and
    ``length`` locate each payload inside its message.
    """

    status: np.ndarray
    width: np.ndarray
    height: np.ndarray
    seq: np.ndarray
    time_base: np.ndarray
    encoding: np.ndarray
    bigendian: np.ndarray
    offset: np.ndarray
    length: np.ndarray

    @classmethod
    def parse(cls, messages: Sequence, kernels) -> '_PacketTable':
        """Parse with the compiled ``kernels``, or message by message when None."""
        if kernels is not None:
            return cls(*kernels.parse_packets(messages))
        n = len(messages)
        cols = [np.zeros(n, t) for t in (np.int8, np.int64, np.int64, np.uint64, np.uint64,
                                         np.int8, bool, np.int64, np.int64)]
        table = cls(*cols)
        table.encoding[:] = -1
        for k, data in enumerate(messages):
            try:
                pkt = parse_event_packet(data)
            except DecodeError as err:
                table.status[k] = PARSE_REASONS.index(err.reason)
                continue
            table.width[k], table.height[k] = pkt.width, pkt.height
            table.seq[k], table.time_base[k] = pkt.seq, pkt.time_base
            table.encoding[k] = ENCODINGS.index(pkt.encoding) if pkt.encoding in ENCODINGS \
                else -1
            table.bigendian[k] = pkt.is_bigendian
            table.offset[k], table.length[k] = pkt.payload_offset, pkt.events.size
        return table


@dataclass
class _Segment:
    """Decoded events of consecutive messages and the sensor size each declared.

    ``events`` is a :class:`DecodedBatch` already judged by the sensor size in use (the
    usual case: every message declares it), or :class:`DecodedEvents` at the encoding's
    limits, still to be judged message by message.
    """

    events: DecodedEvents | DecodedBatch
    width: np.ndarray
    height: np.ndarray
    limit: tuple[int, int]


class EventStreamDecoder:
    """Decode one topic's serialized messages into event batches.

    Parameters
    ----------
    msgtype : str
        ``dvs_msgs/msg/EventArray`` or ``event_camera_msgs/msg/EventPacket``.
    width, height : int
        Sensor size; 0 x 0 takes it from the messages.
    native : bool, optional
        Use the compiled kernels (True), numpy (False), or the kernels where they are
        built (None). Both give the same results.

    Raises
    ------
    DecodeError
        An unsupported message type.
    ~ibec3_ros.errors.ConfigError
        Only one of width and height set, or a side above :data:`MAX_SENSOR_SIDE`.
    """

    def __init__(self, msgtype: str, *, width: int = 0, height: int = 0,
                 native: bool | None = None) -> None:
        if msgtype not in EVENT_MESSAGE_TYPES:
            raise DecodeError(f'unsupported event message type {msgtype!r}; '
                              f'supported: {list(EVENT_MESSAGE_TYPES)}')
        check_sensor_size(int(width), int(height))
        self.msgtype = msgtype
        self.native = native
        self._kernels = _native() if native is not False else None
        if native and self._kernels is None:
            raise DecodeError('the compiled decoders are not available here')
        self._fixed = (int(width), int(height)) if width > 0 else None
        self.width, self.height = self._fixed or (0, 0)
        self.counters = StreamCounters()
        self._codec = None
        self._encoding: int | None = None
        self._last_seq: int | None = None
        self._candidate: tuple[int, int] | None = None
        self._candidate_count = 0
        self.last_unknown_encoding = ''

    @property
    def unknown_words(self) -> int:
        return int(getattr(self._codec, 'unknown_words', 0))

    def decode(self, data: bytes | memoryview) -> EventBatch | None:
        """Decode one message; None when it holds no usable events. Never raises."""
        batches = self.decode_many([data])
        return batches[0] if batches else None

    def decode_many(self, messages: Sequence[bytes | memoryview]) -> list[EventBatch]:
        """Decode consecutive messages; return their non-empty batches, in order.

        Never raises for bad input: problems are counted in :attr:`counters`.
        """
        messages = messages if isinstance(messages, list) else list(messages)
        self.counters.messages += len(messages)
        out: list[EventBatch] = []
        if self.msgtype == DVS_EVENT_ARRAY:
            # Until a size is known, the first message alone settles it.
            if not (self._fixed or self.width) and len(messages) > 1:
                self._decode_dvs(messages[:1], out)
                messages = messages[1:]
            self._decode_dvs(messages, out)
        else:
            self._decode_packets(messages, out)
        return out

    # ------------------------------------------------------------------ parsing

    def _bad(self, reason: str, count: int = 1) -> None:
        self.counters.bad_messages += count
        self.counters.errors[reason] += count

    def _size_in_use(self, width: np.ndarray, height: np.ndarray) -> tuple[int, int] | None:
        """The sensor size every one of these messages is judged by, if that is known now."""
        if self._fixed is not None:
            return self._fixed
        if self.width and self._candidate is None and bool(
                np.all((width == self.width) & (height == self.height))):
            return self.width, self.height
        return None

    def _decode_dvs(self, messages: list, out: list[EventBatch]) -> None:
        if self._kernels is not None:
            known = self._fixed or ((self.width, self.height) if self.width and
                                    self._candidate is None else None)
            w, h = known or _DVS_LIMIT
            status, width, height, counts, run = self._kernels.parse_dvs(
                messages, w, h, known is not None)
            good = status == 0
            if known is not None and self._size_in_use(width[good], height[good]) == known:
                self._count_bad(status, PARSE_REASONS.__getitem__)
                n = run.n
                batch = DecodedBatch(run.x[:n], run.y[:n], run.t[:n], run.p[:n], run.t0,
                                     run.on, run.t_min, run.t_max, run.outside, counts[good],
                                     np.zeros(0, np.int64), np.zeros(0, np.uint8))
                if good.any():
                    self._emit(_Segment(batch, width[good], height[good], _DVS_LIMIT), out)
                return
            if known is not None:   # a message declares another size: judge each one
                status, width, height, counts, run = self._kernels.parse_dvs(
                    messages, *_DVS_LIMIT, False)
            # Nothing is outside the largest size: every event came out.
            x, y, t, p = run.x[:run.n], run.y[:run.n], run.t[:run.n], run.p[:run.n]
        else:
            status, width, height, counts = (np.zeros(len(messages), t) for t in (
                np.int8, np.int64, np.int64, np.int64))
            parts = []
            for k, data in enumerate(messages):
                try:
                    msg = parse_dvs_event_array(data)
                except DecodeError as err:
                    status[k] = PARSE_REASONS.index(err.reason)
                    continue
                width[k], height[k], counts[k] = msg.width, msg.height, msg.x.shape[0]
                parts.append((msg.x, msg.y, msg.t_ns, msg.polarity))
            x, y, t, p = ([np.concatenate(c) for c in zip(*parts)] if parts else
                          [np.zeros(0, d) for d in (np.uint16, np.uint16, np.int64, bool)])
        self._count_bad(status, PARSE_REASONS.__getitem__)
        good = status == 0
        if good.any():
            decoded = DecodedEvents(x, y, t, p, np.zeros(0, np.int64), np.zeros(0, np.uint8),
                                    packet_counts=counts[good])
            self._emit(_Segment(decoded, width[good], height[good], _DVS_LIMIT), out)

    def _count_bad(self, codes: np.ndarray, reasons) -> None:
        """Count the bad messages of a chunk by reason (``codes`` 0: good)."""
        if codes.any():
            for code, n in zip(*np.unique(codes[codes != 0], return_counts=True)):
                self._bad(reasons(int(code)), int(n))

    def _decode_packets(self, messages: list, out: list[EventBatch]) -> None:
        # Per-chunk costs matter as much as per-event ones (real packets are small): the
        # usual case (all parsed, one encoding, nothing wrong) takes the short paths.
        table = _PacketTable.parse(messages, self._kernels)
        self._count_bad(table.status, PARSE_REASONS.__getitem__)
        good = np.flatnonzero(table.status == 0)
        if good.size == 0:
            return
        self._count_seqs(table.seq[good])
        encoding = table.encoding[good]
        runs = [good] if encoding[0] == encoding[-1] and not np.any(encoding != encoding[0]) \
            else np.split(good, np.flatnonzero(np.diff(encoding)) + 1)
        for run in runs:
            code = int(table.encoding[run[0]])
            if code < 0:
                self.counters.unknown_encoding += run.size
                self.last_unknown_encoding = _encoding_name(messages[run[-1]])
                self._codec = self._encoding = None
                continue
            if code != self._encoding:
                self._codec = make_decoder(ENCODINGS[code], native=self._kernels is not None)
                self._encoding = code
            name = ENCODINGS[code]
            self.counters.encodings[name] += run.size
            problems = self._codec.problems(table.length[run], table.time_base[run])
            problems[table.bigendian[run]] = -1
            if problems.any():
                self._count_bad(problems, lambda p: 'big-endian payloads are not supported'
                                if p < 0 else f'{name}: {PAYLOAD_REASONS[p]}')
                run = run[problems == 0]
                if run.size == 0:
                    continue
            limit = COORDINATE_LIMITS[name]
            while run.size:
                # Until a size is known, messages are judged one by one (the first one
                # usually settles it); then the rest of the run goes at once.
                size = self._size_in_use(table.width[run], table.height[run])
                part = run if size is not None or self.width else run[:1]
                run = run[part.size:]
                w, h = size or limit
                try:
                    decoded = self._codec.decode_run(messages, part, table.offset[part],
                                                     table.length[part], table.time_base[part],
                                                     width=w, height=h, batch=size is not None)
                except DecodeError as err:
                    self._bad(err.reason or _reason(err), part.size)
                    continue
                self._emit(_Segment(decoded, table.width[part], table.height[part], limit),
                           out)

    def _count_seqs(self, seqs: np.ndarray) -> None:
        """Lost packets and restarts from consecutive seq values (uint64, no wrap)."""
        if self._last_seq is not None:
            seqs = np.concatenate([np.array([self._last_seq], np.uint64), seqs])
        self._last_seq = int(seqs[-1])
        prev, cur = seqs[:-1], seqs[1:]
        if cur.size and int(cur[-1]) - int(prev[0]) == cur.size and bool(np.all(cur > prev)):
            return   # consecutive, the usual case
        step = np.where(cur > prev, cur - prev, np.uint64(0))
        gap = (step > 1) & (step <= MAX_SEQ_GAP + 1)
        self.counters.lost_packets += int((step[gap] - np.uint64(1)).sum())
        self.counters.seq_resets += int(np.count_nonzero(~gap & (step != 1)))

    # ------------------------------------------------------------------ sizes and output

    def _size_for(self, declared: tuple[int, int], limit: tuple[int, int],
                  fraction_inside) -> tuple[tuple[int, int] | None, str]:
        """Sensor size to judge one message's events by, or None and the drop reason.

        ``fraction_inside(w, h)`` is the fraction of the message's events inside w x h
        (1 for a message without events); it is asked only when a size is new.
        """
        if self._fixed is not None:
            return self._fixed, ''
        w, h = int(declared[0]), int(declared[1])
        current = (self.width, self.height) if self.width else None
        if (w, h) == current:
            self._candidate, self._candidate_count = None, 0
            return current, ''
        valid = (1 <= w <= min(MAX_SENSOR_SIDE, limit[0])
                 and 1 <= h <= min(MAX_SENSOR_SIDE, limit[1]))
        if not valid:
            self.counters.invalid_sizes += 1
        fits = valid and fraction_inside(w, h) >= _FIT_FRACTION
        if current is None:
            if not fits:
                return None, 'no_sensor_size'
            self.width, self.height = w, h
            return (w, h), ''
        if not fits:
            return current, ''
        if self._candidate == (w, h):
            self._candidate_count += 1
        else:
            self._candidate, self._candidate_count = (w, h), 1
        if self._candidate_count < SIZE_CONFIRMATIONS:
            return None, 'sensor_size_changed'
        self.width, self.height = w, h
        self._candidate, self._candidate_count = None, 0
        self.counters.size_changes += 1
        return (w, h), ''

    def _groups(self, segment: _Segment, starts: np.ndarray, ends: np.ndarray
                ) -> list[list]:
        """[size, first event, end event] of consecutive messages judged by one size."""
        ev = segment.events
        groups: list[list] = []
        for k in range(starts.shape[0]):
            lo, hi = int(starts[k]), int(ends[k])

            def fraction_inside(w, h, lo=lo, hi=hi):
                if hi == lo:
                    return 1.0
                inside = (ev.x[lo:hi] < w) & (ev.y[lo:hi] < h)
                return float(np.count_nonzero(inside)) / (hi - lo)
            size, reason = self._size_for((segment.width[k], segment.height[k]), segment.limit,
                                          fraction_inside)
            if size is None:
                self.counters.dropped_events[reason] += hi - lo
            elif groups and groups[-1][0] == size and groups[-1][2] == lo:
                groups[-1][2] = hi
            else:
                groups.append([size, lo, hi])
        return groups

    def _emit(self, segment: _Segment, out: list[EventBatch]) -> None:
        """Judge each message of a segment, filter its events, append batches to ``out``."""
        c = self.counters
        ev = segment.events
        if ev.trigger_edge.size:
            for edge, count in enumerate(np.bincount(ev.trigger_edge)):
                if count:
                    c.triggers[edge] += int(count)
        if ev.outside:
            c.dropped_events['outside_sensor'] += ev.outside
        if isinstance(ev, DecodedBatch):
            self._emit_batch(ev, out)
            return
        ends = np.cumsum(ev.packet_counts)
        starts = ends - ev.packet_counts
        for (width, height), lo, hi in self._groups(segment, starts, ends):
            x, y, t, p = ev.x[lo:hi], ev.y[lo:hi], ev.t_ns[lo:hi], ev.polarity[lo:hi]
            inside = (x < width) & (y < height)
            n_inside = int(np.count_nonzero(inside))
            if n_inside < x.shape[0]:
                c.dropped_events['outside_sensor'] += x.shape[0] - n_inside
                x, y, t, p = x[inside], y[inside], t[inside], p[inside]
            self._emit_batch(DecodedBatch.from_events(DecodedEvents(
                x, y, t, p, ev.trigger_t_ns[:0], ev.trigger_edge[:0])), out, (width, height))

    def _emit_batch(self, ev: DecodedBatch, out: list[EventBatch],
                    size: tuple[int, int] | None = None) -> None:
        """Count the events of a judged batch and pass them on (no copy)."""
        n = len(ev)
        if n == 0:
            return
        c = self.counters
        width, height = size or (self._fixed or (self.width, self.height))
        c.events += n
        c.on_events += ev.on
        c.off_events += n - ev.on
        c.first_t_ns = ev.t_min_ns if c.first_t_ns is None else min(c.first_t_ns, ev.t_min_ns)
        c.last_t_ns = ev.t_max_ns if c.last_t_ns is None else max(c.last_t_ns, ev.t_max_ns)
        out.append(EventBatch(ev.x, ev.y, ev.t, ev.p, ev.t0_ns, width, height))


def _encoding_name(data) -> str:
    """The encoding a message names (for the warning about an unknown one)."""
    try:
        return parse_event_packet(data).encoding[:64]
    except DecodeError:
        return ''


def _reason(err: DecodeError) -> str:
    """A countable reason: the error without its numbers (a bounded set of keys)."""
    return re.sub(r'-?\d+', 'N', str(err))[:100]
