"""Damaged and hostile recordings: every reader yields batches or raises RecordingError,
never anything else; counts never above the original's; sizes and times checked where
they enter; damage read up to where it starts and said. ``scripts/fuzz_recordings.py``
runs the same kinds of files through the command line."""

from hypothesis import HealthCheck, given, settings, strategies as st
import numpy as np
import pytest

from ibec3_ros.core.events import EventBatch, WindowCutter, iter_windows
from ibec3_ros.errors import BagError, RecordingError
from ibec3_ros.io.codecs import encode_evt3
from ibec3_ros.io.recordings import ReadReport, iter_recording

from test_recordings import write_aedat2, write_evt3_raw

SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def read(path, **kw):
    """(events, batches, report) of a recording, or the RecordingError it raised."""
    report = ReadReport()
    try:
        batches = list(iter_recording(path, report=report, **kw))
    except RecordingError as err:
        return err, [], report
    return sum(len(b) for b in batches), batches, report


def check_batches(batches, original_events):
    assert sum(len(b) for b in batches) <= original_events
    for b in batches:
        assert b.width <= 4096 and b.height <= 4096
        assert np.all(np.diff(b.t) >= 0) and np.all(np.isfinite(b.t))
        assert b.x.max(initial=0) < b.width and b.y.max(initial=0) < b.height


def mutated(data: bytes, cut: int | None, flips: list[tuple[int, int]]) -> bytes:
    out = bytearray(data if cut is None else data[:cut])
    for at, bit in flips:
        if out:
            out[at % len(out)] ^= 1 << bit
    return bytes(out)


FLIPS = st.lists(st.tuples(st.integers(0, 1 << 20), st.integers(0, 7)), max_size=6)


@pytest.fixture(scope='module')
def seeds(tmp_path_factory):
    """Valid files of the readers that take raw bytes (written here)."""
    folder = tmp_path_factory.mktemp('seeds')
    rng = np.random.default_rng(3)
    n = 3000
    t_us = np.sort(rng.integers(0, 500_000, n))
    x, y, p = rng.integers(0, 128, n), rng.integers(0, 128, n), rng.integers(0, 2, n)
    aedat = write_aedat2(folder / 'a.aedat', [(int(b) << 8) | (int(a) << 1) | int(c)
                                              for a, b, c in zip(x, y, p)], t_us.tolist())
    raw = write_evt3_raw(folder / 'r.raw', x, y, t_us, p > 0)
    return {'aedat2': (aedat, n), 'evt3': (raw, n)}


@settings(max_examples=60, **SETTINGS)
@given(kind=st.sampled_from(['aedat2', 'evt3']), cut=st.one_of(st.none(), st.integers(0, 40000)),
       flips=FLIPS)
