"""What a calibration leaves behind: a summary, and camera_calibration's data archive.

:func:`calibration_summary` is the one description of a calibration that ``ibec3
calibrate --json``, ``~/save`` and the archive share. :func:`write_calibration_data` writes
``calibrationdata.tar.gz`` as ROS's camera_calibration does on SAVE: every kept view's
IWE as PNG and its corners, the camera_info YAML (``ost.yaml``), the report PNG and the
summary as JSON.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import io
import json
from pathlib import Path
import tarfile
import time

import cv2
import numpy as np
import yaml

from .core.calibration import CalibrationResult
from .core.camera_info import CameraInfo, atomic_write_bytes, atomic_write_files, to_yaml
from .core.pipeline import CalibrationSession, WindowResult
from .core.quality import rejection_hints
from .core.rig import (RigCalibration, angle_deg, camchain_yaml, epipolar_errors,
                       stereo_rectification)
from .core.views import Coverage, View
from .errors import ArgumentError

__all__ = ['calibration_summary', 'window_counts', 'window_verdict', 'coverage_note',
           'session_hints', 'stereo_pair', 'rig_camera_infos', 'rig_pairs', 'rig_values',
           'rig_yaml', 'RigFiles', 'write_rig_files', 'write_calibration_data',
           'ARCHIVE_NAME', 'CAMCHAIN_NAME', 'RIG_NAME']

ARCHIVE_NAME = 'calibrationdata.tar.gz'
CAMCHAIN_NAME = 'camchain.yaml'
RIG_NAME = 'rig.yaml'


def coverage_note(coverage: Coverage, result: CalibrationResult) -> str:
    """What the coverage still lacks, and how much it matters (the intrinsics' std)."""
    if coverage.ready:
        return ''
    std = result.std
    spread = ', '.join(f'{k} +-{std[k]:.2f}' for k in ('fx', 'fy', 'cx', 'cy') if k in std)
    return (f'coverage incomplete ({coverage.missing}); the result\'s standard deviations '
            f'say how much that matters: {spread} px')


def window_counts(session: CalibrationSession) -> dict:
    """What became of a session's windows: counts, rejections by reason, the top two
    hints, views kept, coverage and the lamp flicker removed (JSON-ready; also what a
    failure reports)."""
    stats = session.stats
    coverage = session.coverage()
    rejections = dict(stats.rejections)
    return {'windows': stats.windows_processed, 'accepted': stats.windows_accepted,
            'rejections': rejections, 'hints': session_hints(session),
            'views': len(session.views), 'coverage': coverage.as_dict(),
            'coverage_complete': coverage.ready,
            'flicker': {'windows': stats.flicker_windows,
                        'events_removed': stats.flicker_events_removed},
            'leading_event_windows': stats.leading_event_windows,
            'partial_windows': stats.partial_windows,
            'partial_placed': stats.partial_placed,
            'partial_views': session.views.partial_views}


def session_hints(session: CalibrationSession) -> list[str]:
    """The two most frequent rejections of a session with what to do about them
    (:func:`~ibec3_ros.core.quality.rejection_hints`, with the session's own event counts
    and window length)."""
    config = session.config.for_sensor(session.width, session.height)
    return rejection_hints(dict(session.stats.rejections),
                           median_events=session.stats.median_window_events(),
                           window_s=config.window_s, min_events=config.min_events)


def window_verdict(result: WindowResult, t0_ns: int = 0) -> dict:
    """One window's verdict, JSON-ready: its reference time (seconds after ``t0_ns``),
    events, fitted velocity (px/s), edge width (px), angle to the nearest board axis
    (degrees) and ``'accepted'`` or the rejection reason."""
    motion, quality = result.motion, result.quality
    return {'t_s': round((result.t_ref_ns - t0_ns) * 1e-9, 6), 'events': result.n_events,
            'velocity_px_s': None if motion is None else [round(float(v), 1)
                                                          for v in motion.velocity_px_s],
            'edge_width_px': None if quality is None else round(quality.edge_width_px, 3),
            'axis_angle_deg': None if result.axis_angle_deg is None else round(
                float(result.axis_angle_deg), 1),
            'verdict': 'accepted' if result.accepted else result.reason}


def calibration_summary(session: CalibrationSession, result: CalibrationResult,
                        views: list[View], **extra) -> dict:
    """A JSON-ready description of a calibration and of the windows it came from."""
    cam = result.camera
    board = session.config
    return {
        **extra, **window_counts(session), 'views': len(views),
        'board_cols': board.board_cols, 'board_rows': board.board_rows,
        'square_size_m': board.square_size_m,
        'views_used': len(result.views_used), 'views_dropped': len(result.views_dropped),
        'rms_px': result.rms_px, 'model': cam.model, 'width': cam.width,
        'height': cam.height, 'fx': cam.fx, 'fy': cam.fy, 'cx': cam.cx, 'cy': cam.cy,
        'distortion': [float(v) for v in cam.D], 'std': result.std,
        'valid_fraction': result.valid_fraction, 'fixed_terms': list(result.fixed_terms),
        'image_support': result.support.as_dict() if result.support is not None else None,
        'expected_ray_error_px': (result.expected_error.as_dict()
                                  if result.expected_error is not None else None),
        'model_candidates': [c.as_dict() for c in result.candidates],
        'per_view_rms_px': [float(v) for v in result.per_view_rms_px],
    }


def _add(tar: tarfile.TarFile, name: str, data: bytes) -> None:
    item = tarfile.TarInfo(name)
    item.size = len(data)
    item.mtime = int(time.time())
    item.mode = 0o644
    tar.addfile(item, io.BytesIO(data))


def write_calibration_data(path: str | Path, views: list[View], result: CalibrationResult,
                           info: CameraInfo, summary: dict, *, cols: int, title: str = ''
                           ) -> Path:
    """Write ``calibrationdata.tar.gz`` (atomically); return its path.

    Holds ``iwe-NNN.png`` (each view's IWE, mono8, zero is mid-grey) and
    ``corners-NNN.csv`` (x, y in pixels, row-major as the object points: a row's index
    is its corner's ID; ``nan`` where a partial view did not see the corner) for every view,
    ``ost.yaml``, ``report.png`` and ``summary.json``.
    """
    from .report import render_report
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode='w:gz') as tar:
        for k, view in enumerate(views):
            if view.image is not None:
                ok, png = cv2.imencode('.png', view.image)
                if ok:
                    _add(tar, f'iwe-{k:03d}.png', png.tobytes())
            corners = np.asarray(view.corners, float).reshape(-1, 2)
            text = 'x,y\n' + ''.join(f'{x:.4f},{y:.4f}\n' for x, y in corners)
            _add(tar, f'corners-{k:03d}.csv', text.encode())
        _add(tar, 'ost.yaml', to_yaml(info).encode())
        _add(tar, 'report.png', render_report(views, result, cols=cols, title=title))
        _add(tar, 'summary.json', json.dumps(summary, indent=2).encode())
    return atomic_write_bytes(Path(path), buffer.getvalue(), keep_backup=False)


