"""Numba where it is installed: how this project compiles a kernel, loads it and falls back.

Each hot path with a compiled kernel keeps its numpy code beside it as the fallback
and the reference (the same bits, tested): KL-UCB's solver (:mod:`policies.klucb_kernel`),
hybrid LinUCB's lane step (:mod:`policies.hybrid_kernel`), the engine's decision step
(:mod:`mission.engine.decide_kernel`), the ledger text (:mod:`mission.ledger_text_kernel`)
and the study digest's sums (:mod:`analysis.digest_kernel`). All go through here, so all
handle the same faults the same way (docs/reliability.md): no Numba, no writable cache
place, a damaged cache, a broken install. This module sits in ``policies`` because that package imports nothing of
the others, so the simulator's modules may import it too.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import warnings
from collections.abc import Callable, Iterable
from pathlib import Path
from types import ModuleType


def jit(**options) -> Callable:
    """``numba.njit(**options)`` with the machine code cached on disk where a place is
    writable; compiled in memory, once per process, where none is (a read-only install
    and home, on which Numba refuses ``cache=True``)."""
    _cache_outside_the_install()
    import numba

    def compile(function: Callable) -> Callable:
        try:
            return numba.njit(cache=True, **options)(function)
        except RuntimeError:
            return numba.njit(**options)(function)

    return compile


def _cache_outside_the_install() -> None:
    """Numba's cache in the user's cache folder (``$XDG_CACHE_HOME`` or ``~/.cache``),
    not beside the installed module, unless ``NUMBA_CACHE_DIR`` says otherwise; before
    Numba is imported, which reads it once. Files pip did not install stay behind when
    it uninstalls: a ``policies/__pycache__`` left in site-packages made ``policies`` a
    namespace package that hid a later editable install (the README's two commands,
    one after the other, in one venv)."""
    home = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    os.environ.setdefault("NUMBA_CACHE_DIR", str(home / "mission-sim" / "numba"))


def warm_up(kernels: Iterable, tiny_calls: Callable[[], None]) -> None:
    """Load (or compile) ``kernels`` now, by ``tiny_calls`` with the argument types
    their callers use. A damaged cache (a truncated file, another Numba's) makes
    loading raise: the cache is then emptied and the kernels compiled again, once."""
    kernels = list(kernels)
    for attempt in range(2):
        try:
            tiny_calls()
            return
        except Exception:
            if attempt:
                raise
            for kernel in kernels:
                cache = getattr(kernel, "_cache", None)
                if cache is not None:
                    cache.flush()


def load(module: str, doing: str) -> ModuleType | None:
    """The kernel module ``module``, imported and warmed up (its ``warm_up()``), or None
    where Numba is not installed or fails; then a RuntimeWarning says that ``doing``
    ("KL-UCB runs") goes on without it. Numba takes ~0.6 s to import: call this on
    first use, not at import, so that commands that never need the kernel do not pay.
    """
    if importlib.util.find_spec("numba") is None:
        return None
    _cache_outside_the_install()
    try:
        kernel = importlib.import_module(module)
        kernel.warm_up()
    except Exception as error:  # a broken Numba install: the numpy code is as exact
        warnings.warn(
            f"{doing} without its compiled kernel (Numba failed: {error}); "
            "the results are the same, only slower",
            RuntimeWarning,
            stacklevel=3,
        )
        return None
    return kernel
