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
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
import re
from typing import Iterator

import numpy as np

from ..core.events import EventBatch
from ..errors import DecodeError, RecordingError
from .codecs import Evt3Decoder

__all__ = ['RECORDING_KINDS', 'recording_kind', 'iter_recording', 'RecordingSummary',
           'summarize_recording', 'supported_kinds_text']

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
    if head.startswith(b'%') and _evt3_header(head + b'\n% end\n') is not None:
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


def _iter_aedat2(path: Path, chunk: int) -> Iterator[EventBatch]:
    raw = np.memmap(path, np.uint8, 'r')
    header, start = _header_lines(raw, b'#', path, crlf=True)
    if not header or not header[0].startswith('#!AER-DAT2'):
        raise RecordingError(f'{path}: not an AER-DAT2.0 file')
    n = (len(raw) - start) // 8
    words = np.ndarray((n, 2), '>u4', raw, start)
    layout, width, height = _aedat2_layout(header, words[:min(n, 1 << 20), 0])
    wraps = 0
    last = None
    for lo in range(0, n, chunk):
        a = words[lo:lo + chunk, 0].astype(np.uint32)
        t_us = words[lo:lo + chunk, 1].astype(np.int64)
        # jAER's 32-bit microsecond clock wraps every 71.6 minutes.
        jumps = np.diff(t_us, prepend=t_us[0] if last is None else last) < -(1 << 31)
        t_us += (wraps + np.cumsum(jumps)) << 32
        wraps += int(jumps.sum())
        last = int(words[lo + len(a) - 1, 1])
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
        t_ns = t_us[keep] * 1000
        inside = (x < width) & (y >= 0) & (y < height)
        batch = _batch(x[inside], y[inside], t_ns[inside], on[inside], width, height)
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


def _iter_aedat4(path: Path, chunk: int) -> Iterator[EventBatch]:
    try:
        import aedat
    except ImportError as err:   # pragma: no cover - installed by the set-up
        raise RecordingError('reading AEDAT4 needs the aedat package (pip install aedat)'
                             ) from err
    try:
        decoder = aedat.Decoder(str(path))
        streams = decoder.id_to_stream()
        events = sorted(k for k, s in streams.items() if s.get('type') == 'events')
        if not events:
            raise RecordingError(f'{path}: AEDAT4 without an event stream (streams: '
                                 f'{", ".join(s.get("type", "?") for s in streams.values())})')
        sid = events[0]
        width, height = int(streams[sid]['width']), int(streams[sid]['height'])
        parts, count = [], 0
        for packet in decoder:
            if packet.get('stream_id') != sid or 'events' not in packet:
                continue
            parts.append(packet['events'])
            count += len(packet['events'])
            if count >= chunk:
                batch = _aedat4_batch(parts, width, height)
                parts, count = [], 0
                if batch is not None:
                    yield batch
    except RuntimeError as err:   # the decoder's error for damaged files
        raise RecordingError(f'{path}: damaged AEDAT4 file: {err}') from err
    batch = _aedat4_batch(parts, width, height)
    if batch is not None:
        yield batch


def _aedat4_batch(parts, width, height) -> EventBatch | None:
    if not parts:
        return None
    ev = np.concatenate(parts)
    inside = (ev['x'] < width) & (ev['y'] < height)
    ev = ev[inside]
    return _batch(ev['x'], ev['y'], ev['t'].astype(np.int64) * 1000, ev['on'], width, height)


# ----------------------------------------------------------------------------- Prophesee


def _evt3_header(data: bytes) -> tuple[int, int, int] | None:
    """(width, height, header bytes) of a Prophesee RAW EVT 3.0 header, or None."""
    try:
        lines, end = _header_lines(data, b'%')
    except RecordingError:
        return None
    text = '\n'.join(lines).lower()
    if not re.search(r'evt ?3', text):
        return None
    width = re.search(r'width=(\d+)', text)
    height = re.search(r'height=(\d+)', text)
    if width and height:
        return int(width.group(1)), int(height.group(1)), end
    geometry = re.search(r'geometry\s+(\d+)x(\d+)', text)
    if geometry:
        return int(geometry.group(1)), int(geometry.group(2)), end
    return 0, 0, end


def _iter_evt3(path: Path, chunk: int, width: int, height: int) -> Iterator[EventBatch]:
    raw = np.memmap(path, np.uint8, 'r')
    head = _evt3_header(bytes(raw[:1 << 16]))
    if head is None:
        raise RecordingError(f'{path}: not a Prophesee EVT 3.0 RAW file')
    w, h, start = head
    width, height = width or w, height or h
    if not width or not height:
        raise RecordingError(f'{path}: the header gives no sensor size; set sensor_width '
                             'and sensor_height')
    decoder = Evt3Decoder()
    step = 2 * chunk
    stop = start + (len(raw) - start) // 2 * 2
    for lo in range(start, stop, step):
        try:
            ev = decoder.decode(raw[lo:min(lo + step, stop)], time_base=0, width=width,
                                height=height)
        except DecodeError as err:
            raise RecordingError(f'{path}: {err}') from err
        batch = _batch(ev.x, ev.y, ev.t_ns, ev.polarity, width, height)
        if batch is not None:
            yield batch


