"""Compiled hot paths: numba kernels where numba imports, the readable Python versions where not.

Each compiled kernel lives in a ``*_kernels`` module beside the readable code it stands for
(:mod:`firmware_sim.plant_kernels` beside :mod:`firmware_sim.plant`, …), written on floats and
float arrays with numba's ``njit(cache=True)`` and no fastmath, so it evaluates the equations of its
readable twin in the same order; the tests hold the two to 1e-12 on random inputs.

Users import a kernel module through :func:`kernels` when they are built, never at module import:
processes that never build a simulated vehicle, an estimator or a control core do not import numba.
When numba is missing or broken, :func:`kernels` returns None (one warning per process, then
debug notes) and every user
runs its readable version. ``cache=True`` keeps the machine code beside the sources
(``__pycache__``), so only the first process after a change of a kernel compiles it.
"""

from __future__ import annotations

import logging
from types import ModuleType
from typing import Callable

log = logging.getLogger(__name__)

_enabled = True
_failed: set[str] = set()


def kernels(load: Callable[[], ModuleType]) -> ModuleType | None:
    """The kernel module ``load()`` returns, or None: numba unavailable, or switched off.

    ``load`` is a function of the user's module that imports its kernel module with a plain import
    statement, so the import is an edge the layering check sees (no module named by a string here).
    """
    module = f"{load.__module__}.{load.__qualname__}"
    if not _enabled or module in _failed:
        return None
    try:
        return load()
    except Exception as exc:  # ImportError of numba, a broken llvmlite
        level = logging.DEBUG if _failed else logging.WARNING  # one warning per process, the rest quieter
        _failed.add(module)
        log.log(level, "compiled kernels %s unavailable (%s): the readable Python version runs instead", module, exc)
        return None


def set_enabled(enabled: bool) -> bool:
    """Use the compiled kernels (True) or the readable versions (False) in everything built from now
    on; returns the previous setting. The benchmarks' baseline and the fallback's tests switch them off."""
    global _enabled
    old, _enabled = _enabled, bool(enabled)
    return old


def enabled() -> bool:
    """Whether users built now take the compiled kernels (if they import)."""
    return _enabled
