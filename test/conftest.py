"""Test harness: DDS on loopback, one domain per session, and processes that always stop.

Every test process inherits ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, a random
``ROS_DOMAIN_ID`` for this session and a temporary ``ROS_HOME``, set before any test
runs. ROS tests start nodes and helpers as separate processes through the
:func:`processes` fixture, which stops each one by its PID (SIGINT, then SIGTERM, then
SIGKILL) when the test ends, whether it passed or failed.
"""

from __future__ import annotations

import atexit
import json
import os
from pathlib import Path
import random
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time

import pytest

ROOT = Path(__file__).resolve().parent.parent
HELPERS = Path(__file__).resolve().parent / 'helpers'
# Beside the repository; under make mutation the tree is a copy in mutants/, one deeper.
SHARED_DATA = Path(os.environ.get('IBEC3_SHARED_DATA', (
    ROOT.parent.parent if ROOT.name == 'mutants' else ROOT.parent) / 'shared' / 'data'))

_SESSION_HOME = tempfile.mkdtemp(prefix='ibec3-test-ros-home-')
# Each process (the xdist controller and every worker) removes the home it made.
atexit.register(shutil.rmtree, _SESSION_HOME, ignore_errors=True)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('IBEC3_TEST_DOMAIN', str(random.SystemRandom().randint(1, 100)))
# Under pytest-xdist (make test: two workers) each worker gets a domain of its own: two
# tests of the same topics (/event_camera/events) in two workers must not hear each other.
_WORKER = int(os.environ.get('PYTEST_XDIST_WORKER', 'gw0')[2:] or 0)
os.environ['ROS_DOMAIN_ID'] = str(int(os.environ['IBEC3_TEST_DOMAIN']) + 101 * _WORKER)
os.environ['ROS_HOME'] = _SESSION_HOME
os.environ['ROS_LOG_DIR'] = os.path.join(_SESSION_HOME, 'log')
os.environ.setdefault('PYTHONUNBUFFERED', '1')
# As a sourced ROS environment would: the venv is the install prefix of the interfaces.
os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)


if ROOT.name == 'mutants':
    # make mutation (mutmut runs a copy of the tree in mutants/): the first failing
    # example kills a mutant; shrinking it (many more runs) would take most of the hour.
    # The property tests also draw fewer examples there (IBEC3_MUTATION): a mutant they
    # kill is killed; one that survives is conservatively counted as a survivor.
    os.environ['IBEC3_MUTATION'] = '1'
    from hypothesis import Phase, settings
    settings.register_profile('mutation', phases=[Phase.explicit, Phase.reuse,
                                                  Phase.generate], deadline=None)
    settings.load_profile('mutation')


class Proc:
    """A child process whose output is collected line by line."""

    def __init__(self, args: list[str], env: dict[str, str] | None = None) -> None:
        self.args = args
        self.lines: list[str] = []
        self._cond = threading.Condition()
        self.popen = subprocess.Popen(
            args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            env={**os.environ, **(env or {})}, cwd=str(ROOT), start_new_session=True)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    @property
    def pid(self) -> int:
        return self.popen.pid

    def _read(self) -> None:
        for line in self.popen.stdout:
            with self._cond:
                self.lines.append(line.rstrip('\n'))
                self._cond.notify_all()

    @property
    def output(self) -> str:
        with self._cond:
            return '\n'.join(self.lines)

    def wait_for(self, pattern: str, timeout: float = 30.0) -> re.Match:
        """Wait until a line matches ``pattern``; fail with the output otherwise."""
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout
        seen = 0
        with self._cond:
            while True:
                for line in self.lines[seen:]:
                    m = regex.search(line)
                    if m:
                        return m
                seen = len(self.lines)
                left = deadline - time.monotonic()
                if left <= 0 or (self.popen.poll() is not None and seen == len(self.lines)):
                    break
                self._cond.wait(min(left, 0.2))
        raise AssertionError(f'{pattern!r} not seen from {self.args[-1]} within {timeout} s '
                             f'(exit {self.popen.poll()}):\n{self.output[-4000:]}')

    def wait(self, timeout: float = 60.0) -> int:
        code = self.popen.wait(timeout)
        self._reader.join(2)
        return code

    def stop(self, sig: int = signal.SIGINT, timeout: float = 5.0) -> int | None:
        """Stop this process (by PID), escalating to SIGKILL; return its exit code."""
        if self.popen.poll() is None:
            for s, wait in ((sig, timeout), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
                try:
                    os.kill(self.pid, s)
                except ProcessLookupError:
                    break
                try:
                    self.popen.wait(wait)
                    break
                except subprocess.TimeoutExpired:
                    continue
        self._reader.join(2)
        return self.popen.poll()


@pytest.fixture
def processes():
    """Start processes with ``processes(args)``; all are stopped when the test ends."""
    started: list[Proc] = []

    def start(args: list[str], env: dict[str, str] | None = None) -> Proc:
        proc = Proc([str(a) for a in args], env)
        started.append(proc)
        return proc

    yield start
    for proc in reversed(started):
        proc.stop()


def python(*args: str | Path) -> list[str]:
    """Command line running this interpreter (the venv's) with arguments."""
    return [sys.executable, *[str(a) for a in args]]


def helper(name: str, *args) -> list[str]:
    return python(HELPERS / name, *args)


# The node tests check what the node does with a stream, not how fast it does it (that
# is `make bench node` / `live`): bags are replayed at half speed, so that a machine two
# or three times slower than ours, or one whose other core runs another test, still
# processes most windows instead of dropping them as a live node must.
PLAY_RATE = 0.5


def play(*args: str | Path) -> list[str]:
    """Command line of ``ibec3 play`` at :data:`PLAY_RATE` of real time."""
    return python('-m', 'ibec3_ros.cli', 'play', *args, '--rate', str(PLAY_RATE))


def fit(image_points, object_points, image_size, **options):
    """``core.calibration.calibrate`` with the configuration's options (model, fix_k3,
    outlier_mads from config/ibec3.yaml) unless given."""
    from ibec3_ros.config import Ibec3Config
    from ibec3_ros.core.calibration import calibrate
    from ibec3_ros.core.pipeline import calibration_options
    return calibrate(image_points, object_points, image_size,
                     **{**calibration_options(Ibec3Config()), **options})


@pytest.fixture(scope='session')
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f'{SHARED_DATA} is absent: the real recordings are not available here')
    return SHARED_DATA


