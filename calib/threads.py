"""Thread pools sized for small matrices: one BLAS thread per process by default.

The identification's matrices are small (a few hundred rows): a multi-threaded BLAS only
adds synchronisation, and on a loaded machine oversubscribes the cores (500 poses took
2.1-3.8 s with the default pools against 45 ms with one thread). Every entry point calls
`pin_blas_threads` first; the usual environment variables, when set, win. The library
functions (calib.api) run under `pinned`: the same pools for the call, restored after, so
a call gives the command line's numbers to the last bit.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, ParamSpec, TypeVar

ENV_VARS: tuple[str, ...] = (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "BLIS_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
)
_LIMITS: list[Any] = []  # keeps the limiter alive for the life of the process


def user_set_threads() -> bool:
    """True when one of the usual thread-count environment variables is set."""
    return any(os.environ.get(name) for name in ENV_VARS)


def pin_blas_threads(limit: int = 1) -> None:
    """Limit the BLAS pools to `limit` threads for this process, unless the user set them."""
    if user_set_threads() or _LIMITS:
        return
    # threadpoolctl limits the libraries already loaded, and numpy and scipy each bring
    # their own OpenBLAS: load both first (the identification imports them anyway).
    import numpy  # noqa: F401
    import scipy.linalg  # noqa: F401
    from threadpoolctl import threadpool_limits

    _LIMITS.append(threadpool_limits(limits=limit, user_api="blas"))


@contextmanager
def blas_threads(limit: int = 1) -> Iterator[None]:
    """pin_blas_threads for the duration of a block, the pools restored after (a library
    call must not change its caller's threads); nothing when already pinned or set."""
    if user_set_threads() or _LIMITS:
        yield
        return
    import numpy  # noqa: F401
    import scipy.linalg  # noqa: F401
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=limit, user_api="blas"):
        yield


P = ParamSpec("P")
R = TypeVar("R")


def pinned(function: Callable[P, R]) -> Callable[P, R]:
    """`function` run under blas_threads()."""

    @functools.wraps(function)
    def call(*args: P.args, **kwargs: P.kwargs) -> R:
        with blas_threads():
            return function(*args, **kwargs)

    return call
