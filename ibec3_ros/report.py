"""A one-page PNG report of a calibration (matplotlib, headless).

Four panels: every corner used, coloured by view, over the image frame and its support
(covered by the views, extrapolated, where the model folds);
reprojection residuals as magnified arrows; the RMS of each view (dropped outliers
marked); one IWE before and after undistortion with the estimated model.

For a stereo pair, :func:`write_rectified_pairs`: IWEs of both cameras at shared
instants, rectified as the camera_info files say (``R``, ``P``), side by side on common
rows, with the corners and the epipolar error.
"""

from __future__ import annotations

from pathlib import Path
import textwrap

import cv2
import numpy as np

from .core.calibration import CalibrationResult
from .core.corners import seen
from .core.camera_info import atomic_write_bytes, projection_matrix
from .core.views import View

__all__ = ['write_report', 'render_report', 'undistort_image', 'undistort_points',
           'rectify_image', 'rectify_points', 'render_rectified_pairs', 'write_rectified_pairs']


def undistort_points(points: np.ndarray, result: CalibrationResult) -> np.ndarray:
    """Undistorted positions of sensor points in the camera_info P image, (N, 2)."""
    cam = result.camera
    P = projection_matrix(cam)[:, :3]
    xn, yn = cam.undistort_normalized(points[:, 0], points[:, 1])
    return np.stack([P[0, 0] * xn + P[0, 2], P[1, 1] * yn + P[1, 2]], 1)


def undistort_image(image: np.ndarray, result: CalibrationResult) -> np.ndarray:
    """Undistort an image with the estimated model into the camera_info P."""
    cam = result.camera
    P = projection_matrix(cam)[:, :3]
    if cam.model == 'equidistant':
        return cv2.fisheye.undistortImage(image, cam.K, cam.D.reshape(4, 1), Knew=P)
    return cv2.undistort(image, cam.K, cam.D, None, P)


def write_report(path: str | Path, views: list[View], result: CalibrationResult, *,
                 cols: int, title: str = '', magnify: float | None = None) -> Path:
    """Write the report PNG (:func:`render_report`) atomically; return its path."""
    return atomic_write_bytes(Path(path), render_report(views, result, cols=cols, title=title,
                                                        magnify=magnify))


