"""Intensity frames of a simulated recording: what a frame camera (a DAVIS's APS, or an
RGB camera beside the event camera) sees of the same board and motion."""

from __future__ import annotations

import numpy as np

from .motion import _TrajectoryBase
from .render import render_intensity
from .simulate import SimulationSpec

__all__ = ['render_frame']


def render_frame(spec: SimulationSpec, trajectory: _TrajectoryBase, mid_s: float, *,
                 exposure_s: float, noise: float, rng: np.random.Generator,
                 rays: np.ndarray) -> np.ndarray:
    """An 8-bit frame exposed for ``exposure_s`` around ``mid_s`` (seconds from the
    start): the mean of renders every millisecond or less (motion blur), Gaussian noise
    of ``noise`` (a share of full scale) added.

    Parameters
    ----------
    spec : SimulationSpec
        The camera, board and sensor background.
    trajectory : the board's motion, seen from this camera
    rays : (H, W, 3) ndarray
        The camera's pixel rays (:meth:`~ibec3_ros.core.camera.CameraModel.pixel_rays`).

    Returns
    -------
    (H, W) uint8 ndarray
    """
    steps = max(1, int(np.ceil(exposure_s / 1e-3)))
    times = (mid_s + exposure_s * (0.5 - (np.arange(steps) + 0.5) / steps)
             if exposure_s > 0 else [mid_s])
    acc = np.zeros((spec.camera.height, spec.camera.width), np.float64)
    for ti in times:
        R, T = trajectory.pose(float(ti))
        acc += render_intensity(spec, R, T, rays)
    img = acc / len(times)
    img = img + rng.normal(0.0, noise, img.shape)
    return np.clip(img * 255.0, 0, 255).astype(np.uint8)