def test_a_mutated_file_reads_or_is_refused(seeds, tmp_path, kind, cut, flips):
    seed, n = seeds[kind]
    data = seed.read_bytes()
    path = tmp_path / f'm.{"aedat" if kind == "aedat2" else "raw"}'
    path.write_bytes(mutated(data, cut, flips))
    events, batches, report = read(path)
    if isinstance(events, RecordingError):
        assert str(path) in str(events) or 'supported' in str(events)
        return
    # A flipped bit can make an EVT 3.0 word a vector of up to 12 events; cut files hold
    # at most the original's.
    check_batches(batches, n if not flips or kind == 'aedat2' else 12 * len(data) // 2)
    if cut is not None and cut < len(data) and not flips and kind == 'aedat2':
        header = data.index(b'\r\n', data.index(b'raw AE')) + 2
        whole = max(0, (cut - header) // 8)
        assert events == whole or events == whole - report.dropped.total()
        assert report.cut == ((cut - header) % 8 != 0 and cut > header)


@settings(max_examples=60, **SETTINGS)
@given(st.binary(max_size=3000))
def test_any_bytes_after_a_header_read_or_are_refused(tmp_path, payload):
    # At most one event per 8-byte AER-DAT2.0 record; an EVT 3.0 word is a vector of up to
    # 12 events (b'\x00\x80\x00\x60\x37\x40': a time, and a VECT_12 of five).
    for head, most in ((b'#!AER-DAT2.0\r\n# x\r\n', len(payload) // 8),
                       (b'% evt 3.0\n% format EVT3;height=480;width=640\n% end\n',
                        12 * (len(payload) // 2))):
        path = tmp_path / 'any.bin'
        path.write_bytes(head + payload)
        events, batches, _ = read(path)
        if not isinstance(events, RecordingError):
            check_batches(batches, most)


def test_lone_damaged_time_stamps_are_left_out_and_counted(tmp_path):
    """jAER's 0xFFFFFFFF in random places, or in every second record: without the check,
    each was a wrap of the 32-bit clock, and the recording lasted for hours."""
    n = 4000
    t = (np.arange(n) * 100).astype(np.int64)
    for name, bad in (('random', np.random.default_rng(0).choice(n - 2, 40, False) + 1),
                      ('alternating', np.arange(1, n - 1, 2))):
        stamps = t.copy()
        stamps[bad] = 0xFFFFFFFF
        path = write_aedat2(tmp_path / f'{name}.aedat', [2 * (k % 64) for k in range(n)],
                            stamps.tolist())
        events, batches, report = read(path)
        assert events == n - len(bad) and report.dropped.total() == len(bad)
        duration = (batches[-1].t0_ns + batches[-1].t[-1] * 1e9 - batches[0].t0_ns) * 1e-9
        assert duration < 0.5


def test_a_clock_that_jumps_is_counted_and_windows_skip_it():
    n = 2000
    t = np.r_[np.linspace(0, 1, n), 1e9 + np.linspace(0, 1, n)]       # 31 years later
    batch = EventBatch(np.zeros(2 * n, np.uint16), np.zeros(2 * n, np.uint16), t,
                       np.ones(2 * n, np.int8), 0, 10, 10)
    windows = list(iter_windows(batch, window_s=0.1, overlap=0.25))
    assert 20 <= len(windows) <= 30 and all(len(w.events) for w in windows)
    cutter = WindowCutter(0.1, 0.25)
    cut = cutter.push(batch)
    assert 10 <= len(cut) <= 30 and cutter.time_jumps == 1


def test_hostile_hdf5_files_are_refused_clearly(tmp_path):
    h5py = pytest.importorskip('h5py')
    n = 1000
    rng = np.random.default_rng(2)
    base = {'x': rng.integers(0, 346, n).astype(np.uint16),
            'y': rng.integers(0, 260, n).astype(np.uint16),
            't': np.sort(rng.integers(0, 10**6, n)).astype(np.int64),
            'p': rng.integers(0, 2, n).astype(np.uint8)}

    def h5(change=None, attrs=None, root=None):
        path = tmp_path / 'f.h5'
        with h5py.File(path, 'w') as f:
            g = f.create_group('events')
            for key, value in {**base, **(change or {})}.items():
                if isinstance(value, str):
                    if value == 'group':
                        g.create_group(key)
                    else:
                        g[key] = h5py.SoftLink(value)
                else:
                    g.create_dataset(key, data=value)
            for key, value in (attrs if attrs is not None else {'width': 346,
                                                                'height': 260}).items():
                g.attrs[key] = value
            if root:
                root(f)
        return read(path)
    refused = {
        'not numbers': h5({'p': np.array([b'on'] * n)}),
        'not a number': h5(attrs={'width': 'abc', 'height': 260}),
        'width attribute is nan': h5(attrs={'width': np.nan, 'height': 260}),
        'array': h5(attrs={'width': [1, 2], 'height': 260}),
        'sensor width of -128': h5(attrs={'width': -128, 'height': 260}),
        'sensor height of 1': h5(attrs={'width': 346, 'height': 1e30}),
        'not a 1-D array': h5({'x': np.zeros((n, 2), np.uint16)}),
        'shape ()': h5({'x': np.uint16(3)}),
        "('a', '<i4')": h5({'x': np.zeros(n, [('a', 'i4'), ('b', 'f4')])}),
        'not a dataset (Group)': h5({'x': 'group'}),
        'too many links': h5({'x': '/events/x'}),
        'not a dataset (missing)': h5({'x': '/nowhere'}),
        't_offset is nan': h5(root=lambda f: f.create_dataset('t_offset', data=np.nan)),
        't_offset is array': h5(root=lambda f: f.create_dataset('t_offset', data=[1, 2])),
        't_offset is <HDF5 group': h5(root=lambda f: f.create_group('t_offset')),
        'a sensor is 1 to 4096': h5({'x': np.array([2**31 - 1] * n, np.int64)}, attrs={}),
    }
    for match, (err, _, _) in refused.items():
        assert isinstance(err, RecordingError) and match in str(err), (match, err)
    path = tmp_path / 'holes.h5'
    with h5py.File(path, 'w') as f:     # 10 KB declaring 3e9 events of fill value
        g = f.create_group('events')
        for key in 'xytp':
            g.create_dataset(key, shape=(3_000_000_000,), dtype='i8', chunks=(1 << 16,))
    err, _, _ = read(path)
    assert isinstance(err, RecordingError) and 'declares 3000000000 events' in str(err)
    # Bad times and coordinates are left out and counted, not hidden.
    t = base['t'] * 1e-6
    t[[10, 20, 30]] = [np.inf, np.nan, -1.0]
    events, _, report = h5({'t': t})
    assert events == n - 3 and report.dropped['bad_time'] == 3
    t = base['t'].copy()
    t[5] = 2 ** 62
    events, _, report = h5({'t': t})
    assert events == n - 1 and report.dropped['bad_time'] == 1
    events, _, report = h5({'x': base['x'] + 400})
    assert events == 0 and report.dropped['outside_sensor'] == n


def test_evt3_headers_that_lie(tmp_path):
    rng = np.random.default_rng(1)
    n = 500
    t_us = np.sort(rng.integers(0, 10**5, n))
    x, y, p = rng.integers(0, 346, n), rng.integers(0, 260, n), rng.random(n) < 0.5
    for header, match in (('width=99999999;height=480', 'sensor width of'),
                          ('width=' + '9' * 40 + ';height=480', '40-digit'),
                          ('width=65536;height=65536', '1 to 2048')):
        path = write_evt3_raw(tmp_path / 'h.raw', x, y, t_us, p,
                              header=(f'% format EVT3;{header}',))
        err, _, _ = read(path)
        assert isinstance(err, RecordingError) and match in str(err)
    path = tmp_path / 'noeol.raw'
    path.write_bytes(b'% evt 3.0\n% format EVT3;height=260;width=346\n% end'
                     + encode_evt3(x, y, t_us * 1000, p))
    events, batches, report = read(path)
    assert events == n and 'no end of line' in report.damage[0]
    path.write_bytes(path.read_bytes() + b'\x01')
    events, _, report = read(path)
    assert events == n and report.cut and 'cut 16-bit word' in report.damage[-1]


def test_a_corrupt_aedat4_packet_is_a_recording_error_not_a_panic(tmp_path):
    dv = pytest.importorskip('dv_processing', reason='dv-processing writes the test file')
    config = dv.io.MonoCameraWriter.EventOnlyConfig('DAVIS346', (346, 260))
    path = tmp_path / 'rec.aedat4'
    writer = dv.io.MonoCameraWriter(str(path), config)
    store = dv.EventStore()
    for k in range(2000):
        store.push_back(1_700_000_000_000_000 + 10 * k, k % 346, k % 260, bool(k % 3))
    writer.writeEvents(store)
    del writer
    data = bytearray(path.read_bytes())
    # The first packet's size field (after the header and its 8-byte stream id/size) to 0,
    # and other byte runs zeroed: the aedat package panics on some of these.
    header_end = data.index(b'</dv>') + len('</dv>') if b'</dv>' in data else 64
    panics = 0
    for at in range(header_end, min(len(data), header_end + 96), 4):
        bad = bytearray(data)
        bad[at:at + 4] = bytes(4)
        damaged = tmp_path / 'bad.aedat4'
        damaged.write_bytes(bytes(bad))
        events, batches, _ = read(damaged)
        if isinstance(events, RecordingError):
            panics += 'PanicException' in str(events)
        else:
            check_batches(batches, 2000)
    assert panics >= 1      # aedat 2.3.0 panics on one of these: it is caught at the boundary


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_a_cut_bag_is_read_up_to_the_cut(tmp_path, storage):
    from ibec3_ros.io.bag import find_event_topic, iter_raw_messages, open_bag, write_event_bag
    rng = np.random.default_rng(4)
    n = 60000
    t = np.sort(rng.uniform(0, 2.0, n))
    events = EventBatch(rng.integers(0, 346, n).astype(np.uint16),
                        rng.integers(0, 260, n).astype(np.uint16), t,
                        rng.choice(np.array([-1, 1], np.int8), n), 10**18, 346, 260)
    bag = write_event_bag(tmp_path / 'bag', events, storage=storage, rate_hz=100)
    file = next(f for f in bag.iterdir() if f.suffix in ('.mcap', '.db3'))
    whole = file.read_bytes()
    for fraction in (0.3, 0.6, 0.9):
        file.write_bytes(whole[:int(len(whole) * fraction)])
        try:
            reader = open_bag(bag)
        except BagError:
            continue
        info = find_event_topic(reader)
        got = 0
        with pytest.raises(BagError, match='corrupt|damaged|cut'):
            for _ in iter_raw_messages(reader, info.name):
                got += 1
        reader.close()
        assert 0 < got < 200
        assert got >= int(200 * fraction) - 60      # up to where the damage starts
    file.write_bytes(whole)
