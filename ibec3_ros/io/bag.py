"""Reading and writing ROS 2 bags of event messages with rosbags.

A bag is a folder with ``metadata.yaml`` or a single ``.db3`` / ``.mcap`` file. Old
rosbag2 metadata with an empty ``storage_identifier`` (rosbags refuses it) is read
through its storage file directly. Messages are handled as raw CDR bytes and parsed
by :mod:`ibec3_ros.io.cdr`; no per-event Python objects are made.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
import heapq
import logging
from pathlib import Path
import queue
import shutil
import threading
from typing import Callable, Iterable, Iterator, TypeVar

import numpy as np
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.rosbag2.errors import WriterError

from ..core.events import EventBatch
from ..errors import BagError
from .cdr import DVS_EVENT_ARRAY, serialize_dvs_event_array, serialize_event_packet
from .codecs import encode_evt3, encode_libcaer, encode_libcaer_cmp, encode_mono
from .decode import EVENT_MESSAGE_TYPES, EventStreamDecoder, StreamCounters
from .msgdefs import typestore
from .salvage import salvage_bag

log = logging.getLogger(__name__)

__all__ = ['TopicInfo', 'open_bag', 'bag_topics', 'find_event_topic', 'iter_raw_messages',
           'iter_topics_messages',
           'iter_event_batches', 'summarize_topic', 'write_event_bag', 'TopicSummary',
           'IMAGE', 'iter_images', 'grey_image', 'topic_namespace']

IMAGE = 'sensor_msgs/msg/Image'


@dataclass(frozen=True)
class TopicInfo:
    name: str
    msgtype: str
    count: int


def _storage_files(folder: Path) -> list[Path]:
    return sorted([*folder.glob('*.mcap'), *folder.glob('*.db3')])


def open_bag(path: str | Path) -> Reader:
    """Open a bag folder or storage file; raises BagError with the reason otherwise."""
    p = Path(path).expanduser()
    if not p.exists():
        raise BagError(f'no bag at {p}')
    if p.is_file() and p.suffix not in ('.db3', '.mcap'):
        raise BagError(f'{p} is not a bag (expected a folder, a .db3 or an .mcap file)')
    candidates = [p]
    if p.is_dir():
        if not (p / 'metadata.yaml').exists():
            candidates = _storage_files(p)[:1]
        else:
            candidates = [p] + _storage_files(p)[:1]
        if not candidates:
            raise BagError(f'{p} is not a bag: it holds neither metadata.yaml nor a .db3 or '
                           '.mcap file')
    last_error: Exception | None = None
    for candidate in candidates:
        try:
            reader = Reader(candidate)
            reader.open()
            return reader
        except Exception as err:  # noqa: BLE001 - any failure of the parser: not a bag
            last_error = err
    # Cut short (no MCAP summary, a database shorter than its header says): what comes
    # before the damage can still be read.
    storage = [c for c in candidates if c.is_file()] or (
        _storage_files(p)[:1] if p.is_dir() else [])
    for candidate in storage:
        try:
            bag = salvage_bag(candidate)
        except (BagError, OSError):
            continue
        log.warning('%s', bag.damage)
        return bag
    raise BagError(f'cannot read bag {p}: {_describe(last_error)}')


def _describe(err: BaseException | None) -> str:
    text = str(err) if err is not None else ''
    return f'{type(err).__name__}: {text}' if err is not None and (
        not text or isinstance(err, (MemoryError, OverflowError))) else text or 'unknown error'


def bag_topics(reader: Reader) -> list[TopicInfo]:
    """Topics of an open bag."""
    return [TopicInfo(name, info.msgtype or '?', info.msgcount)
            for name, info in sorted(reader.topics.items())]


def find_event_topic(reader: Reader, topic: str | None = None) -> TopicInfo:
    """The event topic to use: ``topic`` if given, else the only event topic in the bag.

    Raises
    ------
    BagError
        Listing the topics and types found when there is no (or more than one) choice.
    """
    topics = bag_topics(reader)
    listing = ', '.join(f'{t.name} [{t.msgtype}]' for t in topics) or 'none'
    if topic is not None:
        for t in topics:
            if t.name == topic:
                if t.msgtype not in EVENT_MESSAGE_TYPES:
                    raise BagError(f'topic {topic} has type {t.msgtype}, not an event type '
                                   f'({", ".join(EVENT_MESSAGE_TYPES)})')
                return t
        raise BagError(f'no topic {topic} in the bag; topics: {listing}')
    events = [t for t in topics if t.msgtype in EVENT_MESSAGE_TYPES]
    if not events:
        raise BagError(f'no event topic ({", ".join(EVENT_MESSAGE_TYPES)}) in the bag; '
                       f'topics: {listing}')
    if len(events) > 1:
        raise BagError(f'several event topics; choose one with --topic: '
                       f'{", ".join(t.name for t in events)}')
    return events[0]


def iter_raw_messages(reader: Reader, topic: str, *, start_ns: int | None = None,
                      stop_ns: int | None = None, expected: int | None = None
                      ) -> Iterator[tuple[int, bytes]]:
    """(receive time ns, CDR bytes) of a topic, in bag order; with ``start_ns`` and
    ``stop_ns``, only the messages received in [start_ns, stop_ns).

    ``expected``: the number of messages the bag declares (its metadata or mcap
    statistics). rosbags writes mcap chunks without checksums, and a damaged chunk can
    end its messages early without an error; fewer messages than declared is then how
    the damage shows.

    Raises
    ------
    BagError
        The bag is corrupt (after the messages already yielded).
    """
    for _, timestamp, raw in iter_topics_messages(reader, [topic], start_ns=start_ns,
                                                  stop_ns=stop_ns, expected=expected):
        yield timestamp, raw


def iter_topics_messages(reader: Reader, topics: list[str], *, start_ns: int | None = None,
                         stop_ns: int | None = None, expected: int | None = None
                         ) -> Iterator[tuple[str, int, bytes]]:
    """(topic, receive time ns, CDR bytes) of several topics together, in bag order (as
    ``ros2 bag play`` sends them); as :func:`iter_raw_messages`, ``expected`` the
    number of messages of them all."""
    conns = [c for c in reader.connections if c.topic in topics]
    names = ', '.join(topics)
    count = 0
    try:
        for conn, timestamp, raw in reader.messages(connections=conns, start=start_ns,
                                                    stop=stop_ns):
            yield conn.topic, int(timestamp), raw
            count += 1
    except Exception as err:  # noqa: BLE001 - whatever the parser hits in a corrupt file
        raise BagError(f'the bag is corrupt after {count} messages of {names}: '
                       f'{_describe(err)}') from err
    if expected is not None and count < expected:
        raise BagError(f'the bag is corrupt: {count} of the {expected} messages of {names} '
                       'it declares could be read')


# Read ahead at most this many bytes of messages a chunk (and 128 messages): large
# packets (an HD sensor's) would otherwise hold hundreds of megabytes in the queue.
_CHUNK_BYTES = 8 << 20


def iter_event_batches(reader: Reader, topic: TopicInfo, *, width: int = 0, height: int = 0,
                       decoder: EventStreamDecoder | None = None, start_ns: int | None = None,
                       stop_ns: int | None = None) -> Iterator[EventBatch]:
    """Decoded event batches of an event topic (bad messages are counted, skipped); with
    ``start_ns`` and ``stop_ns``, of the messages received in [start_ns, stop_ns).

    The bag is read by a thread of its own while the messages already read are decoded
    (the compiled decoders release the GIL): reading and decoding share the two cores.
    """
    dec = decoder or EventStreamDecoder(topic.msgtype, width=width, height=height)
    whole = start_ns is None and stop_ns is None
    messages = iter_raw_messages(reader, topic.name, start_ns=start_ns, stop_ns=stop_ns,
                                 expected=topic.count if whole else None)
    # Many at a time: per-call costs are paid once per chunk. What was read before a
    # damage comes before the BagError, and is decoded.
    for chunk in read_ahead(messages, chunk=128, chunk_bytes=_CHUNK_BYTES,
                            size=lambda message: len(message[1])):
        yield from dec.decode_many([raw for _, raw in chunk])


_T = TypeVar('_T')


def read_ahead(items: Iterator[_T], *, chunk: int, depth: int = 4,
               chunk_bytes: int | None = None, size: Callable[[_T], int] | None = None
               ) -> Iterator[list[_T]]:
    """``items`` in lists of ``chunk`` (the last one shorter; with ``chunk_bytes``, a list
    also ends once ``size`` of its items adds up to that many), read by a thread of its
    own at most ``depth`` lists ahead of the consumer.

    An exception of ``items`` is raised here after the items that came before it. When
    the consumer stops early (``close``), the thread stops after its current item.
    """
    lists: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def put(entry) -> bool:
        while not stop.is_set():
            try:
                lists.put(entry, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def produce() -> None:
        part: list[_T] = []
        held = 0
        try:
            for item in items:
                part.append(item)
                if chunk_bytes is not None and size is not None:
                    held += size(item)
                if len(part) == chunk or (chunk_bytes is not None and held >= chunk_bytes):
                    if not put((part, None)):
                        return
                    part, held = [], 0
            put((part, None)) and put((None, None))
        except BaseException as err:  # noqa: BLE001 - handed to the consumer, raised there
            put((part, None)) and put((None, err))
        finally:
            close = getattr(items, 'close', None)
            if close is not None:
                close()

    thread = threading.Thread(target=produce, name='ibec3-bag-reader', daemon=True)
    thread.start()
    try:
        while True:
            part, err = lists.get()
            if part is None:
                if err is not None:
                    raise err
                return
            if part:
                yield part
    finally:
        stop.set()
        thread.join()


@dataclass
class TopicSummary:
    """What ``ibec3 info`` reports for one event topic."""

    topic: str
    msgtype: str
    encodings: list[str]
    packets: int
    events: int
    on_events: int
    off_events: int
    triggers: dict[int, int]
    width: int
    height: int
    duration_s: float
    event_rate_hz: float
    lost_packets: int
    bad_messages: int
    outside_sensor: int
    unknown_words: int
    seq_resets: int = 0
    size_changes: int = 0
    dropped_events: dict[str, int] = field(default_factory=dict)
    errors: dict[str, int] = field(default_factory=dict)
    read_error: str | None = None
    counters: StreamCounters = field(repr=False, default_factory=StreamCounters)

    def as_dict(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k != 'counters'}


def summarize_topic(reader: Reader, topic: TopicInfo) -> TopicSummary:
    """Decode a whole event topic and count everything.

    A corrupt bag gives the counts up to the corruption, with ``read_error`` set.
    """
    dec = EventStreamDecoder(topic.msgtype)
    read_error = None
    try:
        for _ in iter_event_batches(reader, topic, decoder=dec):
            pass
    except BagError as err:
        read_error = str(err)
    c = dec.counters
    duration = 0.0 if c.first_t_ns is None else (c.last_t_ns - c.first_t_ns) * 1e-9
    return TopicSummary(
        topic=topic.name, msgtype=topic.msgtype, encodings=sorted(c.encodings),
        packets=c.messages, events=c.events, on_events=c.on_events, off_events=c.off_events,
        triggers={int(k): int(v) for k, v in sorted(c.triggers.items())},
        width=dec.width, height=dec.height, duration_s=duration,
        event_rate_hz=c.events / duration if duration > 0 else 0.0,
        lost_packets=c.lost_packets, bad_messages=c.bad_messages,
        outside_sensor=c.outside_sensor, unknown_words=dec.unknown_words,
        seq_resets=c.seq_resets, size_changes=c.size_changes,
        dropped_events={k: int(v) for k, v in c.dropped_events.items() if v},
        errors=dict(c.errors), read_error=read_error, counters=c)


_ENCODERS = {'libcaer_cmp': encode_libcaer_cmp, 'libcaer': encode_libcaer, 'mono': encode_mono}


def _packets(events: EventBatch, rate_hz: float) -> Iterator[tuple[int, int, int]]:
    """(start, stop, end time ns) of consecutive packets of 1 / rate_hz seconds."""
    period = 1.0 / rate_hz
    if len(events) == 0:
        return
    edges = np.arange(0.0, events.t[-1] + period, period)
    idx = np.searchsorted(events.t, edges[1:], side='left')
    start = 0
    for k, stop in enumerate(idx):
        stop = int(stop) if k < len(idx) - 1 else len(events)
        if stop > start:
            yield start, stop, events.t0_ns + int(round(edges[k + 1] * 1e9))
        start = stop


def write_event_bag(path: str | Path, events: EventBatch | Mapping[str, EventBatch], *,
                    topic: str = '/dvs/events', msgtype: str = DVS_EVENT_ARRAY,
                    encoding: str = 'libcaer_cmp', rate_hz: float = 30.0,
                    frame_id: str = 'camera', storage: str = 'sqlite3',
                    overwrite: bool = False,
                    images: Mapping[str, Iterable[tuple[int, np.ndarray]]] | None = None
                    ) -> Path:
    """Write events as a ROS 2 bag of event messages, one message every 1 / rate_hz s.

    Parameters
    ----------
    path : path
        Bag folder to create.
    events : EventBatch, or mapping of topic to EventBatch
        One stream on ``topic``, or several (the cameras of a rig), their messages
        written in time order.
    topic : str
    msgtype : {'dvs_msgs/msg/EventArray', 'event_camera_msgs/msg/EventPacket'}
    encoding : {'libcaer_cmp', 'libcaer', 'mono', 'evt3'}
        Payload encoding of EventPacket messages.
    rate_hz : float
        Messages per second (receive time stamps = end of each packet).
    frame_id : str
        Of every message; with several streams, each topic's first name part (``/left/events``:
        ``left``) when it has one.
    storage : {'sqlite3', 'mcap'}
    images : mapping of topic to iterable of (stamp ns, (H, W) uint8 frame), optional
        Frames of frame cameras, as sensor_msgs/Image (mono8, header and receive stamps
        the frame's), in time order.
    """
    out = Path(path)
    if out.exists():
        if not overwrite:
            raise BagError(f'{out} exists')
        shutil.rmtree(out)
    if msgtype not in EVENT_MESSAGE_TYPES:
        raise BagError(f'unsupported message type {msgtype}')
    streams = dict(events) if isinstance(events, Mapping) else {topic: events}
    store = typestore()
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    try:
        writer = Writer(out, version=8, storage_plugin=plugin)
        writer.open()
    except (WriterError, OSError) as err:
        raise BagError(f'cannot create bag {out}: {err}') from err
    try:
        messages = []
        for name, batch in streams.items():
            conn = writer.add_connection(name, msgtype, typestore=store)
            frame = (topic_namespace(name) if len(streams) > 1 else None) or frame_id
            messages.append(_stream_messages(conn, batch, msgtype, encoding, rate_hz, frame))
        for name, frames in (images or {}).items():
            conn = writer.add_connection(name, IMAGE, typestore=store)
            messages.append(_image_messages(conn, frames, topic_namespace(name) or frame_id))
        for stamp, conn, raw in heapq.merge(*messages, key=lambda m: m[0]):
            writer.write(conn, stamp, raw)
    finally:
        writer.close()
    return out


def topic_namespace(topic: str) -> str | None:
    """The first name of a topic that has more than one (``/left/events``: ``left``)."""
    parts = [p for p in topic.split('/') if p]
    return parts[0] if len(parts) > 1 else None


def _image_messages(conn, frames: Iterable[tuple[int, np.ndarray]], frame_id: str
                    ) -> Iterator[tuple[int, object, bytes]]:
    """(stamp ns, connection, serialized sensor_msgs/Image) of grey frames."""
    store = typestore()
    Image = store.types[IMAGE]
    Header = store.types['std_msgs/msg/Header']
    Time = store.types['builtin_interfaces/msg/Time']
    for stamp, frame in frames:
        frame = np.ascontiguousarray(frame, dtype=np.uint8)
        msg = Image(header=Header(stamp=Time(sec=int(stamp // 10**9),
                                             nanosec=int(stamp % 10**9)), frame_id=frame_id),
                    height=frame.shape[0], width=frame.shape[1], encoding='mono8',
                    is_bigendian=0, step=frame.shape[1], data=frame.ravel())
        yield int(stamp), conn, bytes(store.serialize_cdr(msg, IMAGE))


def iter_images(reader: Reader, topic: str) -> Iterator[tuple[int, np.ndarray]]:
    """(header stamp ns, (H, W) uint8 grey frame) of a sensor_msgs/Image topic; frames of
    an encoding that is not grey or colour of 8 or 16 bits are counted and skipped
    (a warning names them).

    Raises
    ------
    BagError
        No such topic, or not of type sensor_msgs/msg/Image.
    """
    info = next((t for t in bag_topics(reader) if t.name == topic), None)
    if info is None or info.msgtype != IMAGE:
        listing = ', '.join(f'{t.name} [{t.msgtype}]' for t in bag_topics(reader)
                            if t.msgtype == IMAGE) or 'none'
        raise BagError(f'no {IMAGE} topic {topic} in the bag; image topics: {listing}')
    store = typestore()
    skipped = 0
    for _, raw in iter_raw_messages(reader, topic, expected=info.count):
        stamp_ns, grey = image_frame(store.deserialize_cdr(raw, IMAGE))
        if grey is None:
            skipped += 1
            continue
        yield stamp_ns, grey
    if skipped:
        log.warning('%s: %d frames of an unsupported encoding skipped', topic, skipped)


_CHANNELS = {'mono8': 1, '8UC1': 1, 'mono16': 1, '16UC1': 1, 'rgb8': 3, 'bgr8': 3,
             'rgba8': 4, 'bgra8': 4, '8UC3': 3}


def image_frame(msg) -> tuple[int, np.ndarray | None]:
    """(header stamp ns, (H, W) uint8 grey frame or None) of a sensor_msgs/Image, as
    rosbags or rclpy gives it (the same fields; :func:`grey_image`)."""
    grey = grey_image(msg.encoding, msg.height, msg.width, msg.step, bool(msg.is_bigendian),
                      np.asarray(msg.data, dtype=np.uint8))
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec, grey


def grey_image(encoding: str, height: int, width: int, step: int, bigendian: bool,
               data: np.ndarray) -> np.ndarray | None:
    """An Image message's pixels as (height, width) uint8 grey, or None for an encoding
    not handled here (Bayer, floats) or a buffer too short for its size."""
    channels = _CHANNELS.get(encoding)
    wide = encoding in ('mono16', '16UC1')
    depth = 2 if wide else 1
    if channels is None or step < width * channels * depth or data.size < step * height:
        return None
    rows = data[:step * height].reshape(height, step)[:, :width * channels * depth]
    if wide:
        values = rows.view('>u2' if bigendian else '<u2').reshape(height, width)
        return (values >> 8).astype(np.uint8)
    pixels = rows.reshape(height, width, channels)
    if channels == 1:
        return np.ascontiguousarray(pixels[:, :, 0])
    order = (2, 1, 0) if encoding.startswith('rgb') else (0, 1, 2)   # to b, g, r
    bgr = pixels[:, :, list(order)].astype(np.float32)
    return np.clip(bgr @ np.array([0.114, 0.587, 0.299], np.float32) + 0.5, 0,
                   255).astype(np.uint8)


def _stream_messages(conn, events: EventBatch, msgtype: str, encoding: str, rate_hz: float,
                     frame_id: str) -> Iterator[tuple[int, object, bytes]]:
    """(receive stamp ns, connection, serialized message) of one stream, in time order."""
    t_abs = events.t0_ns + np.round(events.t * 1e9).astype(np.int64)
    seq = 0
    for start, stop, stamp in _packets(events, rate_hz):
        x, y = events.x[start:stop], events.y[start:stop]
        t, p = t_abs[start:stop], events.p[start:stop] > 0
        if msgtype == DVS_EVENT_ARRAY:
            raw = serialize_dvs_event_array(stamp, frame_id, events.width, events.height,
                                            x, y, t, p)
        else:
            if encoding == 'evt3':
                time_base = 0
                payload = encode_evt3(x, y, t - events.t0_ns, p)
            else:
                time_base = int(t[0]) // 1000 * 1000
                payload = _ENCODERS[encoding](x, y, t, p, time_base=time_base)
            raw = serialize_event_packet(stamp, frame_id, events.width, events.height,
                                         seq, time_base, encoding, payload)
            seq += 1
        yield stamp, conn, raw
