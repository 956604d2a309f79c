"""camera_info YAML, exactly as ROS's camera_calibration_parsers writes and reads it.

Keys, in this order: ``image_width``, ``image_height``, ``camera_name``,
``camera_matrix``, ``distortion_model``, ``distortion_coefficients``,
``rectification_matrix``, ``projection_matrix``; each matrix as ``rows``, ``cols`` and a
flat row-major ``data`` list. A driver loads it through camera_info_manager from
``file://${ROS_HOME}/camera_info/<camera_name>.yaml``.

For a monocular camera R is the identity and P's left 3x3 block is
``cv2.getOptimalNewCameraMatrix(K, D, (width, height), alpha=0)`` (as camera_calibration
does; for ``equidistant``, ``cv2.fisheye.estimateNewCameraMatrixForUndistortRectify``
with balance 0).

Files are written atomically: a temporary file in the same folder, flushed and synced,
then renamed over the target; the file it replaces is kept as ``<name>.bak``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import os
from pathlib import Path
import shutil
import tempfile

import cv2
import numpy as np
import yaml

from ..config import valid_camera_name
from ..errors import CameraInfoError
from .camera import DISTORTION_MODELS, CameraModel

__all__ = ['CameraInfo', 'projection_matrix', 'to_yaml', 'from_yaml', 'write_camera_info',
           'read_camera_info', 'atomic_write_text', 'atomic_write_bytes', 'atomic_write_files',
           'resolve_url', 'DEFAULT_CAMERA_INFO_URL']

# camera_info_manager's default: where a driver looks when it is given no URL.
DEFAULT_CAMERA_INFO_URL = 'file://${ROS_HOME}/camera_info/${NAME}.yaml'


def resolve_url(url: str, camera_name: str, *, package_share=None) -> Path:
    """The file a camera_info URL names, as camera_info_manager resolves it.

    ``file:///abs/path.yaml`` or ``package://pkg/relative/path.yaml``; ``${NAME}`` is the
    camera name and ``${ROS_HOME}`` is ``$ROS_HOME`` or ``~/.ros``; an empty URL is
    :data:`DEFAULT_CAMERA_INFO_URL`. ``package_share(pkg)`` finds a package's share
    folder (default: the ament index).

    Raises
    ------
    CameraInfoError
        An unsupported scheme, a relative file path, an unknown package, or a camera name
        camera_info_manager would refuse.
    """
    if not valid_camera_name(camera_name):
        raise CameraInfoError(f'camera name {camera_name!r}: camera_info_manager accepts '
                              'letters, digits and _ only')
    ros_home = os.environ.get('ROS_HOME') or os.path.join(os.path.expanduser('~'), '.ros')
    text = (url or DEFAULT_CAMERA_INFO_URL).replace('${NAME}', camera_name).replace(
        '${ROS_HOME}', ros_home)
    if text.startswith('file://'):
        path = Path(text[len('file://'):])
        if not path.is_absolute():
            raise CameraInfoError(f'camera_info_url {url!r}: file:// needs an absolute path')
        return path
    if text.startswith('package://'):
        package, _, rest = text[len('package://'):].partition('/')
        if not package or not rest:
            raise CameraInfoError(f'camera_info_url {url!r}: package://PACKAGE/PATH expected')
        if package_share is None:
            def package_share(name):
                from ament_index_python.packages import get_package_share_directory
                return get_package_share_directory(name)
        try:
            return Path(package_share(package)) / rest
        except Exception as err:  # noqa: BLE001 - the ament index's own error types vary
            raise CameraInfoError(f'camera_info_url {url!r}: package {package!r} not found '
                                  f'({err})') from err
    raise CameraInfoError(f'camera_info_url {url!r}: expected file:// or package:// (as '
                          'camera_info_manager)')


@dataclass(frozen=True)
class CameraInfo:
    """The content of a camera_info YAML file.

    Attributes
    ----------
    camera : CameraModel
        Image size, K, D and distortion model.
    camera_name : str
        Name camera_info_manager matches against the driver's camera name.
    R : (3, 3) ndarray
        Rectification matrix (identity for a monocular camera).
    P : (3, 4) ndarray
        Projection matrix of the rectified image.
    """

    camera: CameraModel
    camera_name: str
    R: np.ndarray
    P: np.ndarray

    @classmethod
    def from_camera(cls, camera: CameraModel, camera_name: str) -> 'CameraInfo':
        return cls(camera, camera_name, np.eye(3), projection_matrix(camera))


def projection_matrix(camera: CameraModel) -> np.ndarray:
    """P for a monocular camera: optimal new camera matrix with alpha = 0, zero translation."""
    size = (camera.width, camera.height)
    if camera.model == 'equidistant':
        new_k = cv2.fisheye.estimateNewCameraMatrixForUndistortRectify(
            camera.K, camera.D.reshape(4, 1), size, np.eye(3), balance=0.0)
    else:
        new_k, _ = cv2.getOptimalNewCameraMatrix(camera.K, camera.D, size, 0.0, size)
    if not np.all(np.isfinite(new_k)) or new_k[0, 0] <= 0 or new_k[1, 1] <= 0:
        # A model that folds inside the image has no valid-pixel rectangle: K itself.
        new_k = camera.K
    P = np.zeros((3, 4))
    P[:, :3] = new_k
    return P


def _fmt(value: float) -> str:
    text = repr(float(value))
    return text if ('e' in text or '.' in text or 'n' in text) else text + '.0'


def _matrix(name: str, rows: int, cols: int, data: np.ndarray) -> str:
    flat = ', '.join(_fmt(v) for v in np.asarray(data, dtype=float).ravel())
    return f'{name}:\n  rows: {rows}\n  cols: {cols}\n  data: [{flat}]\n'


def to_yaml(info: CameraInfo) -> str:
    """Serialize in camera_calibration_parsers' key order and layout."""
    cam = info.camera
    if not info.camera_name or any(c.isspace() for c in info.camera_name):
        raise CameraInfoError(f'camera_name must be a non-empty word, got {info.camera_name!r}')
    return (
        f'image_width: {cam.width}\n'
        f'image_height: {cam.height}\n'
        f'camera_name: {info.camera_name}\n'
        + _matrix('camera_matrix', 3, 3, cam.K)
        + f'distortion_model: {cam.model}\n'
        + _matrix('distortion_coefficients', 1, cam.D.size, cam.D)
        + _matrix('rectification_matrix', 3, 3, info.R)
        + _matrix('projection_matrix', 3, 4, info.P)
    )


