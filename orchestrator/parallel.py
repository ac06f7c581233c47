"""Running many simulations at once on Dask (a LocalCluster here, a real cluster elsewhere).

One code path for both: local runs start a ``dask.distributed.LocalCluster`` of worker processes
(one thread each: the FMUs are not thread-safe), remote runs connect to a scheduler, given by its
address or by the scheduler file it wrote (``dask scheduler --scheduler-file``, dask-mpi: what a
batch job knows before it knows the address). The system structure travels to the workers as
bytes in a worker plugin (:func:`share_system`), which the scheduler sets up on every worker,
also on those that join or restart later; each worker writes it to a local file, so workers
need awes-cosim installed but no shared file system.
"""

from __future__ import annotations

import atexit
import contextlib
import dataclasses
import functools
import hashlib
import json
import os
import shutil
import signal
import sys
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .scratch import mkdtemp

if TYPE_CHECKING:
    from collections.abc import Iterable, Iterator

    from distributed import Client, Future

    from .simulation import Branches, RunResult

_MATERIALIZED: dict[str, str] = {}
_SHARED: dict[int, list[str]] = {}  # id(client) -> the worker plugins share_system registered
_START: dict[int, str] = {}  # id(client) -> how to start a worker of its remote scheduler
WORKER_TIMEOUT = 120.0  # s a scheduler without workers is given before the study gives up
CONNECT_TIMEOUT = 10.0  # s given to reach a --scheduler before the study gives up
FILE_TIMEOUT = 120.0  # s a --scheduler-file is waited for (a scheduler starting in the same job)
WATCH_INTERVAL = 2.0  # s between two looks at a remote cluster's workers while tasks run


class ClusterError(RuntimeError):
    """The Dask cluster cannot run the study (no workers, say), stated in one line."""


class ClusterLost(ClusterError):  # noqa: N818 - what happened to the cluster
    """The study's cluster went away while its tasks ran (:func:`finished`): the scheduler, or
    every worker for WORKER_TIMEOUT s."""


class EnvironmentMismatch(ClusterError):  # noqa: N818 - a ClusterError, named for what it is
    """A worker runs other code or packages than the study (:func:`environment_mismatch`): its
    rows would not replay here, and it would fail every task it is given, fast."""


@functools.cache
def environment() -> dict[str, str]:
    """What a worker's results depend on besides the FMUs it is sent: the master's own code
    (a digest of orchestrator/*.py) and the numerical packages it and the FMUs import."""
    import fmpy
    import pythonfmu

    digest = hashlib.sha256()
    for path in sorted(Path(__file__).parent.glob("*.py")):
        digest.update(path.name.encode() + b"\0" + path.read_bytes())
    return {"awes-cosim master": digest.hexdigest()[:12], "python": sys.version.split()[0],
            "numpy": np.__version__, "fmpy": fmpy.__version__,
            "pythonfmu": pythonfmu.__version__}


def environment_difference(expected: dict[str, str], other: object
                           ) -> tuple[str, str | None, str] | None:
    """The first entry of the :func:`environment` ``expected`` that ``other`` (another
    environment; anything but a dict counts as empty) does not share, as (name, other's
    value or None, expected's value), or None when it shares them all."""
    theirs = other if isinstance(other, dict) else {}
    return next(((key, theirs.get(key), value) for key, value in expected.items()
                 if theirs.get(key) != value), None)


def environment_mismatch(local: dict[str, str], workers: dict[str, dict[str, str]]) -> str:
    """'' when every worker runs what this process runs, else one line naming the difference."""
    for address, theirs in sorted(workers.items()):
        differs = environment_difference(local, theirs)
        if differs:
            key, value, ours = differs
            return (f"worker {address} runs {key} {value}, the study {ours}: install the same "
                    "awes-cosim and packages on every worker, or its rows would not replay here")
    return ""


