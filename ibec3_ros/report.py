"""A one-page PNG report of a calibration (matplotlib, headless).

Four panels: every corner used, coloured by view, over the image frame (coverage);
reprojection residuals as magnified arrows; the RMS of each view (dropped outliers
marked); one IWE before and after undistortion with the estimated model.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .core.calibration import CalibrationResult
from .core.camera_info import atomic_write_bytes, projection_matrix
from .core.views import View

__all__ = ['write_report', 'undistort_image']


def undistort_image(image: np.ndarray, result: CalibrationResult) -> np.ndarray:
    """Undistort an image with the estimated model into the camera_info P."""
    cam = result.camera
    P = projection_matrix(cam)[:, :3]
    if cam.model == 'equidistant':
        return cv2.fisheye.undistortImage(image, cam.K, cam.D.reshape(4, 1), Knew=P)
    return cv2.undistort(image, cam.K, cam.D, None, P)


def write_report(path: str | Path, views: list[View], result: CalibrationResult, *,
                 title: str = '', magnify: float | None = None) -> Path:
    """Write the report PNG atomically; return its path."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    cam = result.camera
    used = [views[k] for k in result.views_used]
    fig, axes = plt.subplots(2, 2, figsize=(12, 9), constrained_layout=True)
    fig.suptitle(title or 'ibec3 calibration report', fontsize=13)

    ax = axes[0, 0]
    colours = plt.cm.turbo(np.linspace(0, 1, max(len(used), 1)))
    for view, colour in zip(used, colours):
        c = view.corners
        ax.plot(c[:, 0], c[:, 1], '.', ms=3, color=colour)
    for k in result.views_dropped:
        c = views[k].corners
        ax.plot(c[:, 0], c[:, 1], 'x', ms=3, color='0.5')
    ax.add_patch(plt.Rectangle((-0.5, -0.5), cam.width, cam.height, fill=False, lw=1.5))
    ax.set_xlim(-5, cam.width + 5)
    ax.set_ylim(cam.height + 5, -5)
    ax.set_aspect('equal')
    ax.set_title(f'corners of {len(used)} views (coverage); x: dropped as outliers')

    ax = axes[0, 1]
    res = np.concatenate(result.residuals) if result.residuals else np.zeros((0, 2))
    pts = np.concatenate([v.corners for v in used]) if used else np.zeros((0, 2))
    scale = magnify or (0.08 * cam.width / max(np.percentile(np.hypot(*res.T), 95), 1e-6)
                        if res.size else 1.0)
    ax.quiver(pts[:, 0], pts[:, 1], res[:, 0] * scale, res[:, 1] * scale, angles='xy',
              scale_units='xy', scale=1, width=0.002, color='tab:red')
    ax.add_patch(plt.Rectangle((-0.5, -0.5), cam.width, cam.height, fill=False, lw=1.5))
    ax.set_xlim(-5, cam.width + 5)
    ax.set_ylim(cam.height + 5, -5)
    ax.set_aspect('equal')
    ax.set_title(f'reprojection residuals x{scale:.0f} (RMS {result.rms_px:.3f} px)')

    ax = axes[1, 0]
    ax.bar(np.arange(len(result.per_view_rms_px)), result.per_view_rms_px, color='tab:blue')
    ax.axhline(result.rms_px, color='k', lw=1, ls='--', label=f'overall {result.rms_px:.3f} px')
    ax.set_xlabel('view')
    ax.set_ylabel('RMS reprojection error (px)')
    ax.set_title(f'per-view RMS ({len(result.views_dropped)} views dropped as outliers)')
    ax.legend(loc='upper right')

    ax = axes[1, 1]
    # The view farthest from the image centre shows the lens distortion best.
    centre = np.array([cam.cx, cam.cy])
    sample = max(used, key=lambda v: float(np.hypot(*(v.corners.mean(0) - centre))),
                 default=None)
    if sample is not None and sample.image is not None:
        before = sample.image
        after = undistort_image(before, result)
        ax.imshow(np.hstack([before, np.full((before.shape[0], 4), 255, np.uint8), after]),
                  cmap='gray', vmin=0, vmax=255)
    std = result.std
    text = (f'{cam.model}: fx {cam.fx:.2f}±{std.get("fx", float("nan")):.2f}  '
            f'fy {cam.fy:.2f}±{std.get("fy", float("nan")):.2f}\n'
            f'cx {cam.cx:.2f}±{std.get("cx", float("nan")):.2f}  '
            f'cy {cam.cy:.2f}±{std.get("cy", float("nan")):.2f}\n'
            'D ' + ' '.join(f'{d:.4f}' for d in cam.D))
    ax.set_title('one IWE before | after undistortion')
    ax.set_xlabel(text, fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])
    out = Path(path)
    import io
    buffer = io.BytesIO()
    fig.savefig(buffer, format='png', dpi=100)
    plt.close(fig)
    return atomic_write_bytes(out, buffer.getvalue())
