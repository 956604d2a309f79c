"""The decoders' compiled kernels (``io/csrc/``: ``native.c`` and one file per encoding), when
they were built.

The package's build compiles them (``setup.py``; ``make setup`` or ``colcon build``); on a
platform without a C compiler the build goes on without them and every decoder uses
numpy, with the same results (the property tests hold both to the same reference).
``IBEC3_NATIVE=0`` in the environment switches them off, for comparison.
"""

from __future__ import annotations

import os

__all__ = ['native', 'available']

try:
    from . import _native as _module
except ImportError:  # not built on this platform
    _module = None


def available() -> bool:
    """True when the compiled kernels are there and not switched off."""
    return _module is not None and os.environ.get('IBEC3_NATIVE', '1') != '0'


def native():
    """The ``_native`` module, or None (see :func:`available`)."""
    return _module if available() else None
