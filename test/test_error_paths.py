"""Every way bad input (or a failing dependency) is handled: one test per ``except``
branch that ``make coverage`` found no test reaching, in-process and quick."""

from __future__ import annotations

import importlib
import os
from pathlib import Path
import sys
import time

from conftest import fit
import numpy as np
import pytest

from ibec3_ros.config import Ibec3Config, load_config
from ibec3_ros.errors import BagError, CalibrationError, CameraInfoError, ConfigError


# ----------------------------------------------------------------------------- cli

def test_a_malformed_board_is_an_argument_error(capsys):
    from ibec3_ros.cli import main
    with pytest.raises(SystemExit) as exit_info:
        main(['calibrate', 'bag', '--board', '8by6'])
    assert exit_info.value.code == 2
    assert 'COLSxROWS' in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(['calibrate', 'bag', '--board', '2x6'])
    assert 'at least 3x3' in capsys.readouterr().err


def test_ctrl_c_exits_130(monkeypatch):
    from ibec3_ros import cli

    def interrupted(args):
        raise KeyboardInterrupt
    monkeypatch.setattr(cli, '_info', interrupted)
    assert cli.main(['info', 'bag']) == 130


# ----------------------------------------------------------------------------- config

def test_unreadable_or_invalid_params_files(tmp_path):
    with pytest.raises(ConfigError, match='cannot read parameters'):
        load_config(tmp_path / 'missing.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('ibec3: {ros__parameters: [unclosed\n')
    with pytest.raises(ConfigError, match='cannot read parameters'):
        load_config(bad)
    listed = tmp_path / 'list.yaml'
    listed.write_text('- 1\n- 2\n')
    with pytest.raises(ConfigError, match='not a ROS 2 params file'):
        load_config(listed)


# ----------------------------------------------------------------------------- calibration

def _views():
    sys.path.insert(0, str(Path(__file__).parent / 'core'))
    from test_calibration import CAMERAS, synthetic_views
    return CAMERAS, synthetic_views


def test_opencv_failing_is_a_calibration_error(monkeypatch):
    import cv2
    from ibec3_ros.core import calibration
    cameras, synthetic_views = _views()
    views, obj = synthetic_views(cameras['plumb_bob'], n=8)

    def fails(*args, **kwargs):
        raise cv2.error('simulated OpenCV failure')
    monkeypatch.setattr(calibration, '_calibrate_once', fails)
    with pytest.raises(CalibrationError, match='OpenCV could not calibrate'):
        fit(views, obj, (346, 260))


def test_non_finite_corners_are_refused():
    cameras, synthetic_views = _views()
    views, obj = synthetic_views(cameras['plumb_bob'], n=8)
    views[3] = views[3].copy()
    views[3][5] = np.nan
    with pytest.raises(CalibrationError, match='view 3 has non-finite corners'):
        fit(views, obj, (346, 260))


def test_a_singular_fisheye_information_matrix_gives_no_std(monkeypatch):
    from ibec3_ros.core import calibration
    cameras, synthetic_views = _views()
    views, obj = synthetic_views(cameras['equidistant'], n=8)

    def singular(matrix):
        raise np.linalg.LinAlgError('singular')
    monkeypatch.setattr(calibration.np.linalg, 'inv', singular)
    result = fit(views, obj, (346, 260), model='equidistant')
    assert result.std == {} and np.isfinite(result.camera.fx)


# ----------------------------------------------------------------------------- camera_info

@pytest.mark.parametrize('text, match', [
    ('image_width: 3\nimage_height: 2\ncamera_matrix: 5\n', 'rows, cols and data'),
    ('image_width: 3\nimage_height: 2\ncamera_matrix: {rows: a, cols: 3, data: []}\n',
     'rows, cols and data'),
    ('image_width: [\n', 'not valid YAML'),
    ('image_width: 3\nimage_height: 2\ndistortion_model: equidistant\n'
     'camera_matrix: {rows: 3, cols: 3, data: [1, 0, 1, 0, 1, 1, 0, 0, 1]}\n'
     'distortion_coefficients: {rows: 1, cols: 5, data: [0, 0, 0, 0, 0]}\n', 'equidistant'),
    ('image_width: x\nimage_height: 2\n', 'integer image_width')])
def test_bad_camera_info_documents(text, match):
    from ibec3_ros.core.camera_info import from_yaml
    with pytest.raises(CameraInfoError, match=match):
        from_yaml(text)


def test_reading_a_missing_camera_info_is_a_clear_error(tmp_path):
    from ibec3_ros.core.camera_info import read_camera_info
    with pytest.raises(CameraInfoError, match='cannot read camera_info'):
        read_camera_info(tmp_path / 'none.yaml')


def test_umask_without_proc(monkeypatch):
    from ibec3_ros.core import camera_info
    old = os.umask(0o027)
    try:
        assert camera_info._umask(status_path=Path('/nonexistent/status')) == 0o027
        assert camera_info._umask() == 0o027
    finally:
        os.umask(old)


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    from ibec3_ros.core.camera_info import atomic_write_bytes
    folder = tmp_path / 'out'
    (folder / 'cam.yaml').mkdir(parents=True)     # a folder where the file should go
    with pytest.raises(OSError):
        atomic_write_bytes(folder / 'cam.yaml', b'data', keep_backup=False)
    assert [p.name for p in folder.iterdir()] == ['cam.yaml']


@pytest.mark.parametrize('failing', range(3))
def test_files_written_together_are_all_written_or_none(tmp_path, failing):
    """A rig's YAMLs: one that cannot be written (a folder in its place) leaves the others
    as they were, no backup made and no temporary file; then all are replaced at once."""
    from ibec3_ros.core.camera_info import atomic_write_files
    paths = [tmp_path / f'{name}.yaml' for name in ('cam0', 'cam1', 'rig')]
    for path in paths:
        path.write_text('old ' + path.name)
    paths[failing].unlink()
    paths[failing].mkdir()
    before = sorted(p.name for p in tmp_path.iterdir())
    with pytest.raises(IsADirectoryError):
        atomic_write_files([(path, b'new', True) for path in paths])
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    for k, path in enumerate(paths):
        if k != failing:
            assert path.read_text() == 'old ' + path.name
    paths[failing].rmdir()
    written = atomic_write_files([(path, f'new {k}'.encode(), k < 2)
                                  for k, path in enumerate(paths)])
    assert written == paths
    assert [p.read_text() for p in paths] == ['new 0', 'new 1', 'new 2']
    backups = sorted(p.name for p in tmp_path.glob('*.bak'))
    assert backups == sorted(f'{paths[k].name}.bak' for k in range(2) if k != failing)


def test_an_output_that_cannot_be_written_is_a_clear_error(tmp_path, capsys):
    """An output ``ibec3`` cannot write: one line and exit status 2, not a traceback."""
    from ibec3_ros.cli import main
    (tmp_path / 'board.html').mkdir()
    assert main(['pattern', '-o', str(tmp_path / 'board.html')]) == 2
    err = capsys.readouterr().err
    assert err.startswith('ibec3 pattern: error:') and 'board.html' in err, err


# ----------------------------------------------------------------------------- compiled parts

@pytest.mark.parametrize('module, extension', [('ibec3_ros.core.kernels', '_kernels'),
                                               ('ibec3_ros.io.native', '_native')])
def test_without_the_c_extensions_numpy_does_the_work(monkeypatch, module, extension):
    loader = importlib.import_module(module)
    parent = module.rsplit('.', 1)[0]
    monkeypatch.setitem(sys.modules, f'{parent}.{extension}', None)   # import fails
    monkeypatch.delattr(sys.modules[parent], extension, raising=False)
    try:
        importlib.reload(loader)
        assert loader._module is None
        getter = getattr(loader, 'kernels' if extension == '_kernels' else 'native')
        assert getter() is None
    finally:
        monkeypatch.undo()
        importlib.reload(loader)
    assert loader._module is not None


def test_numpy_and_c_decode_the_same_without_the_extension(monkeypatch):
    from ibec3_ros.io.codecs import encode_libcaer_cmp, make_decoder
    rng = np.random.default_rng(0)
    t = np.sort(rng.integers(0, 10**7, 500)).astype(np.int64) + 10**15
    x, y = rng.integers(0, 346, 500), rng.integers(0, 260, 500)
    p = rng.random(500) > 0.5
    payload = np.frombuffer(encode_libcaer_cmp(x, y, t, p, time_base=10**15), np.uint8)
    a = make_decoder('libcaer_cmp', native=False).decode(payload, time_base=10**15,
                                                         width=346, height=260)
    b = make_decoder('libcaer_cmp').decode(payload, time_base=10**15, width=346, height=260)
    assert np.array_equal(a.t_ns, b.t_ns) and np.array_equal(a.x, x)


# ----------------------------------------------------------------------------- decoders

def _evt3_words(*words: int) -> np.ndarray:
    return np.array(words, '<u2').view(np.uint8)


@pytest.mark.parametrize('native', [False, True])
def test_evt3_time_beyond_int64_is_a_decode_error(native):
    from ibec3_ros.errors import DecodeError
    from ibec3_ros.io.codecs import EVT3_ROLLOVER_LIMIT, make_decoder
    decoder = make_decoder('evt3', native=native)
    if native and not decoder.is_native:
        pytest.skip('the C decoders are not built')
    decoder.rollovers = EVT3_ROLLOVER_LIMIT
    decoder.time_high = 4000
    decoder.valid_time = True
    # TIME_HIGH 5 (a rollover from 4000), TIME_LOW 1, ADDR_Y 3, ADDR_X 4 (an event)
    payload = _evt3_words(0x8005, 0x6001, 0x0003, 0x2004)
    with pytest.raises(DecodeError, match='beyond int64'):
        decoder.decode(payload, time_base=0, width=320, height=320)
    assert decoder.rollovers == EVT3_ROLLOVER_LIMIT       # the state is left as it was


def test_a_stream_counts_an_undecodable_packet_and_goes_on():
    from ibec3_ros.io.cdr import EVENT_PACKET, serialize_event_packet
    from ibec3_ros.io.codecs import EVT3_ROLLOVER_LIMIT
    from ibec3_ros.io.decode import EventStreamDecoder
    stream = EventStreamDecoder(EVENT_PACKET, width=320, height=320)
    good = _evt3_words(0x8FA0, 0x6001, 0x0003, 0x2004).tobytes()     # TIME_HIGH 4000
    first = stream.decode_many([serialize_event_packet(10**9, 'c', 320, 320, 0, 0, 'evt3',
                                                       good)])
    assert sum(len(b) for b in first) == 1
    stream._codec.rollovers = EVT3_ROLLOVER_LIMIT
    overflow = _evt3_words(0x8005, 0x6001, 0x0003, 0x2004).tobytes()   # rolls over
    stream.decode_many([serialize_event_packet(2 * 10**9, 'c', 320, 320, 1, 0, 'evt3',
                                               overflow)])
    assert stream.counters.bad_messages == 1
    assert 'beyond int64' in ' '.join(stream.counters.errors)


def test_the_encoding_of_garbage_is_named_empty():
    from ibec3_ros.io.decode import _encoding_name
    assert _encoding_name(b'\x00\x01\x00') == ''


# ----------------------------------------------------------------------------- bags

@pytest.fixture
def small_bag(tmp_path, sim_recording):
    from ibec3_ros.io.bag import write_event_bag
    from ibec3_ros.io.cdr import EVENT_PACKET
    ev = sim_recording.events
    return write_event_bag(tmp_path / 'small', ev.slice(0, int(np.searchsorted(ev.t, 1.5))),
                           msgtype=EVENT_PACKET, encoding='libcaer_cmp',
                           topic='/event_camera/events', storage='mcap', rate_hz=100)


def _chunks(data: bytes) -> list[int]:
    """Offsets of the chunk records (opcode 6) of an mcap file."""
    import struct
    pos, out = 8, []
    while pos < len(data) - 8:
        if data[pos] == 6:
            out.append(pos)
        pos += 9 + struct.unpack_from('<Q', data, pos + 1)[0]
    return out


def _damage(bag: Path, how: str) -> None:
    """Damage the middle chunk of a bag's mcap file: a wrong checksum (the reader fails
    there), or zeroed messages (rosbags writes no checksum: its messages just end)."""
    import struct
    path = next(bag.glob('*.mcap'))
    data = bytearray(path.read_bytes())
    chunks = _chunks(bytes(data))
    assert len(chunks) >= 3
    at = chunks[len(chunks) // 2]
    if how == 'checksum':
        struct.pack_into('<I', data, at + 9 + 24, 0xdeadbeef)
    else:
        data[at + 9 + 40:at + 9 + 2040] = bytes(2000)     # from the chunk's first record
    path.write_bytes(bytes(data))


@pytest.mark.parametrize('how, match', [('checksum', 'corrupt after'),
                                        ('zeroed', 'messages of /event_camera/events it '
                                                   'declares could be read')])
def test_a_corrupt_bag_reads_up_to_the_corruption(small_bag, how, match):
    from ibec3_ros.io.bag import find_event_topic, iter_raw_messages, open_bag, \
        summarize_topic
    _damage(small_bag, how)
    reader = open_bag(small_bag)
    try:
        topic = find_event_topic(reader)
        got = 0
        with pytest.raises(BagError, match=match):
            for _ in iter_raw_messages(reader, topic.name, expected=topic.count):
                got += 1
        assert 0 < got < topic.count
        summary = summarize_topic(reader, topic)
        assert summary.read_error and 0 < summary.packets < topic.count
    finally:
        reader.close()


@pytest.mark.parametrize('how', ['checksum', 'zeroed'])
def test_offline_processing_keeps_what_was_read_before_a_corruption(small_bag, how):
    from ibec3_ros.offline import process_bag
    _damage(small_bag, how)
    run = process_bag(small_bag, Ibec3Config())
    assert run.read_error and 'corrupt' in run.read_error
    assert 0 < run.decoder.counters.messages < 150
    assert run.session.stats.windows_processed > 0


def test_a_bag_that_cannot_be_created(tmp_path, sim_recording):
    from ibec3_ros.io.bag import write_event_bag
    blocker = tmp_path / 'file'
    blocker.write_text('x')
    with pytest.raises(BagError, match='cannot create bag'):
        write_event_bag(blocker / 'bag', sim_recording.events.slice(0, 1000))


def test_a_failing_calibration_reports_the_windows(small_bag, monkeypatch):
    from ibec3_ros.core.pipeline import CalibrationSession
    from ibec3_ros.offline import calibrate_run, process_bag
    run = process_bag(small_bag, Ibec3Config(min_views=4, ready_views=4))
    assert len(run.session.views) >= 4

    def diverges(self, **kwargs):
        raise CalibrationError('calibration diverged (non-finite intrinsics)')
    monkeypatch.setattr(CalibrationSession, 'calibrate', diverges)
    with pytest.raises(CalibrationError, match='diverged') as failure:
        calibrate_run(run, Ibec3Config(min_views=4, ready_views=4))
    details = failure.value.details
    assert details['windows'] == run.session.stats.windows_processed and 'hints' in details


# ----------------------------------------------------------------------------- pipeline

def test_a_view_whose_refinement_fails_keeps_its_corners(monkeypatch, caplog):
    from ibec3_ros.core import pipeline
    from ibec3_ros.core.views import View

    def fails(*args, **kwargs):
        raise ValueError('simulated refinement failure')
    monkeypatch.setattr(pipeline, 'refine_view', fails)
    events = type('Events', (), {})()
    view = View(np.zeros((48, 2)), np.zeros(4), 1.0, 0, 7, None, events,
                np.array([300.0, 100.0]), 0.05)
    assert pipeline._refine_one((view, None, Ibec3Config())) is None
    assert 'refinement of view 7 failed' in caplog.text


def test_an_unknown_simulation_preset():
    from ibec3_ros.sim import preset
    with pytest.raises(ValueError, match='unknown simulation preset'):
        preset('davis999')


# ----------------------------------------------------------------------------- live

def test_calibration_and_save_to_an_unwritable_place(tmp_path, monkeypatch):
    from ibec3_ros.core.pipeline import CalibrationSession
    from ibec3_ros.io.cdr import EVENT_PACKET
    from ibec3_ros.live import LiveFeeder
    feeder = LiveFeeder(Ibec3Config(), EVENT_PACKET)
    blocker = tmp_path / 'file'
    blocker.write_text('x')
    cameras, synthetic_views = _views()
    views, obj = synthetic_views(cameras['plumb_bob'], n=8)
    result = fit(views, obj, (346, 260))
    session = CalibrationSession(Ibec3Config(), 346, 260)
    monkeypatch.setattr(session, 'calibrate', lambda **kwargs: result)
    feeder.driver.session = session
    outcome = feeder.calibrate(blocker / 'cam.yaml', 'cam')
    assert not outcome.success and 'file' in outcome.message
    from ibec3_ros.core.views import View
    session.last_result = result
    session.last_views = [View(c, np.zeros(4), 1.0, 0, k) for k, c in enumerate(views)]
    saved = feeder.save(blocker / 'cam.yaml', 'cam')
    assert not saved.success and 'cannot write the archive' in saved.message


# ----------------------------------------------------------------------------- resources

def test_data_files_found_through_the_ament_index_or_the_prefix(tmp_path, monkeypatch):
    from ibec3_ros import resources
    installed = tmp_path / 'share' / 'ibec3_ros'
    (installed / 'config').mkdir(parents=True)
    (installed / 'config' / 'ibec3.yaml').write_text('{}')
    nowhere = tmp_path / 'src'
    assert resources._find_share(nowhere, lambda name: str(installed), tmp_path) == installed

    def no_index(name):
        raise LookupError(name)
    assert resources._find_share(nowhere, no_index, tmp_path) == installed
    with pytest.raises(FileNotFoundError, match='is the package installed'):
        resources._find_share(nowhere, no_index, tmp_path / 'elsewhere')


def test_executables_found_on_path_or_in_the_environment(tmp_path, monkeypatch):
    from ibec3_ros import resources
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(tmp_path / 'nothing'))
    assert resources.executable('ibec3').endswith('ibec3')
    monkeypatch.setenv('PATH', str(tmp_path))
    assert resources.executable('ibec3') == str(Path(sys.prefix) / 'bin' / 'ibec3')
    with pytest.raises(FileNotFoundError, match='not installed'):
        resources.executable('no_such_program')


# ----------------------------------------------------------------------------- demo

def test_demo_stops_a_process_that_ignores_sigint():
    import subprocess
    from ibec3_ros.demo import _stop
    proc = subprocess.Popen([sys.executable, '-c', 'import signal, time; '
                             'signal.signal(signal.SIGINT, signal.SIG_IGN); print("ok", '
                             'flush=True); time.sleep(60)'], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == 'ok'
    start = time.monotonic()
    _stop(proc, timeout=0.5)
    assert proc.poll() is not None and time.monotonic() - start < 5


def test_a_non_number_for_a_rate_is_an_argument_error(capsys):
    from ibec3_ros.cli import main
    with pytest.raises(SystemExit) as err:
        main(['play', 'x', '--rate', 'fast'])
    assert err.value.code == 2 and "expected a number, got 'fast'" in capsys.readouterr().err


def test_a_reduced_fit_opencv_cannot_compute_is_skipped(monkeypatch):
    """The fewer-terms refits and the held-out folds of a folding model: an OpenCV failure
    drops that candidate (an infinite held-out error), not the calibration."""
    import cv2
    from conftest import centre_only_views
    from ibec3_ros.core import calibration
    from ibec3_ros.core.camera import CameraModel
    truth = CameraModel(346, 260, np.array([[150., 0, 173], [0, 150, 130], [0, 0, 1]]),
                        np.array([0.02, -0.01, 0.005, -0.002]), 'equidistant')
    views, obj = centre_only_views(truth)
    real = calibration._calibrate_once

    def failing(object_points, image_points, size, model, fixed, initial, **kwargs):
        if fixed:
            raise cv2.error('no convergence')
        return real(object_points, image_points, size, model, fixed, initial, **kwargs)
    monkeypatch.setattr(calibration, '_calibrate_once', failing)
    result = fit(views, obj, (346, 260), model='plumb_bob')
    assert result.fixed_terms == () and result.valid_fraction < 0.999   # the best there is
    assert calibration.held_out_rms(obj, views, (346, 260), 'plumb_bob', ('k3',)) == \
        float('inf')


def test_unreadable_and_not_quite_recordings(tmp_path, monkeypatch):
    import socket

    from ibec3_ros.errors import DecodeError, RecordingError
    from ibec3_ros.io import recordings
    sock_path = tmp_path / 'events.sock'
    server = socket.socket(socket.AF_UNIX)
    server.bind(str(sock_path))
    try:
        with pytest.raises(RecordingError, match='cannot read'):
            recordings.recording_kind(sock_path)
    finally:
        server.close()
    long_line = tmp_path / 'long.raw'
    long_line.write_bytes(b'% ' + b'x' * 5000)
    with pytest.raises(RecordingError, match='not a recording of a supported kind'):
        recordings.recording_kind(long_line)
    raw = tmp_path / 'rec.raw'
    raw.write_bytes(b'% evt 3.0\n% geometry 640x480\n% end\n' + bytes(64))

    def broken(self, payload, **kw):
        raise DecodeError('evt3 time beyond int64')
    monkeypatch.setattr(recordings.Evt3Decoder, 'decode', broken)
    with pytest.raises(RecordingError, match='rec.raw: evt3 time beyond int64'):
        list(recordings.iter_recording(raw))


def test_a_pattern_page_of_an_impossible_board_or_rate():
    from ibec3_ros.pattern import pattern_html
    with pytest.raises(ValueError, match='2x2'):
        pattern_html(cols=1, rows=5, rate_hz=30)
    with pytest.raises(ValueError, match='rate'):
        pattern_html(cols=9, rows=6, rate_hz=120)
