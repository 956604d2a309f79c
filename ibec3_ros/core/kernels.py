"""The core's compiled kernels (``_kernels.c``: bilinear votes and their adjoint), if built.

As for the decoders (:mod:`ibec3_ros.io.native`): the package's build compiles them,
numpy does the same work without them, and ``IBEC3_NATIVE=0`` switches them off.
"""

from __future__ import annotations

import os

__all__ = ['kernels']

try:
    from . import _kernels as _module
except ImportError:  # not built on this platform
    _module = None


def kernels():
    """The ``_kernels`` module, or None when it is not built or switched off."""
    return _module if _module is not None and os.environ.get('IBEC3_NATIVE', '1') != '0' \
        else None