def scheduler_address(path: str | os.PathLike) -> str:
    """The address a Dask scheduler wrote to its scheduler file ``path`` (``dask scheduler
    --scheduler-file PATH``). A file not there yet is waited for, FILE_TIMEOUT s at most: in a
    batch job the scheduler is started beside the study. A file that is not a scheduler file
    is a UsageError naming it."""
    from .simulation import UsageError

    deadline = time.monotonic() + FILE_TIMEOUT
    unreadable_since: float | None = None
    said = False
    while True:
        try:
            info = json.loads(Path(path).read_text())
            address = info.get("address") if isinstance(info, dict) else None
            if isinstance(address, str) and address:
                return address
            why = "no scheduler 'address' in it"
        except FileNotFoundError:
            why = None
        except (ValueError, UnicodeDecodeError):  # perhaps caught while being written
            why = "not JSON"
        except OSError as err:  # a folder, no permission
            raise UsageError(f"--scheduler-file {path}: {err.strerror or err}") from None
        now = time.monotonic()
        if why is not None:  # a scheduler writes its file at once: give it a second
            unreadable_since = unreadable_since if unreadable_since is not None else now
            if now - unreadable_since > 1.0:
                raise UsageError(f"--scheduler-file {path}: not a Dask scheduler file ({why})")
        elif now > deadline:
            raise ClusterError(f"--scheduler-file {path}: no scheduler wrote it within "
                               f"{FILE_TIMEOUT:g} s (start one with: dask scheduler "
                               f"--scheduler-file {path})")
        elif not said:
            print(f"awes-cosim: waiting for a Dask scheduler to write {path} ...",
                  file=sys.stderr)
            said = True
        time.sleep(0.1)


def _tcp_reason(address: str) -> str | None:
    """The OS's reason a TCP connection to a tcp:// ``address`` fails now ('Connection
    refused'), or None when it connects (or the address is not host:port)."""
    import socket
    from urllib.parse import urlsplit

    try:
        url = urlsplit(address if "://" in address else f"tcp://{address}")
        host, port = url.hostname, url.port
    except ValueError:
        return None
    if url.scheme not in ("tcp", "tls") or not host or port is None:
        return None
    try:
        with socket.create_connection((host, port), timeout=CONNECT_TIMEOUT):
            return None
    except OSError as err:
        return err.strerror or None


class _NotAScheduler(Exception):  # noqa: N818 - what the other side is not
    """Something accepted the connection at a --scheduler address but did not answer Dask's
    handshake (another service: the scheduler's dashboard, say)."""


def _handshake(address: str) -> None:
    """Open and close one Dask comm to ``address``, its handshake included, in bounded time:
    distributed's ``connect`` (2026.11) bounds the connection by its timeout but then waits
    for the other side's handshake without limit, so a Client of a port where another
    service listens (the dashboard's, 8787, for 8786) waited for ever, or read the service's
    reply as a frame length (MemoryError). Raises what ``connect`` raises before it has a
    connection (refused, unknown host, no answer: OSError; a bad address: ValueError), or
    _NotAScheduler. Run in a thread of its own, which works also where an event loop runs."""
    import asyncio

    from distributed.comm import connect
    from distributed.comm.core import CommClosedError, FatalCommClosedError

    limit = CONNECT_TIMEOUT + 2.0  # connect's own timeout first, for a refused connection
    not_dask = ("something accepts connections there but does not answer as a Dask "
                "scheduler ({}; the address is the one `dask scheduler` prints as "
                "'Scheduler at', not its dashboard's)")

    async def probe() -> None:
        try:
            comm = await asyncio.wait_for(connect(address, timeout=CONNECT_TIMEOUT), limit)
        except (FatalCommClosedError, ValueError):
            raise
        except CommClosedError:  # connect retries these until it has a connection
            raise _NotAScheduler(not_dask.format("it closed the connection")) from None
        except TimeoutError:  # the limit here, not connect's own (an OSError)
            raise _NotAScheduler(not_dask.format(f"no handshake within {limit:g} s")
                                 ) from None
        except OSError:
            raise
        except Exception as err:  # its reply read as Dask's frames
            raise _NotAScheduler(not_dask.format(f"its reply: {type(err).__name__}")
                                 ) from None
        await comm.close()

    failed: list[BaseException] = []

    def target() -> None:
        try:
            asyncio.run(probe())
        except BaseException as err:
            failed.append(err)

    thread = threading.Thread(target=target, name="awes-cosim scheduler probe", daemon=True)
    thread.start()
    thread.join()
    if failed:
        raise failed[0]


