"""From serialized event messages to :class:`~ibec3_ros.core.events.EventBatch`.

One :class:`EventStreamDecoder` per topic: it parses either message type from its CDR
bytes, keeps the payload decoders' state from packet to packet, and counts what was
wrong instead of failing: truncated or garbage messages, unknown encodings, events
outside the sensor, lost packets (gaps in ``seq``).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from ..core.events import EventBatch
from ..errors import DecodeError
from .cdr import (DVS_EVENT_ARRAY, EVENT_PACKET, EventPacket, parse_dvs_event_array,
                  parse_event_packet)
from .codecs import DecodedEvents, make_decoder

__all__ = ['EventStreamDecoder', 'StreamCounters', 'EVENT_MESSAGE_TYPES']

EVENT_MESSAGE_TYPES = (DVS_EVENT_ARRAY, EVENT_PACKET)

# What parsing or decoding garbage can raise: counted as a bad message, never fatal.
_BAD_INPUT = (DecodeError, ValueError, IndexError, OverflowError)


@dataclass
class StreamCounters:
    """What a stream decoder has seen."""

    messages: int = 0
    events: int = 0
    on_events: int = 0
    off_events: int = 0
    triggers: Counter = field(default_factory=Counter)
    bad_messages: int = 0
    unknown_encoding: int = 0
    outside_sensor: int = 0
    lost_packets: int = 0
    errors: Counter = field(default_factory=Counter)
    encodings: Counter = field(default_factory=Counter)
    first_t_ns: int | None = None
    last_t_ns: int | None = None


class EventStreamDecoder:
    """Decode one topic's serialized messages into event batches.

    Parameters
    ----------
    msgtype : str
        ``dvs_msgs/msg/EventArray`` or ``event_camera_msgs/msg/EventPacket``.
    width, height : int
        Sensor size; 0 takes it from the messages.
    """

    def __init__(self, msgtype: str, *, width: int = 0, height: int = 0) -> None:
        if msgtype not in EVENT_MESSAGE_TYPES:
            raise DecodeError(f'unsupported event message type {msgtype!r}; '
                              f'supported: {list(EVENT_MESSAGE_TYPES)}')
        self.msgtype = msgtype
        self.width = int(width)
        self.height = int(height)
        self.counters = StreamCounters()
        self._codec = None
        self._encoding: str | None = None
        self._last_seq: int | None = None

    @property
    def unknown_words(self) -> int:
        return int(getattr(self._codec, 'unknown_words', 0))

    def decode(self, data: bytes | memoryview) -> EventBatch | None:
        """Decode one message; None when it holds no usable events.

        Never raises for bad input: problems are counted in :attr:`counters` (and the
        last one is in ``counters.errors``).
        """
        batches = self.decode_many([data])
        return batches[0] if batches else None

    def decode_many(self, messages: list[bytes | memoryview]) -> list[EventBatch]:
        """Decode consecutive messages; return their non-empty batches, in order.

        Consecutive evt3 packets (whose decoder state runs on from packet to packet and
        whose time does not depend on the packet) are decoded in one call: their
        payloads are often a few hundred events each, where per-call costs dominate.
        """
        out: list[EventBatch] = []
        if self.msgtype == DVS_EVENT_ARRAY:
            for data in messages:
                self.counters.messages += 1
                try:
                    msg = parse_dvs_event_array(data)
                except _BAD_INPUT as err:
                    self._count_error(err)
                    continue
                decoded = DecodedEvents(msg.x, msg.y, msg.t_ns, msg.polarity,
                                        np.zeros(0, np.int64), np.zeros(0, np.uint8))
                self._emit(out, decoded, msg.width, msg.height)
            return out
        run: list[EventPacket] = []
        for data in messages:
            self.counters.messages += 1
            try:
                pkt = parse_event_packet(data)
            except _BAD_INPUT as err:
                self._count_error(err)
                continue
            if self._last_seq is not None and pkt.seq > self._last_seq + 1:
                self.counters.lost_packets += pkt.seq - self._last_seq - 1
            self._last_seq = pkt.seq
            if run and not self._joinable(run[-1], pkt):
                self._decode_run(run, out)
                run = []
            run.append(pkt)
        if run:
            self._decode_run(run, out)
        return out

    def _joinable(self, a: EventPacket, b: EventPacket) -> bool:
        return (a.encoding == b.encoding == 'evt3' and (a.width, a.height) == (b.width, b.height)
                and not a.is_bigendian and not b.is_bigendian and self._encoding == 'evt3'
                and getattr(self._codec, 'valid_time', False))

    def _count_error(self, err: Exception) -> None:
        c = self.counters
        text = str(err)
        if 'unknown event encoding' in text:
            c.unknown_encoding += 1
            self._codec = None
            self._encoding = None
        else:
            c.bad_messages += 1
            if not isinstance(err, DecodeError):
                text = type(err).__name__
        c.errors[text.split(':')[0]] += 1

    def _decode_run(self, run: list[EventPacket], out: list[EventBatch]) -> None:
        """Decode packets of one encoding (several only for evt3) into ``out``."""
        first = run[0]
        try:
            if first.encoding != self._encoding or self._codec is None:
                self._codec = make_decoder(first.encoding)
                self._encoding = first.encoding
            self.counters.encodings[first.encoding] += len(run)
            if first.is_bigendian:
                raise DecodeError('big-endian event payloads are not supported')
            payload = first.events if len(run) == 1 else np.concatenate([p.events for p in run])
            decoded = self._codec.decode(payload, time_base=first.time_base,
                                         width=self.width or first.width,
                                         height=self.height or first.height)
        except _BAD_INPUT as err:
            self._count_error(err)
            return
        self._emit(out, decoded, first.width, first.height)

    def _emit(self, out: list[EventBatch], decoded: DecodedEvents, width: int, height: int
              ) -> None:
        """Count a decoded payload and append its events as a batch."""
        c = self.counters
        if decoded.trigger_edge.size:
            for edge, count in enumerate(np.bincount(decoded.trigger_edge)):
                if count:
                    c.triggers[edge] += int(count)
        width = self.width or width
        height = self.height or height
        if width <= 0 or height <= 0:
            if len(decoded):
                c.bad_messages += 1
                c.errors['no sensor size'] += 1
            return
        if self.width == 0:
            self.width, self.height = int(width), int(height)
        x, y, t, p = decoded.x, decoded.y, decoded.t_ns, decoded.polarity
        # libcaer_cmp and evt3 decoders drop out-of-sensor events themselves (as the
        # reference decoders do); check the others.
        filtered = getattr(self._codec, 'filters_geometry', False) and (
            (width, height) == (self.width, self.height))
        inside = None if filtered else (x < self.width) & (y < self.height)
        if inside is not None and not inside.all():
            c.outside_sensor += int(np.count_nonzero(~inside))
            x, y, t, p = x[inside], y[inside], t[inside], p[inside]
        if t.size == 0:
            return
        c.events += int(t.size)
        on = int(np.count_nonzero(p))
        c.on_events += on
        c.off_events += int(t.size) - on
        c.first_t_ns = int(t[0]) if c.first_t_ns is None else min(c.first_t_ns, int(t[0]))
        c.last_t_ns = int(t[-1]) if c.last_t_ns is None else max(c.last_t_ns, int(t[-1]))
        out.append(EventBatch.from_arrays(x, y, t, p, width=self.width, height=self.height,
                                          check=False))
