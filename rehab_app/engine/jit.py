"""Compilation of the engine's kernels, in one place.

A kernel is a plain Python function over NumPy arrays and records, decorated with
:func:`kernel`: numba compiles it to machine code the first time it is called and keeps
the result on disk (``cache=True``), so later processes load it in milliseconds. With
``NUMBA_DISABLE_JIT=1`` in the environment the same functions run as plain Python (slowly;
useful to step through a kernel in a debugger or to check the compiled code against it).

numba's on-disk cache is keyed on each kernel's own source file only: a kernel whose
callee or whose constants (sample columns, fault codes) live in another module would be
loaded stale after that module changes. The cache folder is therefore named after a hash
of every source file the kernels are built from, so any change compiles afresh.
``NUMBA_CACHE_DIR``, when set, is the parent of that folder.

Kernels use numba's NumPy error model (a division by zero gives ``inf``, never an
exception inside the 1 kHz loop) and never divide by a value that can be zero by design;
the supervisor catches non-finite numbers.
"""

from __future__ import annotations

import hashlib
import os
import pathlib
from collections.abc import Callable
from typing import TypeVar

import numba
import numpy as np

F = TypeVar("F", bound=Callable)

ENGINE_DIR = pathlib.Path(__file__).resolve().parent
KERNEL_SOURCES: tuple[pathlib.Path, ...] = (
    ENGINE_DIR / "jit.py",
    ENGINE_DIR / "layout.py",
    *sorted((ENGINE_DIR / "kernels").glob("*.py")),
    ENGINE_DIR.parent / "controllers" / "laws.py",  # the law codes the kernels dispatch on
)
"""Every file whose code or constants end up in compiled kernels."""

# numba.config sets its settings from the environment at run time (through globals()),
# so its type information does not declare them.
JIT_ENABLED: bool = not numba.config.DISABLE_JIT  # type: ignore[attr-defined]
"""False when ``NUMBA_DISABLE_JIT=1``: kernels run as plain Python."""


def sources_fingerprint() -> str:
    """A short hash of :data:`KERNEL_SOURCES` (names and contents)."""
    digest = hashlib.sha256()
    for path in KERNEL_SOURCES:
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def cache_dir() -> pathlib.Path:
    """Where compiled kernels are kept: ``$NUMBA_CACHE_DIR`` or the user's cache folder
    (``$XDG_CACHE_HOME``, default ``~/.cache``), in a folder named after the sources."""
    root = os.environ.get("NUMBA_CACHE_DIR")
    if root:
        base = pathlib.Path(root)
    else:
        xdg = os.environ.get("XDG_CACHE_HOME")
        base = (pathlib.Path(xdg) if xdg else pathlib.Path.home() / ".cache") / "rehab_app"
    return base / f"kernels-{sources_fingerprint()}"


# Must happen before any kernel is decorated: numba picks the cache location then.
numba.config.CACHE_DIR = str(cache_dir())  # type: ignore[attr-defined]  # set at run time


def kernel(fn: F) -> F:
    """Compile ``fn`` with numba (nopython, cached on disk, NumPy error model)."""
    return numba.njit(cache=True, error_model="numpy")(fn)  # type: ignore[return-value]


def records(array: np.ndarray) -> np.ndarray:
    """``array`` as kernels should receive it.

    Kernels read record fields as attributes (``state.q[j]``). Compiled, they take plain
    structured arrays (the fastest to pass); run as plain Python they need the
    ``np.recarray`` view, whose records support attribute access.
    """
    return array if JIT_ENABLED else array.view(np.recarray)


def struct(*fields: tuple) -> np.dtype:
    """An aligned record type: ``struct(("q", "f8", (2,)), ("k", "i8"))``."""
    return np.dtype(list(fields), align=True)
