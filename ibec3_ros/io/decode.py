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
from .cdr import DVS_EVENT_ARRAY, EVENT_PACKET, parse_dvs_event_array, parse_event_packet
from .codecs import DecodedEvents, make_decoder

__all__ = ['EventStreamDecoder', 'StreamCounters', 'EVENT_MESSAGE_TYPES']

EVENT_MESSAGE_TYPES = (DVS_EVENT_ARRAY, EVENT_PACKET)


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
        c = self.counters
        c.messages += 1
        try:
            if self.msgtype == DVS_EVENT_ARRAY:
                msg = parse_dvs_event_array(data)
                decoded = DecodedEvents(msg.x, msg.y, msg.t_ns, msg.polarity,
                                        np.zeros(0, np.int64), np.zeros(0, np.uint8))
                width, height = msg.width, msg.height
            else:
                pkt = parse_event_packet(data)
                width, height = pkt.width, pkt.height
                if self._last_seq is not None and pkt.seq > self._last_seq + 1:
                    c.lost_packets += pkt.seq - self._last_seq - 1
                self._last_seq = pkt.seq
                if pkt.encoding != self._encoding or self._codec is None:
                    self._codec = make_decoder(pkt.encoding)
                    self._encoding = pkt.encoding
                c.encodings[pkt.encoding] += 1
                if pkt.is_bigendian:
                    raise DecodeError('big-endian event payloads are not supported')
                decoded = self._codec.decode(pkt.events, time_base=pkt.time_base,
                                             width=self.width or width,
                                             height=self.height or height)
        except DecodeError as err:
            text = str(err)
            if 'unknown event encoding' in text:
                c.unknown_encoding += 1
                self._codec = None
                self._encoding = None
            else:
                c.bad_messages += 1
            c.errors[text.split(':')[0]] += 1
            return None
        except (ValueError, IndexError, OverflowError) as err:  # garbage that parsed
            c.bad_messages += 1
            c.errors[type(err).__name__] += 1
            return None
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
            return None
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
            return None
        c.events += int(t.size)
        on = int(np.count_nonzero(p))
        c.on_events += on
        c.off_events += int(t.size) - on
        c.first_t_ns = int(t[0]) if c.first_t_ns is None else min(c.first_t_ns, int(t[0]))
        c.last_t_ns = int(t[-1]) if c.last_t_ns is None else max(c.last_t_ns, int(t[-1]))
        return EventBatch.from_arrays(x, y, t, p, width=self.width, height=self.height,
                                      check=False)
