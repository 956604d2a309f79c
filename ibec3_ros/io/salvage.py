"""Reading a damaged bag up to where the damage starts.

rosbags opens a bag by its index: an MCAP file's summary at its end, a SQLite database's
page count in its header. A bag cut short (a recording stopped by a crash, a partial
copy) has neither, and rosbags refuses it whole. Here, the part before the damage is
read all the same:

- MCAP: record by record from the start with the ``mcap`` package's
  :class:`~mcap.stream_reader.StreamReader` (which needs no summary), up to the first
  record that is cut or unreadable;
- SQLite (.db3): a copy whose header is made to declare the pages the file really has,
  read with Python's ``sqlite3`` in ranges of message ids, up to the first range that
  reaches a missing page.

:class:`SalvagedBag` offers what :mod:`ibec3_ros.io.bag` reads of a rosbags ``Reader``
(``topics``, ``connections``, ``messages``, ``start_time``, ``end_time``, ``close``);
its ``damage`` says where and what.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
import shutil
import sqlite3
import struct
import tempfile
from typing import Iterator

from ..errors import BagError

__all__ = ['SalvagedBag', 'salvage_bag']

# Messages per SQL query while salvaging a database: a range that reaches a missing page
# fails as a whole, so the first damaged range loses at most this many messages.
_ID_RANGE = 16


@dataclass(frozen=True)
class _Topic:
    msgtype: str
    msgcount: int


@dataclass(frozen=True)
class _Connection:
    id: int
    topic: str
    msgtype: str


class SalvagedBag:
    """The readable part of a damaged bag (see the module's notes).

    Attributes
    ----------
    path : Path
    damage : str
        Where the bag is damaged and what was lost, for people.
    """

    def __init__(self, path: Path, connections: list[_Connection],
                 messages: list[tuple[int, int, object]], damage: str, cleanup=None) -> None:
        self.path = path
        self.connections = connections
        self._messages = messages          # (connection id, timestamp ns, locator)
        self.damage = damage
        self._cleanup = cleanup
        self._load = None
        counts: dict[int, int] = {}
        for cid, _, _ in messages:
            counts[cid] = counts.get(cid, 0) + 1
        self.topics = {c.topic: _Topic(c.msgtype, counts.get(c.id, 0)) for c in connections}
        stamps = [t for _, t, _ in messages]
        self.start_time = min(stamps) if stamps else 0
        self.end_time = max(stamps) if stamps else 0

    def messages(self, connections=None, start: int | None = None,
                 stop: int | None = None) -> Iterator[tuple[_Connection, int, bytes]]:
        """(connection, receive time ns, raw CDR) of the readable messages, in bag order;
        then a BagError saying where the damage is."""
        wanted = {c.id: c for c in (connections or self.connections)}
        for cid, stamp, locator in self._messages:
            if cid in wanted and (start is None or stamp >= start) and (
                    stop is None or stamp < stop):
                yield wanted[cid], stamp, self._load(locator)
        raise BagError(self.damage)

    def close(self) -> None:
        if self._cleanup is not None:
            self._cleanup()
            self._cleanup = None


def _salvage_mcap(path: Path) -> SalvagedBag:
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader
    schemas: dict[int, str] = {}
    connections: dict[int, _Connection] = {}
    messages: list[tuple[int, int, bytes]] = []
    damage = None

    def take(record) -> None:
        if isinstance(record, Schema):
            schemas[record.id] = record.name
        elif isinstance(record, Channel):
            connections[record.id] = _Connection(record.id, record.topic,
                                                 schemas.get(record.schema_id, '?'))
        elif isinstance(record, Message) and record.channel_id in connections:
            messages.append((record.channel_id, int(record.log_time), record.data))
    with open(path, 'rb') as handle:
        reader = StreamReader(handle, record_size_limit=path.stat().st_size)
        records = reader.records
        while True:
            position = handle.tell()
            try:
                record = next(records)
            except StopIteration:
                break
            except Exception as err:  # noqa: BLE001 - whatever a cut record raises
                handle.seek(position)
                tail = _partial_chunk(handle.read())
                for inner in tail:
                    take(inner)
                damage = (f'{path} is damaged at byte {position} of {path.stat().st_size} '
                          f'({type(err).__name__}{": " + str(err) if str(err) else ""}); '
                          f'the {len(messages)} messages before it are read' +
                          (f' ({len(tail)} records of the cut chunk among them)' if tail
                           else ''))
                break
            take(record)
    if damage is None:
        damage = f'{path} ends without its summary; the {len(messages)} messages are read'
    bag = SalvagedBag(path, list(connections.values()), messages, damage)
    bag._load = lambda data: data
    return bag


def _partial_chunk(raw: bytes) -> list:
    """The whole records inside an uncompressed chunk record that is cut short (``raw``
    starts at its opcode); [] for anything else."""
    from mcap.opcode import Opcode
    from mcap.records import Chunk
    from mcap.stream_reader import breakup_chunk
    head = 1 + 8 + 8 + 8 + 8 + 4 + 4
    if len(raw) < head or raw[0] != Opcode.CHUNK:
        return []
    compression_length = struct.unpack('<I', raw[head - 4:head])[0]
    start = head + compression_length + 8
    if compression_length or len(raw) < start:
        return []       # compressed: its cut data cannot be decompressed
    data, end = raw[start:], 0
    while end + 9 <= len(data):
        length = struct.unpack('<Q', data[end + 1:end + 9])[0]
        if end + 9 + length > len(data):
            break
        end += 9 + length
    chunk = Chunk(compression='', data=data[:end], message_end_time=0, message_start_time=0,
                  uncompressed_crc=0, uncompressed_size=end)
    try:
        return breakup_chunk(chunk)
    except Exception:  # noqa: BLE001 - a damaged record inside: nothing of it is trusted
        return []


def _salvage_sqlite(path: Path) -> SalvagedBag:
    data = path.read_bytes()
    if len(data) < 100 or not data.startswith(b'SQLite format 3\x00'):
        raise BagError(f'{path} is no SQLite database')
    page = struct.unpack('>H', data[16:18])[0]
    page = 65536 if page == 1 else page
    pages = len(data) // page
    declared = struct.unpack('>I', data[28:32])[0]
    folder = Path(tempfile.mkdtemp(prefix='ibec3_salvage_'))
    copy = folder / path.name
    fixed = bytearray(data[:pages * page])
    fixed[28:32] = struct.pack('>I', pages)
    copy.write_bytes(bytes(fixed))
    con = sqlite3.connect(f'file:{copy}?mode=ro', uri=True, check_same_thread=False)

    def cleanup():
        con.close()
        shutil.rmtree(folder, ignore_errors=True)
    try:
        topics = con.execute('SELECT id, name, type FROM topics').fetchall()
    except sqlite3.DatabaseError as err:
        cleanup()
        raise BagError(f'{path}: the damaged database has no readable topic table ({err})'
                       ) from err
    messages: list[tuple[int, int, int]] = []
    lost_from = None
    lo = 1
    while True:     # message ids count up from 1; the first range that fails or is empty ends it
        try:
            rows = con.execute('SELECT id, topic_id, timestamp FROM messages WHERE id >= ? '
                               'AND id < ? ORDER BY id', (lo, lo + _ID_RANGE)).fetchall()
        except sqlite3.DatabaseError:
            lost_from = lo
            break
        if not rows:
            break
        messages += [(topic_id, int(stamp), mid) for mid, topic_id, stamp in rows]
        lo += _ID_RANGE
    damage = (f'{path} is cut at byte {len(data)} (its header declares {declared * page} '
              f'bytes); {len(messages)} messages before the damage are read' +
              (f', those from id {lost_from} on are lost' if lost_from else ''))
    connections = [_Connection(tid, name, msgtype) for tid, name, msgtype in topics]
    bag = SalvagedBag(path, connections, messages, damage, cleanup)

    def load(mid: int) -> bytes:
        try:
            row = con.execute('SELECT data FROM messages WHERE id = ?', (mid,)).fetchone()
        except sqlite3.DatabaseError as err:
            raise BagError(f'{path}: message {mid} is damaged ({err})') from err
        return bytes(row[0])
    bag._load = load
    return bag


def salvage_bag(path: str | Path) -> SalvagedBag:
    """The readable part of a damaged .mcap or .db3 file.

    Raises
    ------
    BagError
        Nothing of it can be read (no topic, no message).
    """
    p = Path(path)
    with open(p, 'rb') as handle:
        head = handle.read(16)
    if head.startswith(b'\x89MCAP0\r\n'):
        bag = _salvage_mcap(p)
    elif head.startswith(b'SQLite format 3\x00'):
        bag = _salvage_sqlite(p)
    else:
        raise BagError(f'{p} is neither an MCAP file nor a SQLite database')
    if not bag.connections:
        bag.close()
        raise BagError(f'{bag.damage}; but no topic could be read')
    return bag
