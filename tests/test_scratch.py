"""Where temporary folders go (orchestrator.scratch): in a Dask task, the worker's own folder,
which Dask removes with the worker, also a killed one; elsewhere the system's temp folder."""

from __future__ import annotations

import logging
import tempfile
from pathlib import Path

from orchestrator import scratch


def test_outside_a_worker_temporary_folders_go_to_the_system_temp_folder(tmp_path: Path,
                                                                         monkeypatch) -> None:
    """scratch_dir is the temp folder (TMPDIR); mkdtemp makes a folder there named with its
    prefix (what the leftover checks look for), or under the folder it is given."""
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    assert scratch.scratch_dir() == str(tmp_path)
    made = Path(scratch.mkdtemp("awes_test_"))
    assert made.is_dir() and made.parent == tmp_path and made.name.startswith("awes_test_")
    under = tmp_path / "worker"
    under.mkdir()
    assert Path(scratch.mkdtemp("awes_test_", str(under))).parent == under


def test_in_a_dask_task_temporary_folders_go_to_the_workers_own_folder() -> None:
    """A task's scratch_dir and mkdtemp use its worker's local directory, not the temp folder."""
    from dask.distributed import Client, LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=None, silence_logs=logging.ERROR) as cluster:
        with Client(cluster) as client:
            (local,) = client.run(lambda dask_worker: dask_worker.local_directory).values()
            assert client.submit(scratch.scratch_dir, pure=False).result() == local
            made = Path(client.submit(scratch.mkdtemp, "awes_test_", pure=False).result())
            assert made.is_dir() and made.parent == Path(local)
