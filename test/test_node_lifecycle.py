"""The node starts, reports its status, and exits cleanly on SIGINT and SIGTERM; its
worker processes go with it, even when it is killed outright."""

import json
from pathlib import Path
import signal
import time

import pytest

from ibec3_ros.resources import executable
from conftest import helper

NODE = [executable('ibec3_node')]


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_node_reports_status_and_exits_cleanly(processes, sig):
    node = processes(NODE + ['--ros-args', '-r', '__ns:=/lifecycle', '-p',
                             'event_topic:=/nothing/here', '-p', 'worker_processes:=1'])
    node.wait_for('waiting for events on /nothing/here', 30)
    workers = [int(node.wait_for(r'1 window worker process started \(PID (\d+)\)', 30)[1])]
    assert set(workers) <= set(_children(node.pid))
    status = processes(helper('echo_status.py', '/lifecycle/ibec3/status', 1))
    line = status.wait_for('^STATUS ', 30)
    record = json.loads(status.lines[-1][len('STATUS '):]) if status.lines[-1].startswith(
        'STATUS') else None
    assert record is not None and record['message'] == 'waiting for events'
    assert record['values']['event_type'] == 'waiting for a publisher'
    assert line is not None
    start = time.monotonic()
    code = node.stop(sig, timeout=5.0)
    elapsed = time.monotonic() - start
    assert code == 0, node.output[-2000:]
    assert elapsed < 2.0, f'exit took {elapsed:.2f} s'
    assert 'Traceback' not in node.output and 'terminate called' not in node.output
    assert not _running(workers, 5.0)


def _children(pid: int) -> list[int]:
    """PIDs of a process's children (Linux's /proc)."""
    return [int(p) for p in Path(f'/proc/{pid}/task/{pid}/children').read_text().split()]


def _running(pids: list[int], timeout: float) -> list[int]:
    """Those of ``pids`` still running (not gone, not zombies) after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        alive = []
        for pid in pids:
            try:
                state = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0]
            except (OSError, IndexError):
                continue
            if state != 'Z':
                alive.append(pid)
        if not alive or time.monotonic() > deadline:
            return alive
        time.sleep(0.1)


def test_a_kalibr_target_file_gives_the_board_and_parameters_given_win(processes, tmp_path):
    target = tmp_path / 'april_6x6.yaml'
    target.write_text("target_type: 'aprilgrid'\ntagCols: 6\ntagRows: 6\ntagSize: 0.088\n"
                      "tagSpacing: 0.3\n")
    node = processes(NODE + ['--ros-args', '-r', '__ns:=/target', '-p',
                             'event_topic:=/nothing/here', '-p', f'target_file:={target}',
                             '-p', 'board_rows:=5'])
    node.wait_for('waiting for events on .*AprilGrid of 6x5 tags of 0.088 m, spacing 0.3', 30)
    missing = processes(NODE + ['--ros-args', '-r', '__ns:=/missing', '-p',
                                f'target_file:={tmp_path / "nothing.yaml"}'])
    assert missing.wait(30) == 2
    assert any(line.startswith('ibec3_node: ') and 'nothing.yaml' in line
               for line in missing.lines)


def test_worker_processes_go_with_a_node_killed_outright(processes, tmp_path):
    node = processes(NODE + ['--ros-args', '-r', '__ns:=/killed', '-p',
                             'event_topics:=[/left/events, /right/events]', '-p',
                             f'camera_info_url:=file://{tmp_path}/${{NAME}}.yaml'])
    # Once started: a worker still starting up ends with its parent anyway (its pipe).
    started = node.wait_for(r'2 window worker processes started \(PID (\d+), (\d+)\)', 30)
    workers = [int(pid) for pid in started.groups()]
    assert set(workers) <= set(_children(node.pid))     # a rig of two: one each
    node.stop(signal.SIGKILL)
    assert not _running(workers, 5.0)


@pytest.mark.parametrize('param, named', [
    ('window_s:=-1.0', 'window_s'),                 # out of range (our check)
    ('board_cols:=eight', 'board_cols'),            # wrong type (ROS's check)
    ('window_s:=true', 'window_s'),                 # wrong type for a float
    ('objective:=sharpness', 'objective'),          # not one of the choices
    ('camera_name:=my-cam', 'camera_name'),         # camera_info_manager's rule
    ('camera_info_url:=http://x/c.yaml', 'camera_info_url'),
    ('camera_info_url:=file://relative.yaml', 'absolute'),
    ('sensor_width:=346', 'sensor_width'),          # one of the pair alone
    ('event_topics:=[/left/events]', 'event_topics'),             # a rig of one
    (('event_topics:=[/l/events, /r/events]', 'camera_info_url:=file:///tmp/c.yaml'),
     '${NAME}')])                                   # one file for both cameras
def test_invalid_parameter_is_one_clear_line_and_exit_code_2(processes, param, named):
    params = param if isinstance(param, tuple) else (param,)
    node = processes(NODE + ['--ros-args', *[a for p in params for a in ('-p', p)]])
    code = node.wait(30)
    assert code == 2, node.output
    assert named in node.output
    assert 'Traceback' not in node.output and 'terminate called' not in node.output
    assert any(line.startswith('ibec3_node: ') and named in line for line in node.lines)


def test_integers_are_accepted_for_float_parameters(processes):
    node = processes(NODE + ['--ros-args', '-r', '__ns:=/ints', '-p', 'window_s:=1',
                             '-p', 'event_topic:=/nothing/here'])
    node.wait_for('waiting for events', 30)
    proc = processes(helper('set_parameters.py', '/ints/ibec3', 'min_speed_px_s:=60'))
    out = json.loads(proc.wait_for('^PARAMS ', 40).string[len('PARAMS '):])
    assert out['results'][0]['successful'], out
    assert out['values'] == [60.0]