# ----------------------------------------------------------------------------- rigs


def stereo_pair(rig: RigCalibration) -> bool:
    """Whether the rig's first two cameras are a stereo pair: one image size, one kind
    of lens (what camera_calibration's stereo mode rectifies)."""
    first, second = rig.cameras[:2]
    return first.size == second.size and (
        (first.model == 'equidistant') == (second.model == 'equidistant'))


def rig_camera_infos(rig: RigCalibration, names: list[str]) -> list[CameraInfo]:
    """Every camera's camera_info; the first two cameras, when they are a stereo pair
    (one image size, one kind of lens), with R and P of the pair's rectification, as
    camera_calibration's stereo mode writes them (a pair of different image sizes has
    none); any other camera keeps the monocular ones."""
    infos = [CameraInfo.from_camera(camera, name) for camera, name in zip(rig.cameras, names)]
    if stereo_pair(rig):
        R1, R2, P1, P2 = stereo_rectification(*rig.cameras[:2], *rig.relative(0, 1))
        infos[:2] = [replace(infos[0], R=R1, P=P1), replace(infos[1], R=R2, P=P2)]
    return infos


def rig_pairs(rig: RigCalibration, names: list[str]) -> dict:
    """The epipolar error after rectification of the first camera with each other one
    (px; None where it is not defined: an equidistant lens beside a pinhole one)."""
    pairs = {}
    for k in range(1, len(rig.cameras)):
        try:
            errors = epipolar_errors(rig, 0, k)
        except ArgumentError:
            errors = np.empty(0)
        pairs[f'{names[0]}-{names[k]}'] = {
            'corners': int(errors.size),
            'epipolar_median_px': float(np.median(errors)) if errors.size else None,
            'epipolar_p95_px': float(np.percentile(errors, 95)) if errors.size else None}
    return pairs