def _connect(scheduler: str, source: str = "") -> Client:
    """A Client of ``scheduler``; an unreachable one is a UsageError naming it (and the
    ``source`` it was read from) and the reason after CONNECT_TIMEOUT s (not Dask's 30 s and an
    OSError)."""
    import dask
    from dask.distributed import Client

    from .simulation import UsageError

    try:
        _handshake(scheduler)
        with dask.config.set({"distributed.comm.timeouts.connect": f"{CONNECT_TIMEOUT}s"}):
            return Client(scheduler)
    except _NotAScheduler as err:
        raise UsageError(f"cannot reach the Dask scheduler at {scheduler}{source}: {err}"
                         ) from None
    except (OSError, ValueError) as err:  # refused, unknown host, no answer, bad address
        chain, e = [], err
        while e is not None and len(chain) < 20:  # refused, unknown host: the OS's own words
            chain.append(e)
            e = e.__cause__ or e.__context__
        why = next((x.strerror for x in chain if getattr(x, "strerror", None)), None)
        if why is None and isinstance(err, OSError):  # Dask's retries hid the OS's reason
            why = _tcp_reason(scheduler)
        why = (f"{why} (tried for {CONNECT_TIMEOUT:g} s)" if why else
               f"no answer within {CONNECT_TIMEOUT:g} s" if isinstance(err, OSError)
               else " ".join(str(err).split()))
        raise UsageError(f"cannot reach the Dask scheduler at {scheduler}{source}: {why}"
                         ) from err


@contextlib.contextmanager
def dask_client(workers: int = 2, scheduler: str | None = None,
                scheduler_file: str | os.PathLike | None = None) -> Iterator[Client]:
    """A dask.distributed Client: to ``scheduler`` (an address) or to the scheduler that wrote
    ``scheduler_file`` if either is given, else to a fresh LocalCluster of ``workers``."""
    import logging

    from dask.distributed import Client, LocalCluster

    from .simulation import UsageError

    if scheduler and scheduler_file:
        raise UsageError("give a Dask scheduler's address or its scheduler file, not both")
    source, start = "", f"dask worker {scheduler} --nthreads 1"
    if scheduler_file:
        scheduler = scheduler_address(scheduler_file)
        source = f" (read from {scheduler_file})"
        start = f"dask worker --scheduler-file {scheduler_file} --nthreads 1"
    if scheduler:
        client = _connect(scheduler, source)
        try:
            if not client.nthreads():
                print(f"awes-cosim: waiting for workers to connect to {scheduler} ...",
                      file=sys.stderr)
                try:
                    client.wait_for_workers(1, timeout=WORKER_TIMEOUT)
                except TimeoutError:
                    raise ClusterError(
                        f"{scheduler}: no worker connected within {WORKER_TIMEOUT:g} s (start "
                        f"some with: {start})") from None
            mismatch = environment_mismatch(environment(), client.run(environment))
            if mismatch:
                raise EnvironmentMismatch(mismatch)
            threads = max(client.nthreads().values(), default=1)
            if threads > 1:
                print(f"awes-cosim: note: the workers of {scheduler} run up to {threads} threads "
                      "each; these FMUs run Python code under the GIL, so one thread per process "
                      "(dask worker --nthreads 1) is faster", file=sys.stderr)
            _START[id(client)] = start
            yield client
        finally:
            _START.pop(id(client), None)
            if client.status == "running":
                _unshare(client)
                client.close()
            else:  # the scheduler is gone (ClusterLost), and its plugins with it
                _close_quietly(client)
        return
    # The workers are started ignoring SIGINT (an ignored signal stays ignored in a child): a
    # Ctrl-C reaches the whole process group, and this process, not each worker, ends the study
    # and stops them (else every worker prints Dask's tracebacks of its own shutdown).
    main = threading.current_thread() is threading.main_thread()  # signals are set there only
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        # dashboard_address=None still starts the dashboard, on port 8787, with a warning on
        # stderr when that port is taken (distributed 2026.11): a free port instead
        cluster = LocalCluster(n_workers=max(1, int(workers)), threads_per_worker=1,
                               processes=True, dashboard_address=":0",
                               silence_logs=logging.ERROR)
    finally:
        if main:  # None: a handler not set from Python, taken as the default
            signal.signal(signal.SIGINT, signal.SIG_DFL if previous is None else previous)
    client = Client(cluster)
    try:
        yield client
    finally:
        _unshare(client)
        client.close()
        cluster.close()


