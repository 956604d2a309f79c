"""The whole core pipeline on a simulated recording: accuracy within loose bounds."""

import numpy as np

from ibec3_ros.config import Ibec3Config
from ibec3_ros.core import CalibrationSession, iter_windows, ray_error
from ibec3_ros.core.quality import REJECTION_REASONS


def test_session_calibrates_a_simulated_recording(sim_recording):
    cfg = Ibec3Config()
    session = CalibrationSession(cfg, 346, 260)
    results = [session.process(w) for w in iter_windows(
        sim_recording.events, window_s=cfg.window_s, overlap=cfg.window_overlap)]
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
