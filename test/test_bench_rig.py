"""The rig benchmark's pose errors (benchmarks/rig.py): what its table reports."""

import numpy as np
import pytest

from benchmarks.rig import _pose_errors
from ibec3_ros import sim as S
from ibec3_ros.core.camera import ray_error
from ibec3_ros.sim.rig import RigCamera


def test_pose_errors_in_the_cameras_frames_leave_out_what_the_intrinsics_turn():
    """Cameras whose principal points are off turn their frames; extrinsics estimated
    with those intrinsics are the turned frames' pose: exact there, off against the
    true frames by about the two turns."""
    cam = S.PRESETS['davis346_paper'].camera
    truth = RigCamera(cam, rotation_deg=(0.3, -3.0, 0.4), translation_m=(-0.1, 0.001, 0.002))
    left = ray_error(cam, cam.with_K(cam.K + [[0, 0, 1.5], [0, 0, 0], [0, 0, 0]]), step_px=4)
    right = ray_error(cam, cam.with_K(cam.K + [[0, 0, 0], [0, 0, -2], [0, 0, 0]]), step_px=4)
    a0, a1 = left.rotation, right.rotation
    R, t = a1.T @ truth.rotation @ a0, a1.T @ np.asarray(truth.translation_m)
    errors = _pose_errors(truth, R, t, (left, right))
    assert errors['rotation_err_deg_in_frames'] < 1e-9
    assert errors['translation_err_pct_in_frames'] < 1e-9
    # 1.5 px and 2 px of principal point at f = 292 px: turns of 0.29 and 0.39 deg, about
    # different axes; camera 1's turn is about x, which the baseline (along x) hardly sees.
    assert 0.3 < errors['rotation_err_deg'] < 0.6
    assert 0 < errors['translation_err_pct'] < 0.1
    plain = _pose_errors(truth, truth.rotation, np.asarray(truth.translation_m))
    assert plain == pytest.approx({'rotation_err_deg': 0.0, 'translation_err_pct': 0.0},
                                  abs=1e-9)