def render_report(views: list[View], result: CalibrationResult, *, cols: int, title: str = '',
                  magnify: float | None = None) -> bytes:
    """The report as PNG bytes.

    matplotlib's object interface without pyplot: no global state, so a service thread
    of the node can draw one while the rest goes on.

    Parameters
    ----------
    views : list of View
        The views the calibration was computed from (``result.views_used`` index it).
    result : CalibrationResult
    cols : int
        Inner corners per board row.
    """
    from matplotlib import colormaps
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    cam = result.camera
    used = [views[k] for k in result.views_used]
    fig = Figure(figsize=(12, 9), constrained_layout=True)
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 2)
    fig.suptitle(title or 'ibec3 calibration report', fontsize=13)

    ax = axes[0, 0]
    support = result.support
    if support is not None:
        # The image's support behind the corners: covered, extrapolated, folding.
        shades = np.array([[1.0, 1.0, 1.0], [1.0, 0.93, 0.75], [0.95, 0.55, 0.55]])
        h, w = support.map.shape
        ax.imshow(shades[support.map], extent=(-0.5, w * support.step_px - 0.5,
                                               h * support.step_px - 0.5, -0.5),
                  interpolation='nearest')
    colours = colormaps['turbo'](np.linspace(0, 1, max(len(used), 1)))
    partial = 0
    for view, colour in zip(used, colours):
        c = view.corners
        partial += view.partial
        ax.plot(c[:, 0], c[:, 1], '+' if view.partial else '.', ms=4 if view.partial else 3,
                color=colour)
    for k in result.views_dropped:
        c = views[k].corners
        ax.plot(c[:, 0], c[:, 1], 'x', ms=3, color='0.5')
    ax.add_patch(Rectangle((-0.5, -0.5), cam.width, cam.height, fill=False, lw=1.5))
    ax.set_xlim(-5, cam.width + 5)
    ax.set_ylim(cam.height + 5, -5)
    ax.set_aspect('equal')
    ax.set_title(f'corners of {len(used)} views'
                 + (f' (+: {partial} partial)' if partial else '') + '; x: dropped as outliers'
                 + ('\nwhite: covered, yellow: extrapolated, red: the model folds'
                    if support is not None else ''))

    ax = axes[0, 1]
    res = np.concatenate(result.residuals) if result.residuals else np.zeros((0, 2))
    pts = np.concatenate([v.corners[seen(v.corners)] for v in used]) if used else \
        np.zeros((0, 2))
    # Mean residual per image cell: systematic patterns stand out from the noise.
    cell = 24
    gx = np.clip((pts[:, 0] // cell).astype(int), 0, cam.width // cell)
    gy = np.clip((pts[:, 1] // cell).astype(int), 0, cam.height // cell)
    key = gy * (cam.width // cell + 1) + gx
    count = np.bincount(key, minlength=key.max() + 1 if key.size else 1)
    mean = np.stack([np.bincount(key, weights=res[:, k], minlength=count.size) for k in (0, 1)],
                    1) / np.maximum(count, 1)[:, None]
    filled = np.flatnonzero(count >= 3)
    cx = (filled % (cam.width // cell + 1) + 0.5) * cell
    cy = (filled // (cam.width // cell + 1) + 0.5) * cell
    length = np.hypot(*mean[filled].T) if filled.size else np.zeros(1)
    scale = magnify or 0.6 * cell / max(float(np.percentile(length, 95)), 1e-6)
    ax.quiver(cx, cy, mean[filled, 0] * scale, mean[filled, 1] * scale, angles='xy',
              scale_units='xy', scale=1, width=0.004, color='tab:red')
    bar = 0.05
    ax.plot([10, 10 + bar * scale], [cam.height - 10] * 2, 'k-', lw=3)
    ax.text(10, cam.height - 16, f'{bar} px', fontsize=8)
    ax.add_patch(Rectangle((-0.5, -0.5), cam.width, cam.height, fill=False, lw=1.5))
    ax.set_xlim(-5, cam.width + 5)
    ax.set_ylim(cam.height + 5, -5)
    ax.set_aspect('equal')
    ax.set_title(f'mean reprojection residual per {cell} px cell, x{scale:.0f} '
                 f'(RMS {result.rms_px:.3f} px)')

    ax = axes[1, 0]
    ax.bar(np.arange(len(result.per_view_rms_px)), result.per_view_rms_px, color='tab:blue')
    ax.axhline(result.rms_px, color='k', lw=1, ls='--', label=f'overall {result.rms_px:.3f} px')
    ax.set_xlabel('view')
    ax.set_ylabel('RMS reprojection error (px)')
    ax.set_title(f'per-view RMS ({len(result.views_dropped)} views dropped as outliers)')
    ax.legend(loc='upper right')

    ax = axes[1, 1]
    # The view farthest from the image centre shows the lens distortion best: its rows of
    # corners bend before undistortion and are straight after.
    centre = np.array([cam.cx, cam.cy])
    sample = max((v for v in used if not v.partial),
                 key=lambda v: float(np.hypot(*(v.corners.mean(0) - centre))), default=None)
    straight = None
    if sample is not None and sample.image is not None:
        with np.errstate(all='ignore'):
            straight = undistort_points(sample.corners, result)
    if straight is not None and np.all(np.isfinite(straight)):
        after_full = undistort_image(sample.image, result)
        both = np.concatenate([sample.corners, straight])
        x0, y0 = np.maximum(np.floor(both.min(0) - 20), 0).astype(int)
        x1 = int(min(np.ceil(both[:, 0].max() + 20), cam.width))
        y1 = int(min(np.ceil(both[:, 1].max() + 20), cam.height))
        gap = 4
        crops = [sample.image[y0:y1, x0:x1], after_full[y0:y1, x0:x1]]
        ax.imshow(np.hstack([crops[0], np.full((y1 - y0, gap), 255, np.uint8), crops[1]]),
                  cmap='gray', vmin=0, vmax=255)
        for pts_, dx in ((sample.corners, 0.0), (straight, x1 - x0 + gap)):
            for row in pts_.reshape(-1, cols, 2) - [x0, y0]:
                ax.plot([row[0, 0] + dx, row[-1, 0] + dx], [row[0, 1], row[-1, 1]], '-',
                        color='tab:orange', lw=0.8)
                ax.plot(row[:, 0] + dx, row[:, 1], '.', color='tab:green', ms=3)
    std = result.std
    text = (f'{cam.model}: fx {cam.fx:.2f}±{std.get("fx", float("nan")):.2f}  '
            f'fy {cam.fy:.2f}±{std.get("fy", float("nan")):.2f}\n'
            f'cx {cam.cx:.2f}±{std.get("cx", float("nan")):.2f}  '
            f'cy {cam.cy:.2f}±{std.get("cy", float("nan")):.2f}\n'
            'D ' + ' '.join(f'{d:.4f}' for d in cam.D) + '\n' +
            textwrap.fill(result.model_note(), 90))
    if straight is not None and not np.all(np.isfinite(straight)):
        ax.text(0.5, 0.5, 'the model cannot undistort these corners', ha='center',
                transform=ax.transAxes)
    ax.set_title('an IWE before | after undistortion; lines join row ends')
    ax.set_xlabel(text, fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])
    import io
    buffer = io.BytesIO()
    fig.savefig(buffer, format='png', dpi=100)
    return buffer.getvalue()


# ----------------------------------------------------------------------------- stereo


def rectify_image(image: np.ndarray, camera, R: np.ndarray, P: np.ndarray) -> np.ndarray:
    """An image of ``camera`` in its rectified frame (``R`` (3, 3), ``P`` (3, 4): as its
    camera_info holds them), the same size."""
    size = (camera.width, camera.height)
    if camera.model == 'equidistant':
        maps = cv2.fisheye.initUndistortRectifyMap(camera.K, camera.D.reshape(4, 1), R,
                                                   P[:, :3], size, cv2.CV_32FC1)
    else:
        maps = cv2.initUndistortRectifyMap(camera.K, camera.D, R, P[:, :3], size,
                                           cv2.CV_32FC1)
    return cv2.remap(image, *maps, cv2.INTER_LINEAR)


def rectify_points(points: np.ndarray, camera, R: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Sensor points (N, 2) in the rectified image (:func:`rectify_image`), (N, 2)."""
    xn, yn = camera.undistort_normalized(points[:, 0], points[:, 1])
    rays = np.stack([xn, yn, np.ones_like(xn)], 1) @ np.asarray(R).T
    uvw = rays @ np.asarray(P)[:, :3].T
    return uvw[:, :2] / uvw[:, 2:]


def render_rectified_pairs(pairs: list, cameras: list, rectification: tuple, *,
                           title: str = '', line_step_px: int = 20) -> np.ndarray:
    """A BGR image: per instant, both cameras' IWEs rectified side by side (``pairs``:
    (iwe_a, iwe_b, corners_a, corners_b), IWEs (H, W) float, corners (N, 2) sensor
    pixels or None), lines on common rows every ``line_step_px``, each camera's corners
    as dots; ``rectification`` (R1, R2, P1, P2), ``title`` above."""
    from .core.iwe import normalize_to_uint8
    R1, R2, P1, P2 = rectification
    rows = []
    for iwe_a, iwe_b, corners_a, corners_b in pairs:
        halves = []
        for iwe, corners, camera, R, P, colour in ((iwe_a, corners_a, cameras[0], R1, P1,
                                                    (0, 0, 255)),
                                                   (iwe_b, corners_b, cameras[1], R2, P2,
                                                    (255, 128, 0))):
            image = cv2.cvtColor(rectify_image(normalize_to_uint8(iwe), camera, R, P),
                                 cv2.COLOR_GRAY2BGR)
            for y in range(line_step_px // 2, image.shape[0], line_step_px):
                cv2.line(image, (0, y), (image.shape[1] - 1, y), (0, 160, 0), 1)
            if corners is not None:
                for u, v in rectify_points(np.asarray(corners, float), camera, R, P):
                    if np.isfinite(u) and np.isfinite(v):
                        cv2.circle(image, (int(round(u)), int(round(v))), 2, colour, -1)
            halves.append(image)
        height = max(h.shape[0] for h in halves)
        halves = [cv2.copyMakeBorder(h, 0, height - h.shape[0], 0, 0, cv2.BORDER_CONSTANT)
                  for h in halves]
        rows.append(np.hstack(halves))
    width = max(r.shape[1] for r in rows)
    body = np.vstack([cv2.copyMakeBorder(r, 0, 4, 0, width - r.shape[1], cv2.BORDER_CONSTANT)
                      for r in rows])
    lines = textwrap.wrap(title, max(20, width // 8)) if title else []
    header = np.full((6 + 18 * len(lines), width, 3), 255, np.uint8)
    for k, line in enumerate(lines):
        cv2.putText(header, line, (4, 17 + 18 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    (0, 0, 0), 1, cv2.LINE_AA)
    return np.vstack([header, body])


def write_rectified_pairs(path: str | Path, pairs: list, cameras: list, rectification: tuple,
                          *, title: str = '') -> Path:
    """Write :func:`render_rectified_pairs` as a PNG, atomically; return its path."""
    ok, png = cv2.imencode('.png', render_rectified_pairs(pairs, cameras, rectification,
                                                          title=title))
    if not ok:
        raise ValueError('the rectified pairs could not be encoded as PNG')
    return atomic_write_bytes(Path(path), png.tobytes())
