"""BLAS thread pools pinned for small matrices in every bench entry point and worker.

calib.threads.pin_blas_threads limits the pools with threadpoolctl unless the usual
environment variables (OMP_NUM_THREADS, OPENBLAS_NUM_THREADS, ...) are set. threadpoolctl
limits the libraries loaded when it is called, and numpy's and scipy's wheels each bundle
their own OpenBLAS, scipy's loaded with scipy.linalg: pinned before that import, scipy's
pool keeps every core. So both are imported first.
"""

from __future__ import annotations


def pin_threads() -> None:
    """Load numpy's and scipy's BLAS, then pin them (calib.threads); idempotent."""
    import numpy  # noqa: F401
    import scipy.linalg  # noqa: F401

    from calib.threads import pin_blas_threads

    pin_blas_threads()
