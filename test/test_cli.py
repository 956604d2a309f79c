"""The ibec3 command line: info, calibrate, simulate, errors."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import check_calibration_archive
from ibec3_ros.core.camera import ray_error
from ibec3_ros.core.camera_info import read_camera_info
from ibec3_ros.core.quality import REJECTION_HINTS
from ibec3_ros.resources import executable

IBEC3 = [executable('ibec3')]


def run(*args, timeout=300):
    return subprocess.run(IBEC3 + [str(a) for a in args], capture_output=True, text=True,
                          timeout=timeout)


def test_help_lists_every_subcommand():
    out = run('--help')
    assert out.returncode == 0
    for cmd in ('calibrate', 'info', 'simulate', 'play', 'pattern'):
        assert cmd in out.stdout
        assert run(cmd, '--help').returncode == 0


def test_python_m_sets_up_the_process_as_the_console_script_does():
    # OPENBLAS_NUM_THREADS counts only if set before numpy loads: importing the CLI must
    # not load it, and `python -m ibec3_ros.cli` must set it (the benches and tests run so).
    env = {k: v for k, v in os.environ.items() if k != 'OPENBLAS_NUM_THREADS'}
    probe = ('import atexit, os, runpy, sys\n'
             'import ibec3_ros.cli\n'
             'print("numpy loaded by the import:", "numpy" in sys.modules)\n'
             'atexit.register(lambda: print("blas threads:", '
             'os.environ.get("OPENBLAS_NUM_THREADS")))\n'
             'sys.argv = ["ibec3", "--version"]\n'
             'runpy.run_module("ibec3_ros.cli", run_name="__main__")\n')
    out = subprocess.run([sys.executable, '-c', probe], env=env, capture_output=True,
                         text=True, timeout=60)
    assert 'numpy loaded by the import: False' in out.stdout, out.stdout + out.stderr
    assert 'blas threads: 1' in out.stdout, out.stdout + out.stderr


def test_info_reproduces_reference_counts(shared_data):
    out = run('info', shared_data / 'real_davis346_libcaer_cmp', '--json')
    assert out.returncode == 0, out.stderr
    topic = json.loads(out.stdout)['inputs'][0]['event_topics'][0]
    assert (topic['off_events'], topic['on_events']) == (360223, 211043)
    assert (topic['width'], topic['height'], topic['encodings']) == (346, 260, ['libcaer_cmp'])
    text = run('info', shared_data / 'real_prophesee_evt3')
    assert text.returncode == 0 and 'ON 125183, OFF 218291' in text.stdout
    assert 'edge 0: 2078' in text.stdout and '640x480' in text.stdout


@pytest.mark.parametrize('kind', ['dvs', 'packet'])
def test_calibrate_a_simulated_bag(sim_bags, sim_recording, tmp_path, kind):
    yaml_path = tmp_path / 'cam.yaml'
    report = tmp_path / 'report.png'
    out = run('calibrate', sim_bags[kind], '--board', '8x6', '--square', '0.03', '-o',
              yaml_path, '--report', report, '--json', '--save', tmp_path / 'data')
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    archived = check_calibration_archive(tmp_path / 'data' / 'calibrationdata.tar.gz',
                                         yaml_path)
    assert summary['archive'] == str(tmp_path / 'data' / 'calibrationdata.tar.gz')
    assert archived['views'] == summary['views'] and archived['fx'] == summary['fx']
    assert summary['views'] >= 10 and summary['rms_px'] < 0.3
    assert set(summary['std']) >= {'fx', 'fy', 'cx', 'cy'}
    err = ray_error(sim_recording.camera, read_camera_info(yaml_path).camera, step_px=4)
    assert np.all(np.abs(err.focal_error_pct) < 2.0), err
    assert err.principal_point_error_px < 5.0, err
    # What the calibration expects of its own error, against the truth (loosely: one
    # recording is one draw of what the expectation averages).
    expected = summary['expected_ray_error_px']
    assert 0 < expected['covered_px'] <= expected['valid_px'] * 1.5 < 1.0
    assert err.mean_px < 5 * expected['valid_px'] + 0.05, (err, expected)
    assert report.stat().st_size > 20000 and report.read_bytes()[:4] == b'\x89PNG'


def test_calibrate_errors_are_clear(tmp_path, sim_recording):
    missing = run('calibrate', tmp_path / 'nope', '--board', '8x6', '--square', '0.03')
    assert missing.returncode == 2 and 'no bag' in missing.stderr
    # A bag without an event topic lists what it has.
    from rosbags.rosbag2 import Writer
    from ibec3_ros.io.msgdefs import typestore
    store = typestore()
    bag = tmp_path / 'strings'
    with Writer(bag, version=8) as writer:
        conn = writer.add_connection('/chatter', 'std_msgs/msg/String', typestore=store)
        msg = store.types['std_msgs/msg/String'](data='hi')
        writer.write(conn, 1, store.serialize_cdr(msg, 'std_msgs/msg/String'))
    none = run('calibrate', bag, '--board', '8x6', '--square', '0.03')
    assert none.returncode == 2 and '/chatter [std_msgs/msg/String]' in none.stderr
    # Too few views: a quarter of a second of data.
    from ibec3_ros.io.bag import write_event_bag
    short = write_event_bag(tmp_path / 'short', sim_recording.events.slice(0, 200000))
    few = run('calibrate', short, '--board', '8x6', '--square', '0.03', '-o', tmp_path / 'x.yaml')
    assert few.returncode == 2 and 'views' in few.stderr
    assert not (tmp_path / 'x.yaml').exists()


def test_simulate_writes_bag_and_ground_truth(tmp_path):
    out = run('simulate', '-o', tmp_path / 'sim', '--seconds', '0.3', '--type', 'packet',
              '--encoding', 'evt3', '--seed', '5')
    assert out.returncode == 0, out.stderr
    truth = read_camera_info(tmp_path / 'sim' / 'ground_truth.yaml')
    assert truth.camera.fx == pytest.approx(292.0)
    info = run('info', tmp_path / 'sim', '--json')
    topic = json.loads(info.stdout)['inputs'][0]['event_topics'][0]
    assert topic['encodings'] == ['evt3'] and topic['events'] > 10000
    again = run('simulate', '-o', tmp_path / 'sim', '--seconds', '0.3')
    assert again.returncode == 2 and 'exists' in again.stderr


def test_corrupt_and_empty_bags_are_clear_errors(shared_data, tmp_path):
    """Fuzzing found tracebacks: a huge mcap record length, and 'None' for an empty folder."""
    import struct
    src = next((shared_data / 'real_davis346_libcaer_cmp').glob('*.mcap')).read_bytes()
    records, pos = {}, 8
    while pos < len(src) - 8:
        records.setdefault(src[pos], pos)     # first record of each opcode
        pos += 9 + struct.unpack_from('<Q', src, pos + 1)[0]
    outcomes = set()
    # A chunk (6), a summary offset (13: a MemoryError, an OverflowError before) and the
    # footer (2).
    for k, at in enumerate(records[op] for op in (13, 6, 2)):
        for length in (2**62, 0):
            bad = bytearray(src)
            struct.pack_into('<Q', bad, at + 1, length)
            path = tmp_path / f'bad_{k}_{length}.mcap'
            path.write_bytes(bytes(bad))
            cmds = [['info', path]]
            if k == 0:
                cmds.append(['calibrate', path, '--board', '8x6', '--square', '0.03', '-o',
                             tmp_path / 'c.yaml'])
            for cmd in cmds:
                out = run(*cmd)
                assert 'Traceback' not in out.stderr, out.stderr
                assert out.returncode in (0, 2), out.stderr
                outcomes.add(out.returncode)
    assert 2 in outcomes
    assert not (tmp_path / 'c.yaml').exists()     # the DAVIS fixture has no board
    (tmp_path / 'empty').mkdir()
    empty = run('info', tmp_path / 'empty')
    assert empty.returncode == 2 and 'neither metadata.yaml nor' in empty.stderr


def test_parallel_and_sequential_calibrations_agree(sim_bags, tmp_path):
    """Worker processes take a time range each; the result must not depend on it much."""
    out = {}
    for jobs in (1, 2):
        res = run('calibrate', sim_bags['dvs'], '--board', '8x6', '--square', '0.03', '-o',
                  tmp_path / f'{jobs}.yaml', '--json', '--jobs', jobs)
        assert res.returncode == 0, res.stderr
        out[jobs] = json.loads(res.stdout)
    assert out[2]['windows'] >= out[1]['windows'] - 3
    assert abs(out[2]['views'] - out[1]['views']) <= 0.25 * out[1]['views']
    for key in ('fx', 'fy'):
        assert out[2][key] == pytest.approx(out[1][key], rel=0.01)


def test_a_failed_calibration_says_why_and_what_to_do(sim_recording, tmp_path):
    """A board size that is not the recording's: every window rejected, the counts and the
    two most frequent reasons as hints; --json gives the same as an object; -v every
    window's verdict. Exit code 2, no file written. (The first 3 s of the recording: every
    window is processed twice here.)"""
    from ibec3_ros.io.bag import write_event_bag
    from ibec3_ros.io.cdr import DVS_EVENT_ARRAY
    ev = sim_recording.events
    bag = write_event_bag(tmp_path / 'first_3s', ev.slice(0, int(np.searchsorted(ev.t, 3.0))),
                          msgtype=DVS_EVENT_ARRAY, topic='/dvs/events')
    args = ['calibrate', bag, '--board', '9x7', '--square', '0.03', '-o',
            tmp_path / 'x.yaml', '--no-progress']
    text = run(*args, '-v')
    assert text.returncode == 2
    assert not (tmp_path / 'x.yaml').exists()
    verdict_lines = [line for line in text.stdout.splitlines() if line.startswith('window ')]
    structured = run(*args, '--json', '-v')
    assert structured.returncode == 2
    failure = json.loads(structured.stdout)
    assert 'views' in failure['error']
    rejections = failure['rejections']
    assert failure['windows'] == len(verdict_lines) == len(failure['verdicts']) > 30
    assert failure['accepted'] == 0 and sum(rejections.values()) == failure['windows']
    assert [v['verdict'] for v in failure['verdicts']].count('accepted') == 0
    for reason, n in rejections.items():
        assert sum(line.endswith(' ' + reason) for line in verdict_lines) == n
    top = sorted(rejections.items(), key=lambda kv: (-kv[1], kv[0]))[:2]
    assert failure['hints'] == [f'{n} window{"s" if n != 1 else ""} {REJECTION_HINTS[r]}'
                                for r, n in top]
    hints = [line.strip()[len('hint: '):] for line in text.stderr.splitlines()
             if line.strip().startswith('hint: ')]
    assert hints == failure['hints']
    assert f'{failure["windows"]} windows: 0 accepted' in text.stderr
    assert 'board size' in hints[0]


def test_every_rejection_reason_has_a_hint():
    from ibec3_ros.core.quality import REJECTION_REASONS, rejection_hints
    assert set(REJECTION_HINTS) == set(REJECTION_REASONS)
    assert rejection_hints({'slow_motion': 218, 'blurry': 3, 'no_lattice': 40}) == [
        '218 windows too slow: move the board faster, or set target_motion to flashing for a '
        'static screen (--target-motion flashing)',
        f'40 windows {REJECTION_HINTS["no_lattice"]}']
    assert rejection_hints({'blurry': 1, 'slow_motion': 0}) == [
        f'1 window {REJECTION_HINTS["blurry"]}']


def test_play_stops_on_ctrl_c(processes, sim_bags):
    import signal
    from conftest import python
    player = processes(python('-m', 'ibec3_ros.cli', 'play', sim_bags['dvs'],
                              '--wait-subscriber', '0'))
    player.wait_for('^playing ', 30)
    player.wait_for('^played 100/', 30)
    assert player.stop(signal.SIGINT) == 130
    assert 'interrupted' in player.output and 'Traceback' not in player.output


def test_calibrate_text_output_with_model_and_camera_name(sim_bags, tmp_path):
    yaml_path = tmp_path / 'left.yaml'
    out = run('calibrate', sim_bags['packet'], '-o', yaml_path, '--model',
              'rational_polynomial', '--camera-name', 'left_cam', '--no-progress')
    assert out.returncode == 0, out.stderr
    assert 'using the board from the configuration: 8x6' in out.stderr
    lines = out.stdout.splitlines()
    assert lines[-1] == f'wrote {yaml_path}'
    assert any(line.startswith('RMS reprojection error') for line in lines)
    assert any(line.startswith('rational_polynomial ') for line in lines)
    info = read_camera_info(yaml_path)
    assert info.camera_name == 'left_cam' and info.camera.model == 'rational_polynomial'


def test_info_reports_bad_messages_and_no_event_topic(tmp_path):
    from rosbags.rosbag2 import Writer
    from ibec3_ros.io.cdr import EVENT_PACKET, serialize_event_packet
    from ibec3_ros.io.codecs import encode_libcaer_cmp
    from ibec3_ros.io.msgdefs import typestore
    bag = tmp_path / 'mixed'
    with Writer(bag, version=8) as writer:
        conn = writer.add_connection('/cam/events', EVENT_PACKET, typestore=typestore())
        t = np.arange(100, dtype=np.int64) * 1000 + 10**15
        good = encode_libcaer_cmp(np.arange(100) % 346, np.arange(100) % 260, t,
                                  np.ones(100, bool), time_base=10**15)
        for seq in range(5):
            writer.write(conn, 10**15 + seq * 10**6, serialize_event_packet(
                10**15 + seq, 'c', 346, 260, seq, 10**15, 'libcaer_cmp', good))
        writer.write(conn, 10**15 + 9 * 10**6, serialize_event_packet(
            10**15 + 9, 'c', 346, 260, 5, 10**15, 'libcaer_cmp', good[:-1]))   # odd length
    out = run('info', bag)
    assert out.returncode == 0, out.stderr
    assert '1 bad messages' in out.stdout and 'packets         6' in out.stdout
    assert 'events          500' in out.stdout
    strings = tmp_path / 'strings'
    from ibec3_ros.io.msgdefs import typestore as store
    with Writer(strings, version=8) as writer:
        conn = writer.add_connection('/chatter', 'std_msgs/msg/String', typestore=store())
        msg = store().types['std_msgs/msg/String'](data='hi')
        writer.write(conn, 1, store().serialize_cdr(msg, 'std_msgs/msg/String'))
    as_json = run('info', strings, '--json')
    assert as_json.returncode == 1
    assert json.loads(as_json.stdout)['inputs'][0]['event_topics'] == []
    text = run('info', strings)
    assert text.returncode == 1 and '/chatter [std_msgs/msg/String]' in text.stderr


def test_partial_boards_from_the_command_line():
    from ibec3_ros.cli import _calibration_config, build_parser
    parse = build_parser().parse_args
    assert _calibration_config(parse(['calibrate', 'a.bag', '--partial-boards'])).partial_boards
    assert not _calibration_config(parse(['calibrate', 'a.bag'])).partial_boards


def test_a_charuco_board_end_to_end(tmp_path):
    """ibec3 simulate a ChArUco board, ibec3 calibrate it with camera_calibration's terms,
    and ibec3 pattern prints one."""
    bag = tmp_path / 'charuco'
    out = run('simulate', '-o', bag, '--seconds', '3', '--seed', '2', '--board', '6x4',
              '--square', '0.04', '--marker', '0.03', '--aruco-dict', '4x4_50')
    assert out.returncode == 0, out.stderr
    assert 'board_type: charuco' in (bag / 'ground_truth.yaml').read_text()
    result = run('calibrate', bag, '--board', '6x4', '--square', '0.04', '--board-type',
                 'charuco', '--marker', '0.03', '--aruco-dict', '4x4_50', '-o',
                 tmp_path / 'c.yaml', '--json', '--no-progress', '-j', '1')
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary['views'] >= 10 and summary['rejections'].get('markers_not_found', 0) > 0
    truth = read_camera_info(bag / 'ground_truth.yaml').camera
    estimate = read_camera_info(tmp_path / 'c.yaml').camera
    # 3 s, one seed: 22 views, 0.35 px here (6 s: 37, 0.31 px); a lattice numbered
    # wrongly gives pixels.
    assert ray_error(truth, estimate).mean_px < 1.0
    wrong = run('calibrate', bag, '--board', '6x4', '--square', '0.04', '--board-type',
                'charuco', '--marker', '0.05')
    assert wrong.returncode == 2 and 'smaller than its square' in wrong.stderr
    svg = run('pattern', '--board-type', 'charuco', '--board', '6x4', '--square', '0.04',
              '-o', tmp_path / 'b.svg')
    assert svg.returncode == 0 and '--board-type charuco' in svg.stdout
    assert (tmp_path / 'b.svg').read_text().startswith('<?xml')
