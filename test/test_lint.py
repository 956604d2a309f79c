"""The code follows the project's flake8 settings (setup.cfg: ament-like, 99 columns)."""

import subprocess
import sys

from conftest import ROOT


def test_flake8_is_clean():
    out = subprocess.run([sys.executable, '-m', 'flake8', 'ibec3_ros', 'test', 'benchmarks',
                          'launch'], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
