"""The README's first command, ``make demo`` (``python -m ibec3_ros.demo``), on a short
recording: it simulates, starts the node, replays, calibrates, prints the error, and
leaves no process behind."""

import json
import re

from conftest import PLAY_RATE, python


def test_the_demo_calibrates_and_reports_the_error(processes, tmp_path):
    demo = processes(python('-m', 'ibec3_ros.demo', '--seconds', '4', '--seed', '2',
                            '--rate', PLAY_RATE, '--cache', tmp_path / 'cache',
                            '--output', tmp_path / 'out'))
    assert demo.wait(300) == 0, demo.output[-3000:]
    out = demo.output
    for step in ('[1/4] simulating', '[2/4] starting ibec3_node', '[3/4] playing',
                 '[4/4] calling /ibec3/calibrate'):
        assert step in out
    figures = json.loads(next(line for line in out.splitlines()
                              if line.startswith('{"focal_error_pct"')))
    # 4 s (seed 2): 24 views, focal +0.07 %, 0.18 px, 0.061 px here on December 20.
    assert max(abs(v) for v in figures['focal_error_pct']) < 1.0
    assert figures['principal_point_error_px'] < 3.0 and figures['ray_error_px'] < 0.5
    assert (tmp_path / 'out' / 'davis346.yaml').is_file()
    assert re.search(r'done in \d+ s', out)