def _read_matrix(doc: dict, key: str, shape: tuple[int, int] | None) -> np.ndarray:
    try:
        node = doc[key]
        rows, cols, data = int(node['rows']), int(node['cols']), node['data']
    except (KeyError, TypeError, ValueError) as err:
        raise CameraInfoError(f'camera_info: {key} must have rows, cols and data') from err
    arr = np.asarray(data, dtype=float)
    if arr.size != rows * cols:
        raise CameraInfoError(f'camera_info: {key} has {arr.size} values for {rows}x{cols}')
    if shape is not None and (rows, cols) != shape:
        raise CameraInfoError(f'camera_info: {key} must be {shape[0]}x{shape[1]}')
    return arr.reshape(rows, cols)


def from_yaml(text: str) -> CameraInfo:
    """Parse a camera_info YAML document.

    Raises
    ------
    CameraInfoError
        Missing keys, wrong matrix sizes, or an unknown distortion model.
    """
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise CameraInfoError(f'camera_info is not valid YAML: {err}') from err
    if not isinstance(doc, dict):
        raise CameraInfoError('camera_info must be a YAML mapping')
    try:
        width, height = int(doc['image_width']), int(doc['image_height'])
    except (KeyError, TypeError, ValueError) as err:
        raise CameraInfoError('camera_info needs integer image_width and image_height') from err
    model = str(doc.get('distortion_model', 'plumb_bob'))
    if model not in DISTORTION_MODELS:
        raise CameraInfoError(f'unsupported distortion_model {model!r}')
    K = _read_matrix(doc, 'camera_matrix', (3, 3))
    D = _read_matrix(doc, 'distortion_coefficients', None).ravel()
    R = _read_matrix(doc, 'rectification_matrix', (3, 3)) if 'rectification_matrix' in doc \
        else np.eye(3)
    P = _read_matrix(doc, 'projection_matrix', (3, 4)) if 'projection_matrix' in doc \
        else np.hstack([K, np.zeros((3, 1))])
    try:
        camera = CameraModel(width, height, K, D, model)
    except ValueError as err:
        raise CameraInfoError(str(err)) from err
    return CameraInfo(camera, str(doc.get('camera_name', 'camera')), R, P)


