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
"""

from __future__ import annotations

from collections import Counter
import re
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..core.events import EventBatch
from ..config import MAX_SENSOR_SIDE, check_sensor_size
from ..errors import DecodeError
from .cdr import (DVS_EVENT_ARRAY, EVENT_PACKET, EventPacket, parse_dvs_event_array,
                  parse_event_packet)
from .codecs import COORDINATE_LIMITS, DecodedEvents, make_decoder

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


@dataclass
class _Segment:
    """Decoded events of consecutive messages and what each message declared."""

    events: DecodedEvents
    declared: list[tuple[int, int]]
    limit: tuple[int, int]


class EventStreamDecoder:
    """Decode one topic's serialized messages into event batches.

    Parameters
    ----------
    msgtype : str
        ``dvs_msgs/msg/EventArray`` or ``event_camera_msgs/msg/EventPacket``.
    width, height : int
        Sensor size; 0 x 0 takes it from the messages.

    Raises
    ------
    DecodeError
        An unsupported message type.
    ~ibec3_ros.errors.ConfigError
        Only one of width and height set, or a side above :data:`MAX_SENSOR_SIDE`.
    """

    def __init__(self, msgtype: str, *, width: int = 0, height: int = 0) -> None:
        if msgtype not in EVENT_MESSAGE_TYPES:
            raise DecodeError(f'unsupported event message type {msgtype!r}; '
                              f'supported: {list(EVENT_MESSAGE_TYPES)}')
        check_sensor_size(int(width), int(height))
        self.msgtype = msgtype
        self._fixed = (int(width), int(height)) if width > 0 else None
        self.width, self.height = self._fixed or (0, 0)
        self.counters = StreamCounters()
        self._codec = None
        self._encoding: str | None = None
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
        self.counters.messages += len(messages)
        if self.msgtype == DVS_EVENT_ARRAY:
            segments = list(self._dvs_segments(messages))
        else:
            segments = list(self._packet_segments(messages))
        out: list[EventBatch] = []
        for segment in segments:
            self._emit(segment, out)
        return out

    # ------------------------------------------------------------------ parsing

    def _bad(self, reason: str) -> None:
        self.counters.bad_messages += 1
        self.counters.errors[reason] += 1

    def _dvs_segments(self, messages):
        for data in messages:
            try:
                msg = parse_dvs_event_array(data)
            except DecodeError as err:
                self._bad(_reason(err))
                continue
            decoded = DecodedEvents(msg.x, msg.y, msg.t_ns, msg.polarity,
                                    np.zeros(0, np.int64), np.zeros(0, np.uint8),
                                    packet_counts=np.array([msg.x.shape[0]]))
            yield _Segment(decoded, [(msg.width, msg.height)], _DVS_LIMIT)

    def _packet_segments(self, messages):
        run: list[EventPacket] = []
        for data in messages:
            try:
                pkt = parse_event_packet(data)
            except DecodeError as err:
                self._bad(_reason(err))
                continue
            self._count_seq(pkt.seq)
            if pkt.encoding != self._encoding:
                if run:
                    yield from self._decode_run(run)
                    run = []
                try:
                    self._codec = make_decoder(pkt.encoding)
                except DecodeError:
                    self.counters.unknown_encoding += 1
                    self.last_unknown_encoding = pkt.encoding[:64]
                    self._codec = self._encoding = None
                    continue
                self._encoding = pkt.encoding
            self.counters.encodings[pkt.encoding] += 1
            try:
                if pkt.is_bigendian:
                    raise DecodeError('big-endian payloads are not supported')
                self._codec.check(pkt.events, pkt.time_base)
            except DecodeError as err:
                self._bad(_reason(err))
                continue
            run.append(pkt)
        if run:
            yield from self._decode_run(run)

    def _count_seq(self, seq: int) -> None:
        last = self._last_seq
        self._last_seq = seq
        if last is None or seq == last + 1:
            return
        if last + 1 < seq <= last + 1 + MAX_SEQ_GAP:
            self.counters.lost_packets += seq - last - 1
        else:
            self.counters.seq_resets += 1

    def _decode_run(self, run: list[EventPacket]):
        """Decode checked packets of one encoding in one call."""
        limit = COORDINATE_LIMITS[run[0].encoding]
        try:
            decoded = self._codec.decode_packets([p.events for p in run],
                                                 [p.time_base for p in run],
                                                 width=limit[0], height=limit[1])
        except DecodeError as err:
            for _ in run:
                self._bad(_reason(err))
            return
        yield _Segment(decoded, [(p.width, p.height) for p in run], limit)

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
        counts = ev.packet_counts
        ends = np.cumsum(counts)
        starts = ends - counts

        def fraction_inside(k):
            lo, hi = int(starts[k]), int(ends[k])
            return lambda w, h: 1.0 if hi == lo else float(
                np.count_nonzero((ev.x[lo:hi] < w) & (ev.y[lo:hi] < h))) / (hi - lo)
        # Consecutive messages judged by the same size form one batch.
        groups: list[list] = []
        for k, declared in enumerate(segment.declared):
            size, reason = self._size_for(declared, segment.limit, fraction_inside(k))
            if size is None:
                c.dropped_events[reason] += int(counts[k])
                continue
            if groups and groups[-1][0] == size and groups[-1][2] == starts[k]:
                groups[-1][2] = int(ends[k])
            else:
                groups.append([size, int(starts[k]), int(ends[k])])
        for (width, height), lo, hi in groups:
            x, y, t, p = ev.x[lo:hi], ev.y[lo:hi], ev.t_ns[lo:hi], ev.polarity[lo:hi]
            inside = (x < width) & (y < height)
            n_inside = int(np.count_nonzero(inside))
            if n_inside < x.shape[0]:
                c.dropped_events['outside_sensor'] += x.shape[0] - n_inside
                x, y, t, p = x[inside], y[inside], t[inside], p[inside]
            if t.size == 0:
                continue
            c.events += int(t.size)
            on = int(np.count_nonzero(p))
            c.on_events += on
            c.off_events += int(t.size) - on
            t_min, t_max = int(t.min()), int(t.max())
            c.first_t_ns = t_min if c.first_t_ns is None else min(c.first_t_ns, t_min)
            c.last_t_ns = t_max if c.last_t_ns is None else max(c.last_t_ns, t_max)
            out.append(EventBatch.from_arrays(x, y, t, p, width=width, height=height,
                                              check=False))


def _reason(err: DecodeError) -> str:
    """A countable reason: the error without its numbers (a bounded set of keys)."""
    text = str(err)
    for prefix in (f'{DVS_EVENT_ARRAY}: ', f'{EVENT_PACKET}: '):
        if text.startswith(prefix):
            text = text[len(prefix):]
    return re.sub(r'-?\d+', 'N', text)[:100]
