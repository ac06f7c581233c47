"""Where a process puts its temporary files: a Dask worker's own directory when it runs in one.

A Dask worker killed while it runs tasks (a study stopped with Ctrl-C or SIGTERM, a lost node)
never runs its exit handlers, so files in the system's temp folder would stay behind (tens of MB
per worker: the system archive and the extracted FMUs). Its local directory is removed by Dask
when the worker stops, or purged by the next worker on that machine.
"""

from __future__ import annotations

import tempfile


def scratch_dir() -> str:
    """The running Dask worker's local directory, else the system's temp folder."""
    try:
        from distributed import get_worker

        return str(get_worker().local_directory)
    except (ImportError, ValueError, AttributeError):
        return tempfile.gettempdir()


def mkdtemp(prefix: str, under: str | None = None) -> str:
    """A new temporary folder under ``under``, else under :func:`scratch_dir` (a worker
    plugin's setup, which runs outside any task, passes its worker's local directory)."""
    return tempfile.mkdtemp(prefix=prefix, dir=under or scratch_dir())
