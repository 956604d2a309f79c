"""The frame-based reference: intensity frames of the same motion, calibrated conventionally.

What the paper uses as ground truth (DAVIS346 APS frames through Kalibr or OpenCV):
frames rendered by the simulator along the same trajectory, with an exposure time
(motion blur) and 8-bit noise, corners by ``cv2.findChessboardCornersSB`` with its
accuracy flag (a ChArUco board's by OpenCV's ChArUco detector), views chosen by the
same camera_calibration coverage rule, ``cv2.calibrateCameraExtended``.
"""

from __future__ import annotations

import numpy as np

from ibec3_ros.core.calibration import CalibrationResult, calibrate
from ibec3_ros.core.frames import find_frame_corners, frame_detection
from ibec3_ros.sim import SimulationResult
from ibec3_ros.sim.frames import render_frame
from ibec3_ros.config import Ibec3Config
from ibec3_ros.core.pipeline import calibration_options, view_database

__all__ = ['frame_calibration']

# camera_calibration's L1 distance in (X, Y, Size, Skew) a new view needs from the kept ones.
CAMERA_CALIBRATION_DISTANCE = 0.2


def frame_calibration(sim: SimulationResult, *, rate_hz: float = 25.0, exposure_s: float = 0.005,
                      noise: float = 0.01, model: str = 'plumb_bob', seed: int = 0
                      ) -> tuple[CalibrationResult, int, int]:
    """Calibrate from rendered frames; return (result, frames detected, views used)."""
    spec = sim.spec
    cam = spec.camera
    board = spec.board
    rng = np.random.default_rng(seed)
    rays = cam.pixel_rays()
    # The views a ROS user gets from camera_calibration with these frames: its own
    # coverage distance, whatever this package's default.
    cfg = Ibec3Config(**board.config_params, coverage_min_distance=CAMERA_CALIBRATION_DISTANCE)
    cols, rows = cfg.corner_grid
    db = view_database(cfg, cam.width, cam.height)
    detected = 0
    for k, t in enumerate(np.arange(exposure_s + 1e-3, spec.duration_s, 1.0 / rate_hz)):
        # Exposed from t - exposure to t.
        frame = render_frame(spec, sim.trajectory, float(t) - exposure_s / 2,
                             exposure_s=exposure_s, noise=noise, rng=rng, rays=rays)
        corners = find_frame_corners(frame, cols, rows, cfg.marker_board, opencv_only=True)
        if corners is None:
            continue
        detected += 1
        det = frame_detection(corners, cols, rows)
        # Time of the view: the middle of the exposure (only for reporting).
        db.offer(det, sharpness_px=1.0, t_ref_ns=int((t - exposure_s / 2) * 1e9),
                 window_index=k)
    result = calibrate([v.corners for v in db.views], cfg.board_points, (cam.width, cam.height),
                       **calibration_options(Ibec3Config(distortion_model=model)))
    return result, detected, len(db.views)