# ----------------------------------------------------------------------------- HDF5


def _iter_hdf5(path: Path, chunk: int, width: int, height: int) -> Iterator[EventBatch]:
    import h5py
    try:
        f = h5py.File(path, 'r')
    except OSError as err:
        raise RecordingError(f'{path}: unreadable HDF5 file: {err}') from err
    with f:
        group = f.get('events')
        if not isinstance(group, h5py.Group) or not all(k in group for k in 'xytp'):
            raise RecordingError(f'{path}: HDF5 without events/x, events/y, events/t, '
                                 f'events/p (top level: {", ".join(f.keys()) or "empty"})')
        x, y, t, p = (group[k] for k in 'xytp')
        n = t.shape[0]
        if not x.shape[0] == y.shape[0] == p.shape[0] == n:
            raise RecordingError(f'{path}: events/x, y, t, p differ in length')
        width = width or int(group.attrs.get('width', f.attrs.get('width', 0)))
        height = height or int(group.attrs.get('height', f.attrs.get('height', 0)))
        if not width or not height:
            # Coordinates only bound the sensor: a board that never reached the last column
            # makes it look smaller. Bounds are read a chunk at a time.
            xm = ym = 0
            for lo in range(0, n, chunk):
                xm = max(xm, int(np.max(x[lo:lo + chunk], initial=0)))
                ym = max(ym, int(np.max(y[lo:lo + chunk], initial=0)))
            width, height = width or xm + 1, height or ym + 1
        seconds = np.issubdtype(t.dtype, np.floating)
        offset_us = int(np.asarray(f['t_offset'])) if 't_offset' in f else 0
        for lo in range(0, n, chunk):
            tt = t[lo:lo + chunk]
            t_ns = (np.round(tt * 1e9).astype(np.int64) if seconds
                    else (tt.astype(np.int64) + offset_us) * 1000)
            xx = x[lo:lo + chunk].astype(np.int64)
            yy = y[lo:lo + chunk].astype(np.int64)
            inside = (xx >= 0) & (xx < width) & (yy >= 0) & (yy < height)
            on = p[lo:lo + chunk] > 0
            batch = _batch(xx[inside], yy[inside], t_ns[inside], on[inside], width, height)
            if batch is not None:
                yield batch


# ----------------------------------------------------------------------------- entry points


def iter_recording(path: str | Path, *, width: int = 0, height: int = 0,
                   chunk_events: int = CHUNK_EVENTS) -> Iterator[EventBatch]:
    """Event batches of a recording that is not a bag, in time order.

    Parameters
    ----------
    path : path
    width, height : int
        Sensor size where the file does not say it (evt3, HDF5); 0 = from the file.
    chunk_events : int
        Events per batch at most (memory stays bounded on large files).

    Raises
    ------
    RecordingError
        Unknown kind, a bag (read those with :mod:`ibec3_ros.io.bag`), or a damaged file.
    """
    p = Path(path).expanduser()
    kind = recording_kind(p)
    if kind == 'aedat2':
        return _iter_aedat2(p, chunk_events)
    if kind == 'aedat4':
        return _iter_aedat4(p, chunk_events)
    if kind == 'evt3':
        return _iter_evt3(p, chunk_events, width, height)
    if kind == 'hdf5':
        return _iter_hdf5(p, chunk_events, width, height)
    raise RecordingError(f'{p} is a ROS 2 bag: read it with ibec3_ros.io.bag')


@dataclass(frozen=True)
class RecordingSummary:
    """What ``ibec3 info`` reports for a recording that is not a bag."""

    path: str
    kind: str
    width: int
    height: int
    events: int
    on_events: int
    duration_s: float
    event_rate_hz: float

    def as_dict(self) -> dict:
        return dict(self.__dict__, description=RECORDING_KINDS[self.kind])


def summarize_recording(path: str | Path, *, width: int = 0, height: int = 0
                        ) -> RecordingSummary:
    """Read a whole recording and count its events."""
    kind = recording_kind(path)
    events = on = 0
    first = last = None
    w = h = 0
    for batch in iter_recording(path, width=width, height=height):
        events += len(batch)
        on += int(np.count_nonzero(batch.p > 0))
        t_ns = batch.t0_ns + np.round(batch.t[[0, -1]] * 1e9).astype(np.int64)
        first = int(t_ns[0]) if first is None else first
        last = int(t_ns[1])
        w, h = batch.width, batch.height
    duration = 0.0 if first is None else (last - first) * 1e-9
    return RecordingSummary(str(path), kind, w, h, events, on, duration,
                            events / duration if duration > 0 else 0.0)
