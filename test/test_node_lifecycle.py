"""The node starts, reports its status, and exits cleanly on SIGINT and SIGTERM."""

import json
import signal
import sys
import time
from pathlib import Path

import pytest

from conftest import helper

NODE = [str(Path(sys.prefix) / 'bin' / 'ibec3_node')]


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_node_reports_status_and_exits_cleanly(processes, sig):
    node = processes(NODE + ['--ros-args', '-r', '__ns:=/lifecycle', '-p',
                             'event_topic:=/nothing/here'])
    node.wait_for('waiting for events on /nothing/here', 30)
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


def test_invalid_parameter_is_refused_at_start(processes):
    node = processes(NODE + ['--ros-args', '-p', 'window_s:=-1.0'])
    code = node.wait(30)
    assert code != 0
    assert 'window_s' in node.output
