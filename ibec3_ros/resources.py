"""Where the package's data files are: config/ and msg/.

From a source checkout (or an editable install) they sit next to the Python package;
from a colcon or pip install they are in ``share/ibec3_ros``, found through the ament
index when it is there and through the install prefix otherwise.
"""

from __future__ import annotations

from functools import lru_cache
import os
from pathlib import Path
import shutil
import sys

__all__ = ['share_dir', 'config_path', 'msg_dir', 'executable']

_PACKAGE = 'ibec3_ros'


@lru_cache(maxsize=1)
def share_dir() -> Path:
    """Folder holding ``config/`` and ``msg/`` (source tree or share/ibec3_ros)."""
    def from_index(name: str) -> str:
        from ament_index_python.packages import get_package_share_directory
        return get_package_share_directory(name)
    return _find_share(Path(__file__).resolve().parent.parent, from_index, Path(sys.prefix))


def _find_share(source: Path, from_index, prefix: Path) -> Path:
    if (source / 'config' / 'ibec3.yaml').is_file() and (source / 'msg').is_dir():
        return source
    try:
        return Path(from_index(_PACKAGE))
    except Exception:  # noqa: BLE001 - not on an ament index: fall back to the prefix
        pass
    candidate = prefix / 'share' / _PACKAGE
    if (candidate / 'config' / 'ibec3.yaml').is_file():
        return candidate
    raise FileNotFoundError(
        f'cannot find the data files of {_PACKAGE} (config/ibec3.yaml, msg/); '
        'is the package installed?')


def config_path() -> Path:
    """The default parameters file, ``config/ibec3.yaml``."""
    return share_dir() / 'config' / 'ibec3.yaml'


def msg_dir() -> Path:
    """Folder with one sub-folder per interface package (dvs_msgs, event_camera_msgs)."""
    return share_dir() / 'msg'


def executable(name: str) -> str:
    """The path of one of the package's programs (``ibec3_node``, ``ibec3``).

    Where ``ros2 run`` finds it first: ``lib/ibec3_ros/`` of a prefix on the ament index
    (a colcon install); then ``PATH``; then the Python environment's ``bin/`` (a pip or
    editable install).
    """
    for prefix in filter(None, os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)):
        candidate = Path(prefix) / 'lib' / _PACKAGE / name
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return str(candidate)
    found = shutil.which(name)
    if found:
        return found
    candidate = Path(sys.prefix) / 'bin' / name
    if candidate.is_file():
        return str(candidate)
    raise FileNotFoundError(f'{name} of {_PACKAGE} is not installed (looked in lib/{_PACKAGE} '
                            'of AMENT_PREFIX_PATH, on PATH and in the Python environment)')
