"""The frame-based reference: intensity frames of the same motion, calibrated conventionally.

What the paper uses as ground truth (DAVIS346 APS frames through Kalibr or OpenCV):
frames rendered by the simulator along the same trajectory, with an exposure time
(motion blur) and 8-bit noise, corners by ``cv2.findChessboardCornersSB``, views chosen
by the same camera_calibration coverage rule, ``cv2.calibrateCameraExtended``.
"""

from __future__ import annotations

import cv2
import numpy as np

from ibec3_ros.core.calibration import CalibrationResult, calibrate
from ibec3_ros.core.corners import BoardDetection, order_grid, object_points
from ibec3_ros.sim import SimulationResult, render_intensity
from ibec3_ros.config import Ibec3Config
from ibec3_ros.core.pipeline import calibration_options, view_database

__all__ = ['render_frame', 'frame_calibration']


def render_frame(sim: SimulationResult, t: float, *, exposure_s: float, noise: float,
                 rng: np.random.Generator, rays: np.ndarray) -> np.ndarray:
    """An 8-bit frame exposed from t - exposure to t (average of sub-renders)."""
    spec = sim.spec
    steps = max(1, int(np.ceil(exposure_s / 1e-3)))
    times = t - exposure_s * (np.arange(steps) + 0.5) / steps if exposure_s > 0 else [t]
    acc = np.zeros((spec.camera.height, spec.camera.width), np.float64)
    for ti in times:
        R, T = sim.trajectory.pose(float(ti))
        acc += render_intensity(spec, R, T, rays)
    img = acc / len(times)
    img = img + rng.normal(0.0, noise, img.shape)
    return np.clip(img * 255.0, 0, 255).astype(np.uint8)


def frame_calibration(sim: SimulationResult, *, rate_hz: float = 25.0, exposure_s: float = 0.005,
                      noise: float = 0.01, model: str = 'plumb_bob', seed: int = 0
                      ) -> tuple[CalibrationResult, int, int]:
    """Calibrate from rendered frames; return (result, frames detected, views used)."""
    spec = sim.spec
    cam = spec.camera
    board = spec.board
    rng = np.random.default_rng(seed)
    rays = cam.pixel_rays()
    db = view_database(Ibec3Config(board_cols=board.cols, board_rows=board.rows), cam.width,
                       cam.height)
    detected = 0
    flags = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
    for k, t in enumerate(np.arange(exposure_s + 1e-3, spec.duration_s, 1.0 / rate_hz)):
        frame = render_frame(sim, float(t), exposure_s=exposure_s, noise=noise, rng=rng, rays=rays)
        found, corners = cv2.findChessboardCornersSB(frame, (board.cols, board.rows), flags=flags)
        if not found:
            continue
        detected += 1
        grid = order_grid(corners.reshape(board.rows, board.cols, 2).astype(np.float64))
        det = BoardDetection(grid.reshape(-1, 2), board.cols, board.rows, 0.0, 0.0, 0.0, 0.0,
                             1.0, np.zeros(2), np.zeros(2))
        # Time of the view: the middle of the exposure (only for reporting).
        db.offer(det, sharpness_px=1.0, t_ref_ns=int((t - exposure_s / 2) * 1e9),
                 window_index=k)
    obj = object_points(board.cols, board.rows, board.square_size_m)
    result = calibrate([v.corners for v in db.views], obj, (cam.width, cam.height),
                       **calibration_options(Ibec3Config(distortion_model=model)))
    return result, detected, len(db.views)
