"""The study's system archive on every Dask worker, as a worker plugin.

A scattered copy lives only on the workers that hold it: when they die (a pre-empted batch job,
a worker that crashed and was restarted by its nanny) every task still to run is cancelled. A
worker plugin is kept by the scheduler and set up on every worker, also on those that join or
restart later. Its own module, so that importing the studies does not import distributed.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from distributed.diagnostics.plugin import WorkerPlugin

from .parallel import SystemRef, archive_key, materialize

if TYPE_CHECKING:
    from distributed import Worker


class SystemPlugin(WorkerPlugin):
    """Writes the archive to the worker's scratch folder when the worker starts (see
    :func:`orchestrator.parallel.materialize`); tasks find it by its :class:`SystemRef`."""

    def __init__(self, archive: bytes) -> None:
        self.archive = archive
        self.ref = SystemRef(archive_key(archive))
        self.name = f"awes-cosim-system-{self.ref.key}"

    def setup(self, worker: Worker) -> None:
        """Materialize the archive in this worker process, in the worker's own directory (Dask
        removes it with the worker, also a killed one: orchestrator/scratch.py)."""
        materialize(self.archive, worker.local_directory)
