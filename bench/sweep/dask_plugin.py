"""The Dask worker plugin that pins each worker's BLAS pools (bench.common.threads).

A module of its own because it subclasses distributed's WorkerPlugin: only imported when
a Dask executor is built, and importable by the workers, which unpickle the plugin.
"""

from __future__ import annotations

from typing import Any

from distributed.diagnostics.plugin import WorkerPlugin

from bench.common.threads import pin_threads

PLUGIN_NAME = "hexbench-pin-blas-threads"


class PinThreadsPlugin(WorkerPlugin):
    """Pins the BLAS pools of every worker it is set up on."""

    def setup(self, worker: Any) -> None:
        pin_threads()
