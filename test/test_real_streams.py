"""The real DAVIS346 driver recording through the whole pipeline, offline and through the
node: no exception, and every window's verdict counted."""

import json
import subprocess

from conftest import helper, python
from ibec3_ros.resources import executable


def test_real_davis346_offline_every_window_counted(shared_data):
    bag = shared_data / 'real_davis346_libcaer_cmp'
    out = subprocess.run([executable('ibec3'), 'calibrate', str(bag), '--board', '8x6',
                          '--json', '-v', '-j', '1'], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode in (0, 2) and 'Traceback' not in out.stderr, out.stderr
    summary = json.loads(out.stdout)
    windows = summary['windows']
    assert windows >= 10          # 1 s of events in 0.1 s windows, 25 % overlap
    assert summary['accepted'] + sum(summary['rejections'].values()) == windows
    assert len(summary['verdicts']) == windows
    counted = sum(v['verdict'] != 'accepted' for v in summary['verdicts'])
    assert counted == sum(summary['rejections'].values())


def test_real_davis346_through_the_node(processes, shared_data):
    bag = shared_data / 'real_davis346_libcaer_cmp'
    node = processes([executable('ibec3_node'), '--ros-args', '-r', '__ns:=/real',
                      '-p', 'event_topic:=/event_camera/events'])
    node.wait_for('waiting for events', 30)
    player = processes(python('-m', 'ibec3_ros.cli', 'play', bag))
    player.wait_for('^done', 60)
    status = processes(helper('echo_status.py', '/real/ibec3/status', 1))
    status.wait_for('^STATUS ', 20)
    values = json.loads(status.lines[-1][len('STATUS '):])['values']
    processed = int(values['windows_processed'])
    rejected = sum(int(v) for k, v in values.items() if k.startswith('rejected.'))
    assert processed >= 8, values
    assert int(values['windows_accepted']) + rejected == processed
    assert values['sensor'] == '346x260' and int(values['worker_errors']) == 0
    assert int(values['bad_messages']) == 0
    assert 'Traceback' not in node.output
