"""Compiling the 1 kHz fast path with numba, for the kernels that sit beside their references.

Each compiled kernel (``*_kernel``, ``*_1`` for one joint) lives in the module of the concept it
speeds up, at the end of that module, and is a scalar, loop-per-joint transcription of a
readable numpy reference there or nearby; the kernel's docstring names its reference and the
reference's names the kernel, and the tests check each pair on random states. numpy calls on
7-element arrays cost about a microsecond each in overhead, so the references take ~300 us per
period where the kernels take a few.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba

F = TypeVar("F", bound=Callable[..., Any])


def jit(fn: F) -> F:
    """Compile ``fn`` with numba (cached on disk beside its module after the first run)."""
    return cast(F, numba.njit(cache=True)(fn))