def finished(client: Client, futures: Iterable[Future]) -> Iterator[Future]:
    """``futures`` as they finish (Dask's ``as_completed``), the cluster of a remote scheduler
    watched meanwhile, where Dask says nothing: a worker that leaves (a killed job, a lost node)
    is a note on stderr, as Dask runs its tasks again on the others; with no worker left, the
    note says the study waits WORKER_TIMEOUT s for one, then ClusterLost saying how to start
    one (Dask would wait for ever). A lost connection to the scheduler (Dask cancels every
    future at once) is ClusterLost too, not a cancelled future for every task left."""
    from concurrent.futures import CancelledError

    from dask.distributed import as_completed

    pending = as_completed(futures)
    remote = client.cluster is None  # a LocalCluster's nannies restart its workers
    address = client.scheduler.address
    start = _START.get(id(client), f"dask worker {address} --nthreads 1")
    workers: set[str] | None = None
    alone_since: float | None = None
    look = time.monotonic()
    while not pending.is_empty():
        if pending.has_ready():
            for future in pending.next_batch(block=False):
                if future.status == "cancelled":
                    try:
                        future.result()
                    except CancelledError as err:
                        if getattr(err, "reason", None) == "scheduler-connection-lost":
                            raise ClusterLost(f"lost the connection to the Dask scheduler at "
                                              f"{address}") from None
                yield future
            continue
        now = time.monotonic()
        if remote and now >= look:
            look = now + WATCH_INTERVAL
            try:
                current = set(client.nthreads(callback_timeout=WATCH_INTERVAL))
            except Exception:  # the scheduler is away: its futures come back cancelled
                current = workers
            if workers is not None and current is not None:
                for gone in sorted(workers - current):
                    if current:
                        print(f"awes-cosim: worker {gone} left {address}; Dask runs its tasks "
                              f"again on the {len(current)} still connected", file=sys.stderr)
                    else:
                        print(f"awes-cosim: worker {gone} left {address} and no worker is "
                              f"connected now; waiting {WORKER_TIMEOUT:g} s for one (start "
                              f"some with: {start})", file=sys.stderr)
                joined = sorted(current - workers)
                if joined and alone_since is not None:
                    print(f"awes-cosim: worker {joined[0]} connected to {address}; going on",
                          file=sys.stderr)
            if current is not None:
                workers = current
                alone_since = None if current else now if alone_since is None else alone_since
            if alone_since is not None and now - alone_since > WORKER_TIMEOUT:
                raise ClusterLost(f"{address}: no worker connected for {WORKER_TIMEOUT:g} s "
                                  f"(start some with: {start})")
        time.sleep(0.05)


def _close_quietly(client: Client) -> None:
    """Close a client that lost its scheduler at once, without Dask's log of the reconnection it
    cuts short (a traceback, or after 10 s 'Failed to reconnect'): the study says it in one
    line."""
    import logging

    def quiet(record: logging.LogRecord) -> bool:
        return False

    logger = logging.getLogger("distributed.client")
    logger.addFilter(quiet)
    try:
        client.close()
    finally:
        logger.removeFilter(quiet)


def _unshare(client: Client) -> None:
    """Remove the worker plugins :func:`share_system` registered through ``client``: a remote
    scheduler would keep each archive and set it up on every worker that joins later."""
    for name in _SHARED.pop(id(client), []):
        with contextlib.suppress(Exception):  # a scheduler already gone
            client.unregister_worker_plugin(name)


def system_archive(structure: str | None = None, replace: list[str] | tuple[str, ...] = (),
                   checks: tuple[dict, ...] = ()) -> bytes:
    """What the workers run: the built reference system or ``structure`` (.ssp or .ssd), with
    ``COMPONENT=FMU`` replacements, as one self-contained .ssp archive.

    The system is first checked as a run checks it before loading an FMU, with each of
    ``checks`` (RunOptions fields: the option sets the study's runs will use), so a replacement
    that does not fit or a bad --set is one line before any worker starts, not a failure in
    every task.
    """
    from . import ssp
    from .build import BUILD_DIR
    from .simulation import RunOptions, check_options, resolve_structure

    path = resolve_structure(RunOptions(structure=structure))
    with ssp.read(path, [BUILD_DIR / "fmus"], ssp.parse_replacements(replace)) as system:
        check_options(system, [RunOptions(**f) for f in checks or ({},)])
        return ssp.bundle(path, [BUILD_DIR / "fmus"], structure=system)  # read once for both


