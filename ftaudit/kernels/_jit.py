"""The one numba decorator of ftaudit's kernels, and whether their on-disk cache is cold."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba

_F = TypeVar("_F", bound=Callable[..., Any])


_COMPILED: list[Any] = []  # every kernel made by njit, in the stages' modules imported so far


def njit(func: _F) -> _F:
    """``numba.njit(cache=True, nogil=True)`` with the signature kept for mypy (numba ships no
    stubs)."""
    kernel = numba.njit(cache=True, nogil=True)(func)
    _COMPILED.append(kernel)
    return cast(_F, kernel)


def cache_is_cold() -> bool:
    """Whether no kernel has a compiled copy on disk for its current source, so that the first
    analysis compiles them all (about half a minute): numba's cache index of each kernel, read
    as numba reads it (missing, of another numba or of an older source: not usable). False
    when the cache cannot be inspected (a numba whose cache internals differ)."""
    try:
        return not any(k._cache._cache_file._load_index() for k in _COMPILED)
    except Exception:  # numba's private cache API: when it differs, say nothing
        return False