def rig_values(rig: RigCalibration, k: int) -> dict:
    """Camera ``k``'s place in the rig (JSON-ready): rotation and translation from the
    first camera, baseline, clock offset, their standard deviations, the rig's RMS."""
    R = rig.rotations[k]
    return {'R_cn_c0': R.tolist(), 't_cn_c0_m': rig.translations[k].tolist(),
            'rotation_deg': angle_deg(np.eye(3), R),
            'std_rotation_deg': rig.std_rotation_deg[k].tolist(),
            'std_translation_m': rig.std_translation_m[k].tolist(),
            'baseline_m': float(np.linalg.norm(np.linalg.inv(rig.transform(k))[:3, 3])),
            'time_offset_s': float(rig.clock_offsets_s[k]),
            'std_time_offset_s': float(rig.std_time_offset_s[k]),
            'rms_px': float(rig.rms_px[k])}


def rig_yaml(rig: RigCalibration, names: list[str], topics: list[str]) -> str:
    """The rig's poses and clocks, whatever its cameras' lenses (Kalibr's camchain holds
    radtan and equidistant ones only): per camera, ``cam<n>`` in the rig's order, its
    ``camera_name``, ``rostopic``, ``resolution``, ``T_cn_c0`` (4x4, camera 0's frame to
    this one's, metres), ``time_offset_s`` (its clock minus camera 0's), and the
    standard deviations and RMS of :func:`rig_values`."""
    doc = {}
    for k, (name, topic) in enumerate(zip(names, topics)):
        values = rig_values(rig, k)
        camera = rig.cameras[k]
        doc[f'cam{k}'] = {
            'camera_name': name, 'rostopic': topic, 'resolution': [camera.width, camera.height],
            'T_cn_c0': rig.transform(k).tolist(),
            **{key: values[key] for key in ('baseline_m', 'time_offset_s', 'std_rotation_deg',
                                            'std_translation_m', 'std_time_offset_s',
                                            'rms_px')}}
    return ('# ibec3_ros rig calibration: T_cn_c0 maps a point from cam0\'s frame to camera '
            'n\'s;\n# time_offset_s is camera n\'s clock minus cam0\'s; std_*: standard '
            'deviations (rotation vector, degrees).\n'
            + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))


@dataclass(frozen=True)
class RigFiles:
    """What :func:`write_rig_files` wrote: every camera's camera_info YAML, camchain.yaml
    (None where Kalibr has no model for a lens; ``camchain_note`` says why) and rig.yaml."""

    paths: list[Path]
    camchain: str | None
    camchain_note: str | None
    rig_yaml: str


def write_rig_files(paths: list[str | Path], infos: list[CameraInfo], rig: RigCalibration,
                    names: list[str], topics: list[str]) -> RigFiles:
    """Write a rig's results, all or none (:func:`~.core.camera_info.atomic_write_files`):
    each camera's camera_info YAML at ``paths`` (the previous ones kept as ``.bak``), and
    :data:`CAMCHAIN_NAME` and :data:`RIG_NAME` beside the first. Raises OSError (then
    nothing was written) or CameraInfoError."""
    folder = Path(paths[0]).expanduser().parent
    files = [(path, to_yaml(info).encode('utf-8'), True) for path, info in zip(paths, infos)]
    note = None
    try:
        files.append((folder / CAMCHAIN_NAME, camchain_yaml(rig, topics).encode('utf-8'), False))
    except ArgumentError as err:
        note = f'{CAMCHAIN_NAME} not written: {err}; {RIG_NAME} holds the poses'
    files.append((folder / RIG_NAME, rig_yaml(rig, names, topics).encode('utf-8'), False))
    written = atomic_write_files(files)
    return RigFiles(written[:len(infos)], None if note else str(written[len(infos)]), note,
                    str(written[-1]))
