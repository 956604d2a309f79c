"""Readers of recordings that are not bags: each on files written here (against a plain
reference where the format has bit fields), the shared real DVS128 set, kinds
recognized by content, and clear errors for files that are not recordings."""

import struct

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from ibec3_ros.errors import RecordingError
from ibec3_ros.io.codecs import encode_evt3
from ibec3_ros.io.recordings import (RECORDING_KINDS, iter_recording, recording_kind,
                                     summarize_recording)


def read_all(path, **kw):
    batches = list(iter_recording(path, **kw))
    x = np.concatenate([b.x for b in batches]).astype(int)
    y = np.concatenate([b.y for b in batches]).astype(int)
    t_ns = np.concatenate([b.t0_ns + np.round(b.t * 1e9).astype(np.int64) for b in batches])
    p = np.concatenate([b.p for b in batches]) > 0
    return x, y, t_ns, p, (batches[0].width, batches[0].height)


# ----------------------------------------------------------------------------- jAER

def write_aedat2(path, addresses, timestamps, header=()):
    lines = ['#!AER-DAT2.0', '# This is a raw AE data file - do not edit', *header]
    body = b''.join(struct.pack('>II', a, t) for a, t in zip(addresses, timestamps))
    path.write_bytes(''.join(f'{line}\r\n' for line in lines).encode() + body)
    return path


def reference_aedat2(addresses, timestamps, chip):
    """One record at a time, as the format notes say."""
    out = []
    for a, t in zip(addresses, timestamps):
        if chip == 'dvs128':
            out.append((127 - ((a >> 1) & 0x7F), 127 - ((a >> 8) & 0x7F), t * 1000, a & 1))
        elif not a & 0x80000400:
            x, y = (a >> 12) & 0x3FF, (a >> 22) & 0x1FF
            if x < 240 and y < 180:
                out.append((x, 179 - y, t * 1000, (a >> 11) & 1))
    return out


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 127), st.integers(0, 127), st.integers(0, 1),
                          st.integers(0, 5000)), min_size=1, max_size=60))
def test_aedat2_dvs128_matches_reference(tmp_path_factory, events):
    events.sort(key=lambda e: e[3])
    addresses = [(ry << 8) | (rx << 1) | p for rx, ry, p, _ in events]
    timestamps = [1000 + t for *_, t in events]
    path = write_aedat2(tmp_path_factory.mktemp('a2') / 'dvs.aedat', addresses, timestamps)
    x, y, t_ns, p, size = read_all(path)
    want = reference_aedat2(addresses, timestamps, 'dvs128')
    assert size == (128, 128)
    assert list(zip(x, y, t_ns, p.astype(int))) == want


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 300), st.integers(0, 200), st.integers(0, 1),
                          st.integers(0, 2), st.integers(0, 5000)), min_size=1, max_size=60))
def test_aedat2_davis_skips_frames_and_imu(tmp_path_factory, events):
    """DAVIS records: bit 31 marks APS samples, bit 10 IMU ones; only DVS events count.
    Coordinates beyond the DAVIS240's 240x180 are dropped."""
    events.sort(key=lambda e: e[4])
    flags = (0, 1 << 31, 1 << 10)
    addresses = [(y << 22) | (x << 12) | (p << 11) | flags[kind]
                 for x, y, p, kind, _ in events]
    timestamps = [t for *_, t in events]
    path = write_aedat2(tmp_path_factory.mktemp('a2') / 'davis.aedat', addresses, timestamps,
                        header=['# AEChip: eu.seebetter.ini.chips.davis.DAVIS240C'])
    want = reference_aedat2(addresses, timestamps, 'davis240')
    if not want:
        assert list(iter_recording(path)) == []
        return
    x, y, t_ns, p, size = read_all(path)
    assert size == (240, 180)
    assert list(zip(x, y, t_ns, p.astype(int))) == want


