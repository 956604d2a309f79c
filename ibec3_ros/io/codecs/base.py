"""What every payload decoder shares: the decoded events, the word-stream registers
and their vectorized expansion, the codec base class (numpy per payload, or the compiled
kernels of ``io/csrc/`` on whole runs), and the 16-bit word encoder.

Where the reference decoders have undefined or overflowing behaviour on malformed
input, these are defined and bounded: the vector base saturates at 65535 instead of
wrapping at 16 bits; libcaer timestamps are read as signed; a ``time_base`` that would
put an event time beyond int64 nanoseconds is a :class:`~ibec3_ros.errors.DecodeError`.
Words with codes a decoder does not know are counted in ``unknown_words``, not fatal.
Events outside ``width`` x ``height`` are dropped and counted in ``outside``, as the
reference decoders drop them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ...errors import DecodeError

INT64_MAX = (1 << 63) - 1

# One past the largest (x, y) each encoding can express.
COORDINATE_LIMITS: dict[str, tuple[int, int]] = {
    'libcaer_cmp': (2048, 2048), 'libcaer': (32768, 32768), 'evt3': (2048, 2048),
    'mono': (65536, 32768)}

_BASE_LIMIT = 0xFFFF   # the vector base saturates here (the reference wraps at 16 bits)


@dataclass(frozen=True)
class DecodedEvents:
    """Events of one payload, or of consecutive payloads of one stream.

    Attributes
    ----------
    x, y : (N,) uint16 ndarray
    t_ns : (N,) int64 ndarray
        Event time in nanoseconds (ROS time for libcaer*, mono; sensor time for evt3).
    polarity : (N,) bool ndarray
    trigger_t_ns : (M,) int64 ndarray
        Times of external trigger events.
    trigger_edge : (M,) uint8 ndarray
        Edge of each trigger event (as encoded).
    outside : int
        Events dropped because they lie outside the requested width x height.
    packet_counts : (P,) int64 ndarray or None
        Events of each payload, in order (from :meth:`decode_packets`).
    """

    x: np.ndarray
    y: np.ndarray
    t_ns: np.ndarray
    polarity: np.ndarray
    trigger_t_ns: np.ndarray
    trigger_edge: np.ndarray
    outside: int = 0
    packet_counts: np.ndarray | None = None

    @classmethod
    def empty(cls) -> 'DecodedEvents':
        z = np.zeros(0)
        return cls(z.astype(np.uint16), z.astype(np.uint16), z.astype(np.int64), z.astype(bool),
                   z.astype(np.int64), z.astype(np.uint8))

    def __len__(self) -> int:
        return int(self.x.shape[0])


@dataclass(frozen=True)
class DecodedBatch:
    """Events of consecutive payloads as :class:`~ibec3_ros.core.events.EventBatch` holds
    them: ``t`` float64 seconds after ``t0_ns`` (the first event's time), ``p`` +1/-1
    int8, all inside the requested width x height.

    The compiled decoders write this directly, so nothing passes over the events again.
    ``on`` counts ON events; ``t_min_ns`` and ``t_max_ns`` bound the times (0 events:
    int64's max and min).
    """

    x: np.ndarray
    y: np.ndarray
    t: np.ndarray
    p: np.ndarray
    t0_ns: int
    on: int
    t_min_ns: int
    t_max_ns: int
    outside: int
    packet_counts: np.ndarray
    trigger_t_ns: np.ndarray
    trigger_edge: np.ndarray

    @classmethod
    def from_events(cls, ev: DecodedEvents) -> 'DecodedBatch':
        """The same conversion the compiled decoders do, in numpy."""
        t0 = int(ev.t_ns[0]) if len(ev) else 0
        t = (ev.t_ns - np.int64(t0)).astype(np.float64) * 1e-9
        p = ev.polarity.view(np.int8) * np.int8(2) - np.int8(1)
        empty = not len(ev)
        return cls(ev.x, ev.y, t, p, t0, int(np.count_nonzero(ev.polarity)),
                   INT64_MAX if empty else int(ev.t_ns.min()),
                   -INT64_MAX - 1 if empty else int(ev.t_ns.max()), ev.outside,
                   ev.packet_counts, ev.trigger_t_ns, ev.trigger_edge)

    def __len__(self) -> int:
        return int(self.x.shape[0])


def _no_triggers() -> tuple[np.ndarray, np.ndarray]:
    return np.zeros(0, np.int64), np.zeros(0, np.uint8)


def _records(payload: np.ndarray, dtype, what: str) -> np.ndarray:
    """The payload as an array of fixed-size records (a view where possible)."""
    dtype = np.dtype(dtype)
    if payload.size % dtype.itemsize:
        raise DecodeError(f'{what} payload of {payload.size} bytes is not whole '
                          f'{dtype.itemsize}-byte words')
    return np.frombuffer(payload if payload.flags.c_contiguous else payload.tobytes(), dtype)


def _split16(payload: np.ndarray, what: str) -> tuple[np.ndarray, np.ndarray]:
    """16-bit words split into their 4-bit code (top) and 12-bit content (libcaer_cmp, evt3)."""
    w = _records(payload, '<u2', what)
    return w >> 12, w & np.uint16(0x0FFF)


def _last_index(mask: np.ndarray, index: np.ndarray) -> np.ndarray:
    """For every word, the index of the last True of ``mask`` at or before it, or -1."""
    return np.maximum.accumulate(np.where(mask, index, -1))


def _keep_inside(x, y, width, height):
    """Mask of events inside width x height, and how many are outside."""
    keep = (x < width) & (y < height)
    return keep, int(keep.size - np.count_nonzero(keep))


@dataclass
class _WordState:
    """Registers of a 16-bit word stream, carried from word to word and packet to packet.

    ``address`` is the coordinate an address word sets (x in libcaer_cmp, y in evt3);
    ``base`` and ``polarity`` belong to the vector words (y, resp. x, of vector events).
    """

    address: int = 0
    base: int = 0
    polarity: int = 0


@dataclass(frozen=True)
class _WordCodes:
    """Codes of a 16-bit word stream: address, single event, vector base, vectors."""

    address: int
    event: int
    base: int
    vectors: tuple[tuple[int, int], ...]   # (code, number of valid bits)


def _expand_words(code: np.ndarray, rest: np.ndarray, codes: _WordCodes, state: _WordState
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Events of a word stream in word and bit order; ``state`` is advanced past it.

    Returns
    -------
    word : (N,) int64 ndarray
        Index of the word each event came from.
    address, varying : (N,) int64 ndarray
        The address register's coordinate and the word's own (single events: bits 0-10;
        vector events: vector base + bit number).
    polarity : (N,) int64 ndarray
    """
    n = code.shape[0]
    index = np.arange(n, dtype=np.int64)
    steps = np.zeros(n, np.int64)
    for vector_code, bits in codes.vectors:
        steps[code == vector_code] = bits
    single = code == codes.event
    has_vectors = bool(steps.any())
    pos = np.flatnonzero(single | (steps > 0)) if has_vectors else np.flatnonzero(single)
    last_address = _last_index(code == codes.address, index)
    last_base = _last_index(code == codes.base, index)
    cum = np.cumsum(steps) - steps         # vector bits before each word
    out = (np.zeros(0, np.int64),) * 4
    if pos.size:
        la = last_address[pos]
        address = np.where(la >= 0, rest[la] & 0x7FF, state.address).astype(np.int64)
        r = rest[pos].astype(np.int64)
        if not has_vectors:
            out = (pos.astype(np.int64), address, r & 0x7FF, (r >> 11) & 1)
        else:
            lb = last_base[pos]
            from_base = (rest[lb] & 0x7FF).astype(np.int64) + cum[pos] - cum[lb]
            base = np.minimum(np.where(lb >= 0, from_base, state.base + cum[pos]), _BASE_LIMIT)
            vector_polarity = np.where(lb >= 0, (rest[lb] >> 11) & 1, state.polarity)
            is_single = single[pos]
            valid = np.where(is_single, 1, r & ((np.int64(1) << steps[pos]) - 1))
            rows, bit = np.nonzero((valid[:, None] >> np.arange(12, dtype=np.int64)) & 1)
            one = is_single[rows]
            varying = np.where(one, r[rows] & 0x7FF, base[rows] + bit)
            polarity = np.where(one, (r[rows] >> 11) & 1, vector_polarity[rows])
            out = (pos[rows].astype(np.int64), address[rows], varying, polarity)
    if n:
        if last_address[-1] >= 0:
            state.address = int(rest[last_address[-1]] & 0x7FF)
        total = int(cum[-1] + steps[-1])
        b = int(last_base[-1])
        if b >= 0:
            state.base = min(int(rest[b] & 0x7FF) + total - int(cum[b]), _BASE_LIMIT)
            state.polarity = int((rest[b] >> 11) & 1)
        else:
            state.base = min(state.base + total, _BASE_LIMIT)
    return out


class _Codec:
    """What every payload decoder offers.

    Subclasses define the numpy decoding of one payload (:meth:`_numpy_one`) and, for
    the compiled kernels, how their state maps to the kernel's int64 state array.
    ``native`` picks the kernels (None: when :func:`~ibec3_ros.io.native.available`).
    """

    encoding = ''
    word_bytes = 1
    max_offset_ns = 0   # the largest event time after time_base, ns
    _state_names: tuple[str, ...] = ()

    def __init__(self, native: bool | None = None) -> None:
        from ..native import native as _kernels
        self.unknown_words = 0
        kernels = _kernels()
        if native and kernels is None:
            raise DecodeError('the compiled decoders are not available here')
        self._native = kernels if native is None or native else None

    @property
    def is_native(self) -> bool:
        return self._native is not None

    # ------------------------------------------------------------------ validity

    def problems(self, length: np.ndarray, time_base: np.ndarray) -> np.ndarray:
        """Per payload: 0 if it can be decoded, else the index of its reason in
        :data:`PAYLOAD_REASONS` (not whole words, time base beyond int64 nanoseconds)."""
        length = np.asarray(length, np.int64)
        base = np.asarray(time_base, np.uint64)
        out = np.zeros(length.shape, np.int8)
        out[~self._time_base_ok(length, base)] = 2
        out[length % self.word_bytes != 0] = 1
        return out

    def _time_base_ok(self, length: np.ndarray, time_base: np.ndarray) -> np.ndarray:
        return time_base <= np.uint64(INT64_MAX - self.max_offset_ns)

    def check(self, payload: np.ndarray, time_base: int) -> None:
        """Raise DecodeError if one payload cannot be decoded (length, time base)."""
        base = int(time_base) if 0 <= int(time_base) < 1 << 64 else (1 << 64) - 1
        problem = int(self.problems(np.array([payload.size]), np.array([base], np.uint64))[0])
        if problem:
            raise DecodeError(f'{self.encoding} payload of {payload.size} bytes with time_base '
                              f'{int(time_base)}: {PAYLOAD_REASONS[problem]}',
                              f'{self.encoding}: {PAYLOAD_REASONS[problem]}')

    # ------------------------------------------------------------------ decoding

    def decode(self, payload: np.ndarray, *, time_base: int, width: int, height: int
               ) -> DecodedEvents:
        """Decode one payload (state carried over from the previous one)."""
        out = self.decode_packets([payload], [time_base], width=width, height=height)
        return DecodedEvents(out.x, out.y, out.t_ns, out.polarity, out.trigger_t_ns,
                             out.trigger_edge, out.outside)

    def decode_packets(self, payloads: Sequence[np.ndarray], time_bases: Sequence[int], *,
                       width: int, height: int) -> DecodedEvents:
        """Decode consecutive payloads of this stream; ``packet_counts`` says whose is what.

        Raises DecodeError (before decoding anything) if any payload fails :meth:`check`.
        """
        for payload, base in zip(payloads, time_bases):
            self.check(payload, base)
        if self._native is not None:
            n = len(payloads)
            return self.decode_run(list(payloads), np.arange(n, dtype=np.int64),
                                   np.zeros(n, np.int64),
                                   np.array([p.size for p in payloads], np.int64),
                                   np.array([int(b) for b in time_bases], np.uint64),
                                   width=width, height=height)
        return self._numpy_packets(list(payloads), [int(b) for b in time_bases], width, height)

    def decode_run(self, messages: Sequence, index: np.ndarray, offset: np.ndarray,
                   length: np.ndarray, time_base: np.ndarray, *, width: int, height: int,
                   batch: bool = False) -> 'DecodedEvents | DecodedBatch':
        """Decode payloads that lie inside messages (message ``index[k]``, from
        ``offset[k]``, ``length[k]`` bytes) without copying them out first.

        The payloads must have passed :meth:`problems`. With ``batch``, the events come
        as an :class:`~ibec3_ros.core.events.EventBatch` holds them (:class:`DecodedBatch`).
        """
        if self._native is None:
            payloads = [np.frombuffer(messages[i], np.uint8, count=n, offset=o)
                        for i, o, n in zip(index.tolist(), offset.tolist(), length.tolist())]
            out = self._numpy_packets(payloads, time_base.tolist(), width, height)
            return DecodedBatch.from_events(out) if batch else out
        state = np.array([self._get_state(name) for name in self._state_names] or [0],
                         np.int64)
        kernel = getattr(self._native, 'decode_' + self.encoding)
        try:
            result = kernel(messages, np.ascontiguousarray(index, np.int64),
                            np.ascontiguousarray(offset, np.int64),
                            np.ascontiguousarray(length, np.int64),
                            np.ascontiguousarray(time_base, np.uint64), state, int(width),
                            int(height), bool(batch))
        except OverflowError as err:
            raise DecodeError(str(err), str(err)) from None
        finally:
            for name, value in zip(self._state_names, state.tolist()):
                self._set_state(name, value)
        self.unknown_words += result.unknown
        n, n_trig = result.n, result.n_triggers
        x, y, t, p = result.x[:n], result.y[:n], result.t[:n], result.p[:n]
        triggers = result.trigger_t[:n_trig], result.trigger_edge[:n_trig]
        if batch:
            return DecodedBatch(x, y, t, p, result.t0, result.on, result.t_min, result.t_max,
                                result.outside, result.packet_counts, *triggers)
        return DecodedEvents(x, y, t, p, *triggers, result.outside, result.packet_counts)

    def _numpy_packets(self, payloads: list[np.ndarray], time_bases: list[int], width: int,
                       height: int) -> DecodedEvents:
        return _join([self._numpy_one(p, b, width, height) for p, b in zip(payloads, time_bases)])

    def _numpy_one(self, payload: np.ndarray, time_base: int, width: int, height: int
                   ) -> DecodedEvents:
        raise NotImplementedError

    def _get_state(self, name: str) -> int:
        return int(getattr(self, name))

    def _set_state(self, name: str, value: int) -> None:
        setattr(self, name, int(value))


PAYLOAD_REASONS = ('', 'payload is not whole words', 'time_base puts event times beyond int64 '
                   'nanoseconds')


def _join(parts: list[DecodedEvents]) -> DecodedEvents:
    """Concatenate the events of consecutive payloads, with their packet counts."""
    if not parts:
        return _empty_with_counts(0)
    counts = np.concatenate([p.packet_counts if p.packet_counts is not None
                             else np.array([len(p)], np.int64) for p in parts])
    if len(parts) == 1:
        p = parts[0]
        return DecodedEvents(p.x, p.y, p.t_ns, p.polarity, p.trigger_t_ns, p.trigger_edge,
                             p.outside, counts)
    cat = np.concatenate

    def joined(name):
        return cat([getattr(p, name) for p in parts])
    return DecodedEvents(joined('x'), joined('y'), joined('t_ns'), joined('polarity'),
                         joined('trigger_t_ns'), joined('trigger_edge'),
                         sum(p.outside for p in parts), counts)


def _empty_with_counts(packets: int) -> DecodedEvents:
    e = DecodedEvents.empty()
    return DecodedEvents(e.x, e.y, e.t_ns, e.polarity, e.trigger_t_ns, e.trigger_edge, 0,
                         np.zeros(packets, np.int64))


class _WordStateCodec(_Codec):
    """A 16-bit word stream decoder whose registers live in a :class:`_WordState`."""

    word_bytes = 2

    def __init__(self, native: bool | None = None) -> None:
        super().__init__(native)
        self.state = _WordState()

    def _get_state(self, name: str) -> int:
        if name.startswith('state.'):
            return int(getattr(self.state, name[6:]))
        return super()._get_state(name)

    def _set_state(self, name: str, value: int) -> None:
        if name.startswith('state.'):
            setattr(self.state, name[6:], int(value))
        else:
            super()._set_state(name, value)


def _encode_words(t_us: np.ndarray, address: np.ndarray, event: np.ndarray, *,
                  codes: tuple[int, int, int, int], address_after_time: bool) -> bytes:
    """16-bit word stream shared by libcaer_cmp and evt3.

    Per event: [TIME_HIGH] [TIME_LOW] [address] event word, where the time words are
    written when they change and the address word (x for libcaer_cmp, y for evt3) when
    it changes (and, with ``address_after_time``, after every time word).
    ``codes`` are the (TIME_HIGH, TIME_LOW, address, event) codes; ``address`` and
    ``event`` hold the words' 12-bit contents.
    """
    high = t_us >> 12
    new_high = np.concatenate([[True], high[1:] != high[:-1]])
    new_low = np.concatenate([[True], t_us[1:] != t_us[:-1]])
    new_addr = np.concatenate([[True], address[1:] != address[:-1]])
    if address_after_time:
        new_addr |= new_low
    counts = new_high.astype(int) + new_low.astype(int) + new_addr.astype(int) + 1
    out = np.zeros(int(counts.sum()), np.uint16)
    pos = np.cumsum(counts) - counts
    c_high, c_low, c_addr, c_event = codes
    out[pos[new_high]] = (c_high << 12) | high[new_high]
    pos = pos + new_high
    out[pos[new_low]] = (c_low << 12) | (t_us[new_low] & 0xFFF)
    pos = pos + new_low
    out[pos[new_addr]] = (c_addr << 12) | address[new_addr]
    pos = pos + new_addr
    out[pos] = (c_event << 12) | event
    return out.astype('<u2').tobytes()
