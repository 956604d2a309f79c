"""The whole core pipeline on a simulated recording: accuracy within loose bounds."""

import numpy as np

from ibec3_ros.config import Ibec3Config
from ibec3_ros.core import CalibrationSession, iter_windows, ray_error
from ibec3_ros.core.quality import REJECTION_REASONS


def test_session_calibrates_a_simulated_recording(sim_recording):
    cfg = Ibec3Config()
    session = CalibrationSession(cfg, 346, 260)
    results, estimate_at_20 = [], []
    for w in iter_windows(sim_recording.events, window_s=cfg.window_s,
                          overlap=cfg.window_overlap):
        results.append(session.process(w))
        if not estimate_at_20 and len(session.views) >= 20:
            estimate_at_20.append(session.estimate)
    # Offline, the interim estimate is made before the next window (not in a thread, so
    # that a recording always gives the same result).
    assert estimate_at_20 and estimate_at_20[0] is not None
    st = session.stats
    assert st.windows_processed == len(results)
    assert st.windows_accepted + sum(st.rejections.values()) == st.windows_processed
    assert set(st.rejections) <= set(REJECTION_REASONS)
    assert st.windows_accepted >= 20
    assert all(r.reason is not None or r.detection is not None for r in results)
    res = session.calibrate(require_ready=False)
    err = ray_error(sim_recording.camera, res.camera, step_px=4)
    # Loose bounds, so that a real regression fails; the benchmark measures the targets.
    assert np.all(np.abs(err.focal_error_pct) < 2.0), err
    assert err.principal_point_error_px < 5.0, err
    assert err.mean_px < 2.0, err
    assert res.rms_px < 0.3


_EXIT_DURING_ESTIMATE = '''
import atexit
import numpy as np
from ibec3_ros.config import Ibec3Config
from ibec3_ros.core import CalibrationSession
from ibec3_ros.sim import Trajectory, preset
from ibec3_ros.core.views import View
spec = preset('davis346_paper', duration_s=8.0, seed=1)
traj = Trajectory(spec, np.random.default_rng(1))
session = CalibrationSession(Ibec3Config(), 346, 260)
for k, t in enumerate(np.linspace(0.2, 7.8, 40)):
    session.views.views.append(View(traj.project_corners(t), np.zeros(4), 1.0, k, k))
atexit.register(lambda: print('estimate done:', session.estimate is not None, flush=True))
assert session.update_estimate() is not None
'''


def test_exit_waits_for_the_interim_estimate():
    """A run that ends while the interim estimate is being computed exits cleanly: the
    interpreter waits for it (a daemon thread inside OpenCV at finalization aborts the
    process now and then, exit 134)."""
    import subprocess
    import sys
    done = subprocess.run([sys.executable, '-c', _EXIT_DURING_ESTIMATE], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert 'estimate done: True' in done.stdout, done.stdout