@atexit.register
def _remove_materialized() -> None:
    """Every worker process holds a copy of each system it ran (tens of MB): gone at exit (and
    with the Dask worker's directory when the worker is killed, see scratch.py)."""
    for path in _MATERIALIZED.values():
        shutil.rmtree(Path(path).parent, ignore_errors=True)


@dataclasses.dataclass(frozen=True)
class SystemRef:
    """A study's system archive by its key, as tasks receive it: the archive itself reaches
    each worker once, through :func:`share_system`."""

    key: str


def archive_key(archive: bytes) -> str:
    """The key an archive is materialized under: a digest of its bytes."""
    return hashlib.sha256(archive).hexdigest()[:16]


def share_system(client: Client, archive: bytes) -> SystemRef:
    """Give every worker of ``client``'s cluster the archive, also workers that join or restart
    later (a worker plugin, orchestrator.system_plugin); :func:`dask_client` removes it from
    the scheduler when the study ends."""
    from .system_plugin import SystemPlugin

    plugin = SystemPlugin(archive)
    client.register_plugin(plugin, name=plugin.name)
    _SHARED.setdefault(id(client), []).append(plugin.name)
    return plugin.ref


def materialize(archive: bytes | SystemRef, under: str | None = None) -> str:
    """The path of an .ssp archive in this process's scratch folder (or ``under``): written
    from the bytes (once; removed when the process exits, and with the Dask worker's folder when
    the worker is killed), or for a :class:`SystemRef` the one this worker's plugin wrote."""
    if isinstance(archive, SystemRef):
        path = _MATERIALIZED.get(archive.key)
        if path is None or not os.path.exists(path):
            raise RuntimeError(f"system {archive.key} is not on this worker (its plugin did "
                               "not run here)")
        return path
    key = archive_key(archive)
    path = _MATERIALIZED.get(key)
    if path is None or not os.path.exists(path):
        folder = Path(mkdtemp("awes_system_", under))
        path = str(folder / f"system_{key}.ssp")
        tmp = path + ".tmp"
        Path(tmp).write_bytes(archive)
        os.replace(tmp, path)
        _MATERIALIZED[key] = path
    return path


TRAJECTORY = ("time", "aircraft.x", "aircraft.y", "aircraft.z")


def check_environment(expected: dict[str, str] | None) -> None:
    """In a task: EnvironmentMismatch naming the difference when this worker does not run the
    study's ``expected`` :func:`environment` (a worker that joined after the study's first
    check); the campaign stops on it, one line, keeping the rows it finished."""
    if expected is None or environment() == expected:
        return
    try:
        from distributed import get_worker

        where = get_worker().address
    except (ImportError, ValueError):
        where = f"process {os.getpid()}"
    raise EnvironmentMismatch(environment_mismatch(expected, {where: environment()}))


def run_one(archive: bytes | SystemRef, options: dict, columns: tuple[str, ...] = TRAJECTORY,
            expected: dict[str, str] | None = None, branches: Branches | None = None) -> dict:
    """Worker task: one simulate() run; returns its summary and the requested columns.

    ``expected``: the study's :func:`environment`; a worker that differs raises instead.
    ``branches``: a :class:`~orchestrator.simulation.Branches` whose plan gets the run's
    RunResult; the branches' summaries and columns come back under ``"branches"``.
    """
    from .simulation import RunOptions, simulate

    check_environment(expected)
    opt = RunOptions(**{**options, "structure": materialize(archive), "progress": False})
    try:
        result = simulate(opt, branches=branches)
    except Exception as err:
        return {"summary": {"status": "failed", "error": " ".join(str(err).split())},
                "columns": {}, "branches": []}

    def picked(r: RunResult) -> dict:  # a run that ended before its first step has no columns
        res = r.in_si()  # a replacement's other units too: the studies compare in SI
        return {"summary": r.summary, "columns": {
            c: np.asarray(res[c]) for c in columns if c in res.dtype.names} if len(res) else {}}

    return {**picked(result), "branches": [picked(b) for b in result.branches]}