def atomic_write_text(path: str | os.PathLike, text: str, *, keep_backup: bool = True) -> Path:
    """Write a text file atomically; keep the file it replaces as ``<name>.bak``.

    The new content goes to a temporary file in the same folder, is flushed and synced
    to disk, and is renamed over ``path`` (atomic on POSIX), so a reader sees either the
    old file or the new one, never a partial one.
    """
    return atomic_write_bytes(path, text.encode('utf-8'), keep_backup=keep_backup)


def _umask(status_path: Path = Path('/proc/self/status')) -> int:
    """The process's umask, read without changing it (other threads may create files)."""
    try:
        for line in status_path.read_text().splitlines():
            if line.startswith('Umask:'):
                return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)   # no /proc: the only portable way, briefly
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str | os.PathLike, data: bytes, *, keep_backup: bool = True
                       ) -> Path:
    """Write a file atomically (see :func:`atomic_write_text`).

    The file gets the permissions a new file gets (0666 less the umask: the driver's user
    must be able to read it; a temporary file would be 0600), and the folder is synced
    after the rename, so that the rename itself survives a crash.
    """
    return atomic_write_files([(path, data, keep_backup)])[0]


def atomic_write_files(files: Sequence[tuple[str | os.PathLike, bytes, bool]]) -> list[Path]:
    """Write several files (path, content, keep a ``.bak``) as :func:`atomic_write_bytes`
    does, all or none: every content goes to a temporary file beside its target first,
    and only once all of them are on disk are they renamed over their targets. A failure
    before that (a full disk, a folder where a file should go, no permission) leaves
    every target as it was and no temporary file behind.
    """
    staged: list[tuple[Path, str, bool]] = []
    mode = 0o666 & ~_umask()
    try:
        for path, data, keep_backup in files:
            target = Path(path).expanduser()
            if target.is_dir():
                raise IsADirectoryError(f'{target} is a folder, not a file')
            target.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=f'.{target.name}.', suffix='.tmp',
                                       dir=target.parent)
            staged.append((target, tmp, keep_backup))
            os.fchmod(fd, mode)
            with os.fdopen(fd, 'wb') as handle:
                handle.write(data)
                handle.flush()
                os.fsync(handle.fileno())
        for target, tmp, keep_backup in staged:
            if keep_backup and target.exists():
                backup = target.with_name(target.name + '.bak')
                fd_b, tmp_b = tempfile.mkstemp(prefix=f'.{backup.name}.', suffix='.tmp',
                                               dir=target.parent)
                os.close(fd_b)
                shutil.copy2(target, tmp_b)
                os.replace(tmp_b, backup)
        for target, tmp, _ in staged:
            os.replace(tmp, target)
    except BaseException:
        for _, tmp, _ in staged:
            if os.path.exists(tmp):
                os.unlink(tmp)
        raise
    for folder_path in dict.fromkeys(target.parent for target, _, _ in staged):
        folder = os.open(folder_path, os.O_RDONLY)
        try:
            os.fsync(folder)
        finally:
            os.close(folder)
    return [target for target, _, _ in staged]


def write_camera_info(path: str | os.PathLike, info: CameraInfo) -> Path:
    """Write a camera_info YAML file atomically (previous file kept as ``.bak``)."""
    return atomic_write_text(path, to_yaml(info))


def read_camera_info(path: str | os.PathLike) -> CameraInfo:
    """Read a camera_info YAML file."""
    try:
        text = Path(path).expanduser().read_text(encoding='utf-8')
    except OSError as err:
        raise CameraInfoError(f'cannot read camera_info {path}: {err}') from err
    return from_yaml(text)