@pytest.fixture(scope='session')
def sim_cache(tmp_path_factory) -> Path:
    """A folder shared by the whole session for simulated recordings."""
    return tmp_path_factory.mktemp('sim')


SIM_SECONDS = 8.0


def shared_simulation(tmp_path_factory, spec):
    """``simulate(spec)``, run once for the whole session: under pytest-xdist the first
    worker to ask simulates and stores it, the others wait for it and load it (a
    simulation costs up to a minute; the workers' folders share a parent, pytest's own
    per-run folder)."""
    import fcntl
    import hashlib
    import pickle
    from ibec3_ros.sim import simulate
    if 'PYTEST_XDIST_WORKER' not in os.environ:
        return simulate(spec)
    key = hashlib.sha256(repr(spec).encode()).hexdigest()[:16]
    folder = tmp_path_factory.getbasetemp().parent / 'shared-simulations'
    folder.mkdir(exist_ok=True)
    stored = folder / f'{key}.pickle'
    with open(folder / f'{key}.lock', 'w') as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if stored.exists():
            with open(stored, 'rb') as f:
                return pickle.load(f)
        result = simulate(spec)
        partial = stored.with_suffix('.partial')
        with open(partial, 'wb') as f:
            pickle.dump(result, f, protocol=pickle.HIGHEST_PROTOCOL)
        partial.rename(stored)
        return result


@pytest.fixture(scope='session')
def sim_recording(tmp_path_factory):
    """An 8 s simulated DAVIS346 recording of the paper's lens (one per test session)."""
    from ibec3_ros.sim import preset
    return shared_simulation(tmp_path_factory,
                             preset('davis346_paper', duration_s=SIM_SECONDS, seed=3))


@pytest.fixture(scope='session')
def sim_bags(sim_recording, sim_cache) -> dict[str, Path]:
    """The simulated recording as bags: 'dvs' (EventArray, sqlite3), 'packet' (EventPacket
    libcaer_cmp, mcap)."""
    from ibec3_ros.io.bag import write_event_bag
    from ibec3_ros.io.cdr import DVS_EVENT_ARRAY, EVENT_PACKET
    ev = sim_recording.events
    return {
        'dvs': write_event_bag(sim_cache / 'sim_dvs', ev, msgtype=DVS_EVENT_ARRAY,
                               topic='/dvs/events', overwrite=True),
        'packet': write_event_bag(sim_cache / 'sim_packet', ev, msgtype=EVENT_PACKET,
                                  encoding='libcaer_cmp', topic='/event_camera/events',
                                  storage='mcap', overwrite=True),
    }