def test_aedat2_clock_wrap_and_partial_record(tmp_path):
    """jAER's 32-bit microsecond clock wraps; a last record cut short is ignored."""
    t = [2**32 - 20, 2**32 - 10, 5, 30]
    path = write_aedat2(tmp_path / 'wrap.aedat', [2, 4, 6, 8], t)
    path.write_bytes(path.read_bytes() + b'\x00\x01\x02')
    _, _, t_ns, _, _ = read_all(path)
    assert list(np.diff(t_ns) // 1000) == [10, 15, 25]
    # Without a chip line, addresses beyond 15 bits are read as the smallest DAVIS that
    # holds them.
    davis = write_aedat2(tmp_path / 'davis.aedat', [(250 << 22) | (340 << 12)], [1])
    assert read_all(davis)[4] == (346, 260)


# ----------------------------------------------------------------------------- evt3 RAW

def write_evt3_raw(path, x, y, t_us, p, header=('% format EVT3;height=480;width=640',)):
    lines = ('% camera_integrator_name Prophesee', *header, '% evt 3.0', '% end')
    text = ''.join(f'{line}\n' for line in lines)
    payload = encode_evt3(np.asarray(x), np.asarray(y), np.asarray(t_us) * 1000, np.asarray(p))
    path.write_bytes(text.encode() + payload)
    return path


def test_evt3_raw_round_trip(tmp_path):
    rng = np.random.default_rng(2)
    n = 5000
    t_us = np.sort(rng.integers(100, 2_000_000, n))
    x, y, p = rng.integers(0, 640, n), rng.integers(0, 480, n), rng.random(n) < 0.4
    path = write_evt3_raw(tmp_path / 'rec.raw', x, y, t_us, p)
    assert recording_kind(path) == 'evt3'
    gx, gy, gt, gp, size = read_all(path, chunk_events=700)   # state carried across chunks
    assert size == (640, 480)
    assert np.array_equal(gx, x) and np.array_equal(gy, y) and np.array_equal(gp, p)
    assert np.array_equal(gt, t_us * 1000)
    geometry = write_evt3_raw(tmp_path / 'geom.raw', x, y, t_us, p,
                              header=('% geometry 1280x720',))
    assert read_all(geometry)[4] == (1280, 720)
    sizeless = write_evt3_raw(tmp_path / 'nosize.raw', x, y, t_us, p, header=())
    with pytest.raises(RecordingError, match='sensor_width'):
        read_all(sizeless)
    assert read_all(sizeless, width=640, height=480)[4] == (640, 480)


# ----------------------------------------------------------------------------- HDF5

def test_hdf5_events_in_microseconds_and_seconds(tmp_path):
    h5py = pytest.importorskip('h5py')
    rng = np.random.default_rng(4)
    n = 3000
    t_us = np.sort(rng.integers(0, 10**6, n))
    x, y = rng.integers(0, 346, n), rng.integers(0, 260, n)
    p = rng.integers(0, 2, n)
    with h5py.File(tmp_path / 'e2calib.h5', 'w') as f:       # e2calib / DSEC layout
        g = f.create_group('events')
        for name, data in (('x', x.astype(np.uint16)), ('y', y.astype(np.uint16)),
                           ('t', t_us.astype(np.int64)), ('p', p.astype(np.uint8))):
            g.create_dataset(name, data=data)
        f['t_offset'] = np.int64(5_000_000)
        g.attrs['width'], g.attrs['height'] = 346, 260
    gx, gy, gt, gp, size = read_all(tmp_path / 'e2calib.h5', chunk_events=1000)
    assert size == (346, 260)
    assert np.array_equal(gt, (t_us + 5_000_000) * 1000)
    assert np.array_equal(gx, x) and np.array_equal(gy, y) and np.array_equal(gp, p > 0)
    with h5py.File(tmp_path / 'seconds.h5', 'w') as f:       # float seconds, -1/+1, no size
        g = f.create_group('events')
        for name, data in (('x', x), ('y', y), ('t', t_us * 1e-6), ('p', 2 * p - 1)):
            g.create_dataset(name, data=data)
    gx, gy, gt, gp, size = read_all(tmp_path / 'seconds.h5')
    assert size == (int(x.max()) + 1, int(y.max()) + 1)
    assert np.max(np.abs(gt - t_us * 1000)) <= 1 and np.array_equal(gp, p > 0)
    with h5py.File(tmp_path / 'other.h5', 'w') as f:
        f.create_dataset('images', data=np.zeros((2, 2)))
    with pytest.raises(RecordingError, match='events/x'):
        read_all(tmp_path / 'other.h5')


# ----------------------------------------------------------------------------- AEDAT4

def test_aedat4_written_by_dv_processing(tmp_path):
    dv = pytest.importorskip('dv_processing', reason='dv-processing writes the test file')
    rng = np.random.default_rng(5)
    n = 2000
    t_us = 1_700_000_000_000_000 + np.sort(rng.integers(0, 10**6, n))
    x, y, p = rng.integers(0, 346, n), rng.integers(0, 260, n), rng.random(n) < 0.37
    config = dv.io.MonoCameraWriter.EventOnlyConfig('DAVIS346', (346, 260))
    writer = dv.io.MonoCameraWriter(str(tmp_path / 'rec.aedat4'), config)
    for lo in range(0, n, 500):            # several packets
        store = dv.EventStore()
        for k in range(lo, min(n, lo + 500)):
            store.push_back(int(t_us[k]), int(x[k]), int(y[k]), bool(p[k]))
        writer.writeEvents(store)
    del writer
    path = tmp_path / 'rec.aedat4'
    assert recording_kind(path) == 'aedat4'
    gx, gy, gt, gp, size = read_all(path, chunk_events=300)
    assert size == (346, 260)
    assert np.array_equal(gt, t_us * 1000) and np.array_equal(gp, p)
    assert np.array_equal(gx, x) and np.array_equal(gy, y)
    damaged = tmp_path / 'damaged.aedat4'
    damaged.write_bytes(path.read_bytes()[:len(path.read_bytes()) // 2])
    with pytest.raises(RecordingError):
        read_all(damaged)


# ----------------------------------------------------------------------------- kinds

def test_kinds_by_content_not_name(tmp_path, sim_bags):
    assert recording_kind(sim_bags['dvs']) == 'rosbag2'
    disguised = tmp_path / 'events.bin'
    write_aedat2(disguised, [2], [1])
    assert recording_kind(disguised) == 'aedat2'
    text = tmp_path / 'notes.aedat'
    text.write_text('hello\n')
    with pytest.raises(RecordingError) as err:
        recording_kind(text)
    for description in RECORDING_KINDS.values():
        assert description in str(err.value)
    with pytest.raises(RecordingError, match='no bag or recording at'):
        recording_kind(tmp_path / 'missing.raw')
    (tmp_path / 'folder').mkdir()
    with pytest.raises(RecordingError, match='not a ROS 2 bag'):
        recording_kind(tmp_path / 'folder')
    with pytest.raises(RecordingError, match='ROS 2 bag'):
        iter_recording(sim_bags['dvs'])


def test_shared_dvs128_recordings(shared_data):
    folder = shared_data / 'real_dvs128_flashing'
    files = sorted(folder.glob('*.aedat'))
    assert len(files) == 12
    summaries = [summarize_recording(f) for f in files]
    assert all(s.kind == 'aedat2' and (s.width, s.height) == (128, 128) for s in summaries)
    # The README: 4.29 M events in all, 0.1-0.8 s each.
    assert round(sum(s.events for s in summaries) / 1e6, 2) == 4.29
    assert all(0.1 <= s.duration_s <= 0.8 for s in summaries)
    x, y, _, p, _ = read_all(files[0])
    assert x.max() <= 127 and y.max() <= 127 and 0.2 < p.mean() < 0.5


def test_aedat2_data_that_begins_with_a_hash_byte(tmp_path):
    """A DAVIS address with y = 140 has 0x23 ('#') as its first byte: data, not header."""
    address = (140 << 22) | (7 << 12) | (1 << 11)
    path = write_aedat2(tmp_path / 'hash.aedat', [address, address], [5, 9],
                        header=['# AEChip: eu.seebetter.ini.chips.davis.DAVIS240C'])
    x, y, t_ns, p, size = read_all(path)
    assert list(x) == [7, 7] and list(y) == [179 - 140] * 2 and list(t_ns) == [5000, 9000]


def test_aedat2_data_that_looks_like_a_header_line(tmp_path):
    """y = 140, x = 160: the address's bytes are '#', '\\n': no jAER header line (those end
    in '\\r\\n')."""
    first = (140 << 22) | (160 << 12)
    path = write_aedat2(tmp_path / 'nl.aedat', [first, 0], [0, 1],
                        header=['# AEChip: eu.seebetter.ini.chips.davis.DAVIS240C'])
    x, y, t_ns, _, _ = read_all(path)
    assert list(x) == [160, 0] and list(y) == [39, 179] and list(t_ns) == [0, 1000]
