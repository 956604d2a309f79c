"""Event recordings that are not ROS 2 bags, recognized by their content.

Kinds (:data:`RECORDING_KINDS`):

- ``aedat2``: jAER AER-DAT2.0 (``.aedat``). ``#`` header lines, then big-endian pairs of
  uint32 address and uint32 timestamp (us). DVS128 addresses (15 bits): polarity bit 0
  (1 = ON), x bits 1-7, y bits 8-14, image x = 127 - x, y = 127 - y. DAVIS addresses
  (jAER's DAVIS240/346 layout): DVS events have bits 31 and 10 clear, y bits 22-30,
  x bits 12-21, polarity bit 11; jAER's y axis points up, so y = height - 1 - y. The
  chip comes from the header's ``AEChip`` line, or from the addresses.
- ``aedat4``: iniVation DV AEDAT 4.0 (``.aedat4``), read with the ``aedat`` package; the
  first event stream is used, frames and IMU are skipped.
- ``evt3``: Prophesee RAW with EVT 3.0 words (``.raw``): ``%`` header lines (the sensor
  size from ``format ...;height=H;width=W`` or ``geometry WxH``), then 16-bit words,
  decoded by the same :class:`~ibec3_ros.io.codecs.Evt3Decoder` as bag packets.
- ``hdf5``: HDF5 with ``events/x``, ``events/y``, ``events/t``, ``events/p`` (e2calib,
  RPG/DSEC). Integer ``t`` is microseconds (plus a root ``t_offset`` where present),
  floating-point ``t`` seconds; ``p`` is 0/1 or -1/+1. The sensor size comes from
  ``width``/``height`` attributes, the configuration, or the largest coordinates.

ROS 2 bags are read by :mod:`ibec3_ros.io.bag`; :func:`recording_kind` recognizes them
too (``rosbag2``), so that a caller can send every input to the right reader. Readers
yield :class:`~ibec3_ros.core.events.EventBatch` chunks in time order; nothing loops
over events in Python.

One contract for every reader: it yields batches, or raises a
:class:`~ibec3_ros.errors.RecordingError` naming the file, where and what is wrong (a
third-party decoder's failure, a Rust panic of ``aedat`` among them, is turned into one
at the reader's boundary). What enters is checked before it is used: sensor sizes
against :data:`~ibec3_ros.config.MAX_SENSOR_SIDE` and the format's limits before
anything is allocated, declared lengths against what the file holds, times for being
finite and within int64 nanoseconds. Events that cannot be used are left out and
counted by reason in a :class:`ReadReport` (``bad_time``, ``time_spike``: a lone event
whose time is far from both its neighbours' in the file, ``outside_sensor``), forward
jumps of the clock are counted (the windows skip them), and damage that ends a file
early (a cut record, a header end without its newline) is read up to where it starts
and said, with its byte position.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
import re
from typing import Iterator

import numpy as np

from ..config import MAX_SENSOR_SIDE
from ..core.events import EventBatch
from ..errors import DecodeError, RecordingError
from .codecs import Evt3Decoder

__all__ = ['RECORDING_KINDS', 'recording_kind', 'iter_recording', 'RecordingSummary',
           'summarize_recording', 'supported_kinds_text', 'ReadReport']

RECORDING_KINDS: dict[str, str] = {
    'rosbag2': 'ROS 2 bag (folder, .db3 or .mcap)',
    'aedat2': 'jAER AER-DAT2.0 (.aedat; DVS128, DAVIS240, DAVIS346)',
    'aedat4': 'iniVation DV AEDAT4 (.aedat4)',
    'evt3': 'Prophesee RAW EVT 3.0 (.raw)',
    'hdf5': 'HDF5 with events/x, y, t, p (.h5, .hdf5)',
}

_MAGIC = {b'SQLite format 3\x00': 'rosbag2', b'\x89MCAP0\r\n': 'rosbag2',
          b'#!AER-DAT4': 'aedat4', b'#!AER-DAT2': 'aedat2',
          b'\x89HDF\r\n\x1a\n': 'hdf5'}
CHUNK_EVENTS = 1 << 21   # events per yielded batch (bounded memory on large files)
# jAER chip class -> sensor size of its DAVIS address layout.
_DAVIS_SIZES = {'DAVIS346': (346, 260), 'DAVIS240': (240, 180), 'DAVIS128': (128, 128),
                'DAVIS208': (208, 192), 'DAVIS640': (640, 480)}


# Times beyond this many nanoseconds from 0 do not fit int64 (a few hundred years).
_INT64_NS = (1 << 63) - 1
# A lone event this far (ns) from both its neighbours in the file, which are this close to
# each other, is a damaged time stamp (a sensor fires thousands of events a second).
_SPIKE_NS = 1_000_000_000
# A forward jump of the clock longer than this (ns) is counted (the recording paused, or
# its times are damaged from there on); the windows skip it either way.
_JUMP_NS = 10_000_000_000


@dataclass
class ReadReport:
    """What a reader left out of a recording, and where the file is damaged.

    Attributes
    ----------
    dropped : Counter
        Events left out, by reason: ``bad_time`` (not finite, negative, beyond int64
        nanoseconds), ``time_spike`` (a lone event far from both neighbours in time),
        ``outside_sensor``.
    time_jumps : int
        Forward jumps of the clock of more than 10 s between consecutive events.
    jumped_s : float
        Their total length, seconds (not part of the recording's duration).
    damage : list of str
        Damage that ended the file early or was worked around, with byte positions.
    cut : bool
        The file ends early (in a cut record): it could not be read to its end.
    """

    dropped: Counter = field(default_factory=Counter)
    time_jumps: int = 0
    jumped_s: float = 0.0
    damage: list = field(default_factory=list)
    cut: bool = False

    def as_dict(self) -> dict:
        return {'dropped_events': {k: int(v) for k, v in sorted(self.dropped.items()) if v},
                'time_jumps': self.time_jumps, 'jumped_s': round(self.jumped_s, 6),
                'damage': list(self.damage), 'cut': self.cut}


def _sensor_size(width, height, path, what: str, limit: int = MAX_SENSOR_SIDE
                 ) -> tuple[int, int]:
    """A sensor size read from a file, checked before anything is allocated for it."""
    values = []
    for name, value in (('width', width), ('height', height)):
        try:
            number = float(np.asarray(value).item())
        except (TypeError, ValueError, OverflowError):
            raise RecordingError(f'{path}: {what} gives the {name} as {value!r}, not a '
                                 'number') from None
        if not np.isfinite(number) or number != int(number) or not 1 <= number <= limit:
            raise RecordingError(f'{path}: {what} gives a sensor {name} of {value!r}; a '
                                 f'sensor is 1 to {limit} pixels per side')
        values.append(int(number))
    return values[0], values[1]


class _EventChecker:
    """Checks a reader's events in file order, chunk by chunk, and makes their batches.

    Left out and counted in the report: events without a usable time (``valid`` false),
    events outside the sensor, and lone events whose time is far from both neighbours'
    (a damaged time stamp). The last event of each chunk waits for the next chunk, so
    that it has both its neighbours too.
    """

    def __init__(self, width: int, height: int, report: ReadReport) -> None:
        self.width, self.height = width, height
        self.report = report
        self._held = None          # the previous chunk's last event: (x, y, t_ns, on)
        self._before = None        # the time of the kept event before it

    def batch(self, x, y, t_ns, on, valid=None) -> EventBatch | None:
        """The events of one chunk (and the one held from before) that are usable."""
        x = np.asarray(x, np.int64)
        y = np.asarray(y, np.int64)
        t_ns = np.asarray(t_ns, np.int64)
        on = np.asarray(on, bool)
        if valid is not None:
            bad = ~np.asarray(valid, bool)
            if bad.any():
                self.report.dropped['bad_time'] += int(bad.sum())
                x, y, t_ns, on = x[~bad], y[~bad], t_ns[~bad], on[~bad]
        inside = (x >= 0) & (x < self.width) & (y >= 0) & (y < self.height)
        if not inside.all():
            self.report.dropped['outside_sensor'] += int((~inside).sum())
            x, y, t_ns, on = x[inside], y[inside], t_ns[inside], on[inside]
        if self._held is not None:
            hx, hy, ht, hon = self._held
            x, y = np.append(hx, x), np.append(hy, y)
            t_ns, on = np.append(ht, t_ns), np.append(hon, on)
            self._held = None
        if not len(t_ns):
            return None
        self._held = (x[-1:], y[-1:], t_ns[-1:], on[-1:])
        return self._emit(x[:-1], y[:-1], t_ns[:-1], on[:-1], t_ns[-1])

    def finish(self) -> EventBatch | None:
        """The held last event of the recording."""
        if self._held is None:
            return None
        held, self._held = self._held, None
        return self._emit(*held, None)

    def _emit(self, x, y, t_ns, on, after) -> EventBatch | None:
        if not len(t_ns):
            return None
        with np.errstate(over='ignore'):
            prev = np.empty_like(t_ns)
            prev[1:] = t_ns[:-1]
            prev[0] = t_ns[0] if self._before is None else self._before
            nxt = np.empty_like(t_ns)
            nxt[:-1] = t_ns[1:]
            nxt[-1] = t_ns[-1] if after is None else after
            far_prev = np.abs(t_ns - prev) > _SPIKE_NS
            far_next = np.abs(nxt - t_ns) > _SPIKE_NS
            close = np.abs(nxt - prev) <= _SPIKE_NS
        spike = far_prev & far_next & close
        if spike.any():
            self.report.dropped['time_spike'] += int(spike.sum())
            x, y, t_ns, on = x[~spike], y[~spike], t_ns[~spike], on[~spike]
            if not len(t_ns):
                return None
        steps = np.diff(t_ns, prepend=t_ns[0] if self._before is None else self._before)
        jumps = steps > _JUMP_NS
        if jumps.any():
            self.report.time_jumps += int(jumps.sum())
            self.report.jumped_s += float(steps[jumps].sum()) * 1e-9
        self._before = int(t_ns[-1])
        return _batch(x, y, t_ns, on, self.width, self.height)


def supported_kinds_text() -> str:
    return '; '.join(RECORDING_KINDS.values())


def recording_kind(path: str | Path) -> str:
    """The kind of recording at ``path`` (a key of :data:`RECORDING_KINDS`), from its
    content, not its name.

    Raises
    ------
    RecordingError
        No such file, or none of the supported kinds (the message lists them).
    """
    p = Path(path).expanduser()
    if p.is_dir():
        if (p / 'metadata.yaml').exists() or any(p.glob('*.db3')) or any(p.glob('*.mcap')):
            return 'rosbag2'
        raise RecordingError(f'{p} is a folder but not a ROS 2 bag: it holds neither '
                             'metadata.yaml nor a .db3 or .mcap file; supported inputs: '
                             f'{supported_kinds_text()}')
    if not p.exists():
        raise RecordingError(f'no bag or recording at {p}')
    try:
        with open(p, 'rb') as f:
            head = f.read(4096)
    except OSError as err:
        raise RecordingError(f'cannot read {p}: {err.strerror or err}') from err
    for magic, kind in _MAGIC.items():
        if head.startswith(magic):
            return kind
    if head.startswith(b'%') and _evt3_header(head + b'\n% end\n', p) is not None:
        return 'evt3'
    raise RecordingError(f'{p}: not a recording of a supported kind (begins with '
                         f'{head[:16]!r}); supported inputs: {supported_kinds_text()}')


_TEXT = frozenset(range(0x20, 0x7F)) | {0x09, 0x0D}


def _header_lines(data: bytes | np.ndarray, marker: bytes, path: Path | str = 'the file',
                  *, crlf: bool = False) -> tuple[list[str], int]:
    """Lines that start with ``marker`` at the start of ``data``, and where they end.

    A header line is text (printable ASCII) up to its end of line (``crlf``: "\\r\\n", as
    jAER writes them). Binary data may begin with the marker byte too (a DAVIS address
    whose top byte is 0x23, '#'): a "line" that is not text, or (``crlf``) ends without
    "\\r", is where the data begins.
    """
    pos = 0
    lines = []
    view = memoryview(data)
    while pos < len(view) and bytes(view[pos:pos + 1]) == marker:
        chunk = bytes(view[pos:pos + 4096])
        end = chunk.find(b'\n')
        line = chunk if end < 0 else chunk[:end]
        if not set(line) <= _TEXT or (crlf and end >= 0 and not line.endswith(b'\r')):
            break
        if end < 0:
            raise RecordingError(f'{path}: a header line longer than 4096 bytes or without an '
                                 'end of line (a damaged file?)')
        lines.append(line.decode('ascii').rstrip('\r'))
        pos += end + 1
        if lines[-1] == '% end':    # Prophesee's last header line: data follows
            break
    return lines, pos


# ----------------------------------------------------------------------------- jAER


def _aedat2_layout(header: list[str], address: np.ndarray) -> tuple[str, int, int]:
    chip = next((line.split(':', 1)[1].strip() for line in header
                 if line.lstrip('# ').startswith('AEChip')), '')
    for name, size in _DAVIS_SIZES.items():
        if name in chip.upper():
            return 'davis', *size
    if 'DVS128' in chip.upper() or not len(address) or int(address.max()) < (1 << 15):
        return 'dvs128', 128, 128
    # DAVIS addresses without a chip line: the smallest DAVIS sensor that holds them.
    dvs = address[(address & 0x80000400) == 0]
    xm = int(((dvs >> 12) & 0x3FF).max(initial=0))
    ym = int(((dvs >> 22) & 0x1FF).max(initial=0))
    for w, h in sorted(_DAVIS_SIZES.values(), key=lambda s: s[0] * s[1]):
        if xm < w and ym < h:
            return 'davis', w, h
    raise RecordingError(f'jAER addresses up to x {xm}, y {ym} fit no known DAVIS sensor')


def _iter_aedat2(path: Path, chunk: int, report: ReadReport) -> Iterator[EventBatch]:
    raw = np.memmap(path, np.uint8, 'r')
    header, start = _header_lines(raw, b'#', path, crlf=True)
    if not header or not header[0].startswith('#!AER-DAT2'):
        raise RecordingError(f'{path}: not an AER-DAT2.0 file')
    n = (len(raw) - start) // 8
    cut = (len(raw) - start) % 8
    if cut:
        report.cut = True
        report.damage.append(f'the file ends in a cut record: its last {cut} bytes (from '
                             f'byte {start + 8 * n}) are left out')
    words = np.ndarray((n, 2), '>u4', raw, start)
    layout, width, height = _aedat2_layout(header, words[:min(n, 1 << 20), 0])
    checker = _EventChecker(width, height, report)
    last_raw = None
    last_us = 0
    for lo in range(0, n, chunk):
        a = words[lo:lo + chunk, 0].astype(np.uint32)
        stamps = words[lo:lo + chunk, 1].astype(np.uint32)
        # jAER's 32-bit microsecond clock wraps every 71.6 minutes: each step is the
        # signed 32-bit difference, so a wrap is a small step forward (and a damaged
        # time stamp a lone step out and back, which the checker leaves out).
        previous = np.empty_like(stamps)
        previous[1:] = stamps[:-1]
        previous[0] = stamps[0] if last_raw is None else last_raw
        steps = (stamps - previous).astype(np.int32).astype(np.int64)
        t_us = (stamps[0] if last_raw is None else last_us) + np.cumsum(steps)
        last_raw, last_us = stamps[-1], int(t_us[-1])
        if layout == 'dvs128':
            keep = slice(None)
            x = 127 - ((a >> 1) & 0x7F)
            y = 127 - ((a >> 8) & 0x7F)
            on = (a & 1).astype(bool)
        else:
            keep = (a & 0x80000400) == 0
            a = a[keep]
            x = (a >> 12) & 0x3FF
            y = height - 1 - ((a >> 22) & 0x1FF).astype(np.int64)
            on = ((a >> 11) & 1).astype(bool)
        t = t_us[keep]
        batch = checker.batch(x, y, t * 1000, on, valid=t >= 0)
        if batch is not None:
            yield batch
    batch = checker.finish()
    if batch is not None:
        yield batch


def _batch(x, y, t_ns, on, width, height) -> EventBatch | None:
    """An EventBatch of one chunk (times from its first event), sorted by time when it is
    not (a stable sort)."""
    if not len(t_ns):
        return None
    if np.any(np.diff(t_ns) < 0):
        order = np.argsort(t_ns, kind='stable')
        x, y, t_ns, on = x[order], y[order], t_ns[order], on[order]
    return EventBatch.from_arrays(x, y, t_ns, on, width=width, height=height,
                                  check=False)


# ----------------------------------------------------------------------------- AEDAT4


def _iter_aedat4(path: Path, chunk: int, report: ReadReport) -> Iterator[EventBatch]:
    try:
        import aedat
    except ImportError as err:   # pragma: no cover - installed by the set-up
        raise RecordingError('reading AEDAT4 needs the aedat package (pip install aedat)'
                             ) from err
    packets = 0
    try:
        decoder = aedat.Decoder(str(path))
        streams = decoder.id_to_stream()
        events = sorted(k for k, s in streams.items() if s.get('type') == 'events')
        if not events:
            raise RecordingError(f'{path}: AEDAT4 without an event stream (streams: '
                                 f'{", ".join(s.get("type", "?") for s in streams.values())})')
        sid = events[0]
        width, height = _sensor_size(streams[sid].get('width'), streams[sid].get('height'),
                                     path, 'its event stream')
        checker = _EventChecker(width, height, report)
        parts, count = [], 0
        for packet in decoder:
            packets += 1
            if packet.get('stream_id') != sid or 'events' not in packet:
                continue
            parts.append(packet['events'])
            count += len(packet['events'])
            if count >= chunk:
                batch = _aedat4_batch(parts, checker)
                parts, count = [], 0
                if batch is not None:
                    yield batch
    except (RecordingError, GeneratorExit, KeyboardInterrupt, SystemExit):
        raise
    except BaseException as err:   # noqa: BLE001 - the decoder's errors, and its panics
        # A Rust panic in aedat surfaces as pyo3_runtime.PanicException, a BaseException.
        raise RecordingError(f'{path}: damaged AEDAT4 file (after {packets} packets): '
                             f'{type(err).__name__}: {err}') from err
    for batch in (_aedat4_batch(parts, checker), checker.finish()):
        if batch is not None:
            yield batch


def _aedat4_batch(parts, checker: _EventChecker) -> EventBatch | None:
    if not parts:
        return None
    ev = np.concatenate(parts)
    t_us = ev['t'].astype(np.int64)
    valid = (t_us >= 0) & (t_us <= _INT64_NS // 1000)
    return checker.batch(ev['x'], ev['y'], np.where(valid, t_us, 0) * 1000, ev['on'], valid)


# ----------------------------------------------------------------------------- Prophesee


def _evt3_header(data: bytes, path: Path | str = 'the file'
                 ) -> tuple[int, int, int, str | None] | None:
    """(width, height, header bytes, damage note or None) of a Prophesee RAW EVT 3.0
    header (width and height 0 when it gives none), or None if it is not one."""
    try:
        lines, end = _header_lines(data, b'%')
    except RecordingError:
        return None
    note = None
    if not lines or lines[-1] != '% end':
        # A '% end' whose end of line is missing: the data begins right after it.
        tail = bytes(data[end:end + 5])
        if tail == b'% end':
            note = (f'the header\'s "% end" at byte {end} has no end of line: the data is '
                    f'taken to begin at byte {end + 5}')
            lines, end = lines + ['% end'], end + 5
    text = '\n'.join(lines).lower()
    if not re.search(r'evt ?3', text):
        return None
    width = re.search(r'width=(\d+)', text)
    height = re.search(r'height=(\d+)', text)
    geometry = re.search(r'geometry\s+(\d+)x(\d+)', text)
    if width and height:
        w, h = width.group(1), height.group(1)
    elif geometry:
        w, h = geometry.group(1), geometry.group(2)
    else:
        return 0, 0, end, note
    # EVT 3.0 addresses are 11 bits: at most 2048 pixels per side.
    w, h = _sensor_size(w if len(w) < 12 else 'a ' + str(len(w)) + '-digit number',
                        h if len(h) < 12 else 'a ' + str(len(h)) + '-digit number',
                        path, 'the header', limit=min(MAX_SENSOR_SIDE, 2048))
    return w, h, end, note


def _iter_evt3(path: Path, chunk: int, width: int, height: int, report: ReadReport
               ) -> Iterator[EventBatch]:
    raw = np.memmap(path, np.uint8, 'r')
    head = _evt3_header(bytes(raw[:1 << 16]), path)
    if head is None:
        raise RecordingError(f'{path}: not a Prophesee EVT 3.0 RAW file')
    w, h, start, note = head
    if note:
        report.damage.append(note)
    width, height = width or w, height or h
    if not width or not height:
        raise RecordingError(f'{path}: the header gives no sensor size; set sensor_width '
                             'and sensor_height')
    if (len(raw) - start) % 2:
        report.cut = True
        report.damage.append(f'the file ends in a cut 16-bit word at byte {len(raw) - 1}: '
                             'it is left out')
    decoder = Evt3Decoder()
    checker = _EventChecker(width, height, report)
    step = 2 * chunk
    stop = start + (len(raw) - start) // 2 * 2
    for lo in range(start, stop, step):
        try:
            ev = decoder.decode(raw[lo:min(lo + step, stop)], time_base=0, width=width,
                                height=height)
        except DecodeError as err:
            raise RecordingError(f'{path}: {err} (in the words from byte {lo})') from err
        batch = checker.batch(ev.x, ev.y, ev.t_ns, ev.polarity)
        if batch is not None:
            yield batch
    batch = checker.finish()
    if batch is not None:
        yield batch


# ----------------------------------------------------------------------------- HDF5

# h5py's and HDF5's failures on damaged files and wrong layouts, turned into RecordingError.
_H5_ERRORS = (KeyError, RuntimeError, OSError, TypeError, ValueError, AttributeError,
              IndexError, OverflowError)


def _h5_vector(group, name: str, path: Path):
    """events/<name>: a 1-D numeric dataset whose declared length the file holds."""
    import h5py
    item = group.get(name)
    if not isinstance(item, h5py.Dataset):
        raise RecordingError(f'{path}: events/{name} is not a dataset '
                             f'({type(item).__name__ if item is not None else "missing"})')
    if item.ndim != 1:
        raise RecordingError(f'{path}: events/{name} has shape {item.shape}, not a 1-D '
                             'array of events')
    if item.dtype.kind not in 'biuf':
        raise RecordingError(f'{path}: events/{name} holds {item.dtype}, not numbers')
    n = item.shape[0]
    if item.chunks is not None and n:
        per_chunk = int(np.prod(item.chunks))
        stored = item.id.get_num_chunks() * per_chunk
        if stored < n:
            raise RecordingError(f'{path}: events/{name} declares {n} events but stores at '
                                 f'most {stored} (the rest would be fill values)')
    elif n and item.id.get_storage_size() < n * item.dtype.itemsize:
        raise RecordingError(f'{path}: events/{name} declares {n} events but the file holds '
                             f'{item.id.get_storage_size()} bytes of them')
    return item


def _h5_scalar(value, what: str, path: Path) -> float:
    try:
        array = np.asarray(value)
        if array.size != 1 or array.dtype.kind not in 'biuf':
            raise ValueError
        number = float(array.reshape(-1)[0])
    except (TypeError, ValueError, OverflowError):
        raise RecordingError(f'{path}: {what} is {value!r}, not a number') from None
    if not np.isfinite(number):
        raise RecordingError(f'{path}: {what} is {number}')
    return number


def _iter_hdf5(path: Path, chunk: int, width: int, height: int, report: ReadReport
               ) -> Iterator[EventBatch]:
    import h5py
    try:
        f = h5py.File(path, 'r')
    except _H5_ERRORS as err:
        raise RecordingError(f'{path}: unreadable HDF5 file: {err}') from err
    lo = 0
    try:
        with f:
            group = f.get('events')
            if not isinstance(group, h5py.Group) or not all(k in group for k in 'xytp'):
                raise RecordingError(f'{path}: HDF5 without events/x, events/y, events/t, '
                                     f'events/p (top level: '
                                     f'{", ".join(f.keys()) or "empty"})')
            x, y, t, p = (_h5_vector(group, k, path) for k in 'xytp')
            n = t.shape[0]
            if not x.shape[0] == y.shape[0] == p.shape[0] == n:
                raise RecordingError(f'{path}: events/x, y, t, p differ in length')
            attrs = {k: group.attrs.get(k, f.attrs.get(k)) for k in ('width', 'height')}
            if not width and attrs['width'] is not None:
                width = int(_h5_scalar(attrs['width'], 'the width attribute', path))
            if not height and attrs['height'] is not None:
                height = int(_h5_scalar(attrs['height'], 'the height attribute', path))
            if not width or not height:
                # Coordinates only bound the sensor: a board that never reached the last
                # column makes it look smaller. Bounds are read a chunk at a time.
                xm = ym = 0
                for k in range(0, n, chunk):
                    xm = max(xm, int(np.max(x[k:k + chunk], initial=0)))
                    ym = max(ym, int(np.max(y[k:k + chunk], initial=0)))
                width, height = width or xm + 1, height or ym + 1
                what = 'its largest coordinates'
            else:
                what = 'its width and height attributes (or the configuration)'
            width, height = _sensor_size(width, height, path, what)
            seconds = t.dtype.kind == 'f'
            offset_us = 0
            if 't_offset' in f:
                item = f['t_offset']
                value = item[()] if isinstance(item, h5py.Dataset) else item
                offset_us = _h5_scalar(value, 't_offset', path)
                if abs(offset_us) > _INT64_NS // 2000:
                    raise RecordingError(f'{path}: t_offset {offset_us} us is beyond int64 '
                                         'nanoseconds')
                offset_us = int(offset_us)
            checker = _EventChecker(width, height, report)
            for lo in range(0, n, chunk):
                tt = t[lo:lo + chunk]
                if seconds:
                    tt = tt.astype(np.float64)
                    valid = np.isfinite(tt) & (tt >= 0) & (tt < _INT64_NS * 1e-9 * 0.99)
                    t_ns = np.round(np.where(valid, tt, 0) * 1e9).astype(np.int64)
                else:
                    if tt.dtype.kind == 'u' and tt.dtype.itemsize == 8:
                        tt = np.minimum(tt, np.uint64(_INT64_NS))
                    tt = tt.astype(np.int64)
                    limit = _INT64_NS // 1000 - abs(offset_us)
                    in_range = (tt >= -limit) & (tt <= limit)
                    tt = np.where(in_range, tt, 0)
                    valid = in_range & (tt + offset_us >= 0)
                    t_ns = (np.where(valid, tt, 0) + offset_us) * 1000
                xx = x[lo:lo + chunk].astype(np.int64) if x.dtype.kind != 'f' else \
                    _integral(x[lo:lo + chunk])
                yy = y[lo:lo + chunk].astype(np.int64) if y.dtype.kind != 'f' else \
                    _integral(y[lo:lo + chunk])
                on = p[lo:lo + chunk] > 0
                batch = checker.batch(xx, yy, t_ns, on, valid)
                if batch is not None:
                    yield batch
            batch = checker.finish()
            if batch is not None:
                yield batch
    except _H5_ERRORS as err:
        raise RecordingError(f'{path}: damaged HDF5 file (at event {lo}): '
                             f'{type(err).__name__}: {err}') from err


def _integral(values: np.ndarray) -> np.ndarray:
    """Float coordinates as integers; NaN, infinite or huge ones as -1 (outside)."""
    values = np.asarray(values, np.float64)
    ok = np.isfinite(values) & (np.abs(values) < 1e9)
    return np.where(ok, np.floor(np.where(ok, values, 0)), -1).astype(np.int64)


# ----------------------------------------------------------------------------- entry points


def iter_recording(path: str | Path, *, width: int = 0, height: int = 0,
                   chunk_events: int = CHUNK_EVENTS, report: ReadReport | None = None
                   ) -> Iterator[EventBatch]:
    """Event batches of a recording that is not a bag, in time order.

    Parameters
    ----------
    path : path
    width, height : int
        Sensor size where the file does not say it (evt3, HDF5); 0 = from the file.
    chunk_events : int
        Events per batch at most (memory stays bounded on large files).
    report : ReadReport, optional
        Filled with the events left out, the clock's jumps and the damage found.

    Raises
    ------
    RecordingError
        Unknown kind, a bag (read those with :mod:`ibec3_ros.io.bag`), or a damaged file
        (after the batches read before the damage).
    """
    p = Path(path).expanduser()
    kind = recording_kind(p)
    report = report if report is not None else ReadReport()
    if kind == 'aedat2':
        return _iter_aedat2(p, chunk_events, report)
    if kind == 'aedat4':
        return _iter_aedat4(p, chunk_events, report)
    if kind == 'evt3':
        return _iter_evt3(p, chunk_events, width, height, report)
    if kind == 'hdf5':
        return _iter_hdf5(p, chunk_events, width, height, report)
    raise RecordingError(f'{p} is a ROS 2 bag: read it with ibec3_ros.io.bag')


@dataclass(frozen=True)
class RecordingSummary:
    """What ``ibec3 info`` reports for a recording that is not a bag.

    ``duration_s`` leaves out the clock's jumps of more than 10 s (``report``); the
    event rate is over it.
    """

    path: str
    kind: str
    width: int
    height: int
    events: int
    on_events: int
    duration_s: float
    event_rate_hz: float
    report: ReadReport = field(default_factory=ReadReport)

    def as_dict(self) -> dict:
        out = {k: v for k, v in self.__dict__.items() if k != 'report'}
        return dict(out, **self.report.as_dict(), description=RECORDING_KINDS[self.kind])


def summarize_recording(path: str | Path, *, width: int = 0, height: int = 0
                        ) -> RecordingSummary:
    """Read a whole recording and count its events."""
    kind = recording_kind(path)
    events = on = 0
    first = last = None
    w = h = 0
    report = ReadReport()
    for batch in iter_recording(path, width=width, height=height, report=report):
        events += len(batch)
        on += int(np.count_nonzero(batch.p > 0))
        t_ns = batch.t0_ns + np.round(batch.t[[0, -1]] * 1e9).astype(np.int64)
        first = int(t_ns[0]) if first is None else first
        last = int(t_ns[1])
        w, h = batch.width, batch.height
    duration = 0.0 if first is None else max(0.0, (last - first) * 1e-9 - report.jumped_s)
    return RecordingSummary(str(path), kind, w, h, events, on, duration,
                            events / duration if duration > 0 else 0.0, report)
