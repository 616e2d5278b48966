"""A sweep task that reports its process's BLAS pools (imported by the sweep workers)."""

from __future__ import annotations


def blas_threads(_: int) -> list[int]:
    """Threads of every BLAS pool of this process (a sweep task, for the workers)."""
    from threadpoolctl import threadpool_info

    return [int(i["num_threads"]) for i in threadpool_info() if i["user_api"] == "blas"]