def check_calibration_archive(path: Path, yaml_path: Path | None = None) -> dict:
    """Open a calibrationdata.tar.gz and check it is complete: one decodable IWE PNG and
    one corners CSV per view, ost.yaml (the same as ``yaml_path`` if given), report.png
    and summary.json. Return the summary."""
    import tarfile

    import cv2
    import numpy as np
    import yaml as pyyaml

    with tarfile.open(path, 'r:gz') as tar:
        files = {m.name: tar.extractfile(m).read() for m in tar.getmembers()}
    summary = json.loads(files['summary.json'])
    n = summary['views']
    assert n >= 1
    expected = ({f'iwe-{k:03d}.png' for k in range(n)} | {f'corners-{k:03d}.csv'
                                                          for k in range(n)}
                | {'ost.yaml', 'report.png', 'summary.json'})
    assert set(files) == expected, sorted(set(files) ^ expected)
    width, height = summary['width'], summary['height']
    corners_per_view = summary['board_cols'] * summary['board_rows']
    for k in range(n):
        image = cv2.imdecode(np.frombuffer(files[f'iwe-{k:03d}.png'], np.uint8),
                             cv2.IMREAD_UNCHANGED)
        assert image is not None and image.shape == (height, width)
        rows = files[f'corners-{k:03d}.csv'].decode().splitlines()
        assert rows[0] == 'x,y' and len(rows) == 1 + corners_per_view
        xy = np.array([[float(v) for v in r.split(',')] for r in rows[1:]])
        assert np.all((xy >= -0.5) & (xy <= [width - 0.5, height - 0.5]))
    assert files['report.png'][:4] == b'\x89PNG'
    ost = pyyaml.safe_load(files['ost.yaml'])
    assert ost['camera_matrix']['data'][0] == pytest.approx(summary['fx'])
    if yaml_path is not None:
        assert files['ost.yaml'] == Path(yaml_path).read_bytes()
    return summary


def centre_only_views(camera, n=25, noise=0.15, seed=0):
    """Synthetic corners of an 8x6 board (3 cm squares) that never reach the image's
    periphery (a wide lens, a board kept central): (views, object points)."""
    import numpy as np

    from ibec3_ros.core.corners import object_points
    from ibec3_ros.sim import rotation_matrix
    rng = np.random.default_rng(seed)
    obj = object_points(8, 6, 0.03)
    views = []
    while len(views) < n:
        R = rotation_matrix(*np.radians(rng.uniform(-25, 25, 3)))
        T = np.array([rng.uniform(-0.08, 0.08), rng.uniform(-0.06, 0.06),
                      rng.uniform(0.5, 0.7)]) - R @ np.array([0.105, 0.075, 0])
        pts = camera.project(obj @ R.T + T)
        if pts.min() >= 0 and pts[:, 0].max() < camera.width and pts[:, 1].max() < camera.height:
            views.append(pts + rng.normal(0, noise, pts.shape))
    return views, obj


def paint_svg(svg: str, px_per_mm: float):
    """An SVG page of black rectangles (``ibec3 pattern``'s) painted on white, 8-bit, at
    ``px_per_mm`` (a rectangle's edges rounded to whole pixels)."""
    import numpy as np
    w_mm, h_mm = (float(v) for v in re.search(r'viewBox="0 0 ([\d.]+) ([\d.]+)"', svg).groups())
    image = np.ones((int(round(h_mm * px_per_mm)), int(round(w_mm * px_per_mm))))
    for x, y, w, h in re.findall(r'<rect x="([\d.]+)" y="([\d.]+)" width="([\d.]+)" '
                                 r'height="([\d.]+)"/>', svg):
        x0, y0 = float(x) * px_per_mm, float(y) * px_per_mm
        x1, y1 = x0 + float(w) * px_per_mm, y0 + float(h) * px_per_mm
        image[int(round(y0)):int(round(y1)), int(round(x0)):int(round(x1))] = 0
    return (image * 255).astype(np.uint8)


def still_board(board, angles_rad, translation_m, *, background=None):
    """``board`` (a sim BoardSpec) held still before the paper preset's DAVIS346, rotated
    by ``angles_rad`` (rotation_matrix's) at ``translation_m`` (camera frame, metres).

    Returns (spec, reflectance (H, W) float32, true corners (K, 2) pixels by ID);
    ``background`` replaces the sensor preset's (a screen's black around the board)."""
    from dataclasses import replace

    import numpy as np

    from ibec3_ros.sim import board_object_points, preset
    from ibec3_ros.sim.motion import rotation_matrix
    from ibec3_ros.sim.render import render_intensity
    spec = preset('davis346_paper', board=board)
    if background is not None:
        spec = replace(spec, sensor=replace(spec.sensor, background=background))
    R, T = rotation_matrix(*angles_rad), np.asarray(translation_m, float)
    truth = spec.camera.project(board_object_points(board) @ R.T + T)
    return spec, render_intensity(spec, R, T), truth
