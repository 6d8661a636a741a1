"""The switch of the compiled (numba) kernels of the closed loop.

:data:`AVAILABLE`: numba imports (and ``MUDECA_NUMBA=0`` is not set in the
environment).  :data:`USE`: whether the loop and the initiator run the kernels
(:mod:`mudeca.tracker.sector_kernel`, :mod:`mudeca.tracker.scan_kernel`,
:mod:`mudeca.tracker.init_kernel`) -- ``AVAILABLE`` unless set otherwise; the
tests set it to False to run the numpy reference path, which every kernel
follows operation for operation.
"""

from __future__ import annotations

import os
from collections.abc import Callable

__all__ = ["AVAILABLE", "USE", "jit"]

try:
    if os.environ.get("MUDECA_NUMBA", "1") == "0":
        raise ImportError("disabled by MUDECA_NUMBA=0")
    from numba import njit
except ImportError:  # pragma: no cover - numba is a dependency; the numpy path remains
    AVAILABLE = False
else:
    AVAILABLE = True

USE = AVAILABLE


def jit(f: Callable | None = None, *, nogil: bool = False) -> Callable:
    """``numba.njit(cache=True)`` of ``f`` when numba is available, else ``f`` itself.

    ``nogil``: the compiled function releases the GIL (threads run it side by side).
    Also a decorator with keywords: ``@jit(nogil=True)``.
    """
    if f is None:
        return lambda g: jit(g, nogil=nogil)
    if not AVAILABLE:
        return f
    return njit(cache=True, nogil=True)(f) if nogil else njit(cache=True)(f)
