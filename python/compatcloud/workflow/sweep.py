"""Many independent runs (a sweep), in this process or on a Dask cluster.

A study is a list of runs that share nothing: one per resolution, method, tolerance or
γ. :func:`run_sweep` calls ``function(**job)`` for every job, gathers the records in the
order of the jobs (whatever order they finish in), tags each record with where it ran
(``"worker": {"address", "host", "pid"}``) and keeps a run that raised apart, with its
parameters and its error, so one failure does not lose the other runs.

Schedulers (the ``scheduler`` argument; ``--scheduler`` on the command line):

* ``None``, ``"none"`` or ``"serial"``: a plain loop in this process (the library's
  default);
* ``"local"``: the runs go one after the other in this process until they have taken
  :data:`LOCAL_AFTER_SECONDS` (a cluster takes seconds to start, longer than a short
  study), then a :class:`distributed.LocalCluster` on this machine, on loopback, takes the
  rest, and is closed after it (the command line's default). It has ``min(cores, runs
  left)`` worker processes of one thread each (see :func:`local_cluster_shape`); the
  last run left stays in this process, where a cluster would buy nothing;
* a scheduler address such as ``"tcp://10.0.0.5:8786"``: an existing cluster, whose
  workers must be able to import compatcloud;
* a :class:`distributed.Client`: used as it is and left open.

Threads. The Rust core runs its loops on rayon's global thread pool. The binding sets no
thread count of its own (``rust/py/src/lib.rs``): the pool is built on the first parallel
call in a process, with ``RAYON_NUM_THREADS`` threads if that variable is set and one per
logical CPU otherwise. A local cluster therefore sets ``RAYON_NUM_THREADS = cores //
workers`` in each worker's environment before the worker starts, so that workers × rayon
threads ≤ cores; Dask's nanny sets ``OMP_NUM_THREADS``, ``MKL_NUM_THREADS`` and
``OPENBLAS_NUM_THREADS`` to 1 for NumPy's BLAS (unless this process sets them). Start the
workers of an existing cluster the same way, e.g. on a 16-core machine
``RAYON_NUM_THREADS=4 dask worker tcp://10.0.0.5:8786 --nworkers 4 --nthreads 1``.

Same numbers. The core's parallel loops write one result per node and reduce only with
max, so its results do not depend on the thread count, and every other stage is
deterministic: a sweep gives the serial results to the last bit, with one exception.
OpenBLAS splits the dot products of long vectors between its threads, so a multigrid
Krylov solve (``solver="cg"`` or ``"gmres"``, or ``"auto"`` above the direct limits)
rounds by BLAS thread count:
at n = 200 (39,601 unknowns) the error differs in its last two units (10⁻¹⁵ relative)
between a worker (1 BLAS thread) and a serial run on 2 cores. Run the serial sweep with
``OPENBLAS_NUM_THREADS=1`` for bit-identical solves. Letting the workers keep the
serial BLAS thread count instead costs 50-100 % more wall time on 2 cores (measured:
OpenBLAS threads spin beside rayon's).

A local cluster's worker processes are spawned, and import the ``__main__`` module of
the caller: a script that runs a sweep on ``"local"`` must do so under
``if __name__ == "__main__":``.

Interrupting. Ctrl-C on a terminal sends SIGINT to every process of the foreground
group, the cluster's workers too. A local cluster's workers start with SIGINT blocked
(:func:`_sigint_blocked`; a Ctrl-C in the second or two the cluster takes to start
takes effect once it has started), so that only this process sees it: the
KeyboardInterrupt cancels the runs, the cluster's workers (busy in runs nobody waits
for) are killed and the cluster closed, quietly (its logs silenced, a second Ctrl-C
ignored meanwhile), before the KeyboardInterrupt goes on to the caller.
"""

from __future__ import annotations

import contextlib
import contextvars
import logging
import os
import signal
import socket
import threading
import time
import traceback
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field

from tqdm.auto import tqdm

from ..errors import InputError, SweepError

__all__ = [
    "SERIAL",
    "SweepResult",
    "connect",
    "describe_failures",
    "local_cluster_shape",
    "report_stage",
    "run_sweep",
]

_SHOW_STAGE: contextvars.ContextVar[Callable[[str], None] | None] = contextvars.ContextVar(
    "compatcloud_show_stage", default=None
)
"""What shows the stage of the run in progress (set by a serial sweep for each run)."""


def report_stage(stage: str) -> None:
    """Shows ``stage`` (what the run in progress computes now: "correction", "solve")
    beside the run on the bar of the serial sweep that runs it; nothing elsewhere (a
    worker's run, a run outside a sweep)."""
    show = _SHOW_STAGE.get()
    if show is not None:
        show(stage)


SERIAL = ("none", "serial")

SERIAL_DESCRIPTION = {"kind": "serial", "address": None, "workers": 1, "rayon_threads": None}
"""Where the runs of a serial sweep go."""

LOCAL_AFTER_SECONDS = 10.0
"""A ``"local"`` sweep starts its cluster only once the runs done in this process have
taken this long and two runs or more are left: starting a cluster takes seconds, more
than a study of a few small runs takes without one."""
"""The names of the in-process scheduler (``None`` means it too)."""


@dataclass
class SweepResult:
    """What a sweep returns.

    ``records``: the records of the runs that succeeded, in the order of the jobs, each
    with ``"worker"`` added. ``failures``: one dict per run that raised, in the order of
    the jobs: ``index`` (position in the jobs), ``parameters`` (the job), ``type`` and
    ``error`` (exception class name and message), ``traceback`` and ``worker``.
    ``scheduler``: ``kind`` (serial, local, address or client), ``address``, ``workers``
    and ``rayon_threads`` (per worker, where the sweep set it).
    """

    records: list[dict] = field(default_factory=list)
    failures: list[dict] = field(default_factory=list)
    scheduler: dict = field(default_factory=dict)


def local_cluster_shape(n_runs: int, cores: int) -> tuple[int, int]:
    """(worker processes, rayon threads per worker) of a local cluster for ``n_runs``
    runs on ``cores`` cores: ``min(cores, n_runs)`` workers (no idle worker), and the
    cores shared out between them, at least one thread each."""
    workers = max(1, min(int(cores), int(n_runs)))
    return workers, max(1, int(cores) // workers)


def where_running(on_worker: bool) -> dict:
    """Where this code runs: the Dask worker's address (None outside a worker), the
    host name and the process id."""
    address = None
    if on_worker:
        from distributed import get_worker

        address = get_worker().address
    return {"address": address, "host": socket.gethostname(), "pid": os.getpid()}


def _error_info(error: BaseException) -> dict:
    return {
        "type": type(error).__name__,
        "error": str(error),
        "traceback": "".join(traceback.format_exception(type(error), error, error.__traceback__)),
    }


def run_job(function: Callable[..., dict], job: dict, on_worker: bool = False) -> tuple:
    """``("ok", record, where)`` or ``("failed", error info, where)`` for one run: an
    exception becomes data here, on the worker, so it never has to be unpickled."""
    where = where_running(on_worker)
    try:
        return "ok", function(**job), where
    except Exception as error:  # a failed run is a result of the sweep, not its end
        return "failed", _error_info(error), where


def _check_scheduler(scheduler) -> None:
    if scheduler is None or not isinstance(scheduler, str) or scheduler in (*SERIAL, "local"):
        return
    if "://" not in scheduler and ":" not in scheduler:
        raise InputError(
            f"scheduler must be 'none', 'local' or a scheduler address such as "
            f"tcp://host:8786, got {scheduler!r}",
            argument="scheduler",
        )


@contextlib.contextmanager
def connect(scheduler, n_runs: int) -> Iterator[tuple[object | None, dict]]:
    """Context manager: the Dask client of ``scheduler`` for a sweep of ``n_runs`` runs
    (None for a serial sweep) and the description of where the runs go (``kind``,
    ``address``, ``workers``, ``rayon_threads``). A local cluster or a client it opened
    is closed on exit; a client that was passed in is left open."""
    _check_scheduler(scheduler)
    serial = dict(SERIAL_DESCRIPTION)
    if scheduler is None or scheduler in SERIAL or (scheduler == "local" and n_runs <= 1):
        yield None, serial
        return
    from distributed import Client

    if scheduler == "local":
        with _local_cluster(n_runs) as (cluster, threads), Client(cluster) as client:
            yield client, _describe(client, "local", threads)
        return
    if isinstance(scheduler, str):
        with _client_at(scheduler) as client:
            yield client, _describe(client, "address", None)
        return
    yield scheduler, _describe(scheduler, "client", None)


CONNECT_TIMEOUT = 10.0
"""Seconds a sweep waits for the scheduler at an address before it gives up."""


def _client_at(address: str):
    """A Dask client of the scheduler at ``address``, or InputError saying it cannot be
    reached (instead of Dask's traceback)."""
    from distributed import Client

    try:
        return Client(address, timeout=CONNECT_TIMEOUT)
    except (OSError, TimeoutError, ValueError) as error:
        raise InputError(
            f"cannot reach a Dask scheduler at {address!r} within {CONNECT_TIMEOUT:g} s "
            f"({type(error).__name__}: {str(error).splitlines()[0] if str(error) else ''}); "
            "is it running? (`dask scheduler` starts one, `--scheduler local` runs a "
            "cluster on this machine)",
            argument="scheduler",
        ) from None


BLAS_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
"""What Dask's nanny sets to 1 in its workers (unless this process sets them)."""


@contextlib.contextmanager
def _local_cluster(n_runs: int):
    """A LocalCluster for ``n_runs`` runs and its rayon threads per worker.

    The nanny writes its pre-spawn variables (BLAS_VARIABLES = 1, ...) into this
    process's environment too, for the processes it starts later; they are undone.
    """
    from dask.system import CPU_COUNT  # affinity and cgroup quota aware
    from distributed import LocalCluster

    workers, threads = local_cluster_shape(n_runs, CPU_COUNT)
    saved = dict(os.environ)
    cluster, interrupted = None, False
    try:
        with _sigint_blocked():  # the cluster's threads and workers inherit it
            cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address="127.0.0.1:0",  # an HTTP server starts anyway: any port
                silence_logs=logging.ERROR,
                env={"RAYON_NUM_THREADS": str(threads)},
            )
        yield cluster, threads
    except KeyboardInterrupt:  # also one that came while the cluster started
        interrupted = True
        if cluster is not None:
            with _quiet_shutdown():
                _shut_down_now(cluster)
        raise
    finally:
        if cluster is not None and not interrupted:
            cluster.close()
        for key in set(os.environ) - set(saved):
            del os.environ[key]
        os.environ.update(saved)


SHUTDOWN_TIMEOUT = 1.0
"""Seconds an interrupted local cluster is given to close, once its workers are killed."""


@contextlib.contextmanager
def _sigint_blocked():
    """SIGINT blocked in this thread while the block runs (POSIX, main thread only;
    elsewhere nothing changes): the threads started meanwhile inherit the mask, and so
    do the processes they start (through fork and exec), which never see a SIGINT; a
    Ctrl-C meanwhile stays pending and interrupts this thread when the block ends.

    multiprocessing's resource tracker is started first: starting it unblocks SIGINT in
    the thread that does so, which would be a thread of the cluster, the one that then
    starts the workers."""
    if not hasattr(signal, "pthread_sigmask") or (
        threading.current_thread() is not threading.main_thread()
    ):
        yield
        return
    from multiprocessing import resource_tracker

    resource_tracker.ensure_running()
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def _shut_down_now(cluster) -> None:
    """Ends ``cluster`` at once: its worker processes (busy in runs nobody waits for any
    more) are killed, then the cluster is closed, given SHUTDOWN_TIMEOUT seconds."""
    for nanny in list(cluster.workers.values()):
        pid = getattr(nanny, "pid", None)
        if pid:
            with contextlib.suppress(OSError):  # gone already
                os.kill(pid, signal.SIGKILL)
    with contextlib.suppress(Exception):  # a timeout or a closed loop: nothing to add
        cluster.close(timeout=SHUTDOWN_TIMEOUT)


@contextlib.contextmanager
def _quiet_shutdown():
    """While an interrupted cluster shuts down: Dask's logs silenced and a second SIGINT
    ignored (main thread only); both restored after."""
    logger = logging.getLogger("distributed")
    level = logger.level
    logger.setLevel(logging.CRITICAL + 1)
    main = threading.current_thread() is threading.main_thread()
    handler = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        yield
    finally:
        logger.setLevel(level)
        if main:
            signal.signal(signal.SIGINT, handler)


def _describe(client, kind: str, threads: int | None) -> dict:
    return {
        "kind": kind,
        "address": client.scheduler.address,
        "workers": len(client.scheduler_info()["workers"]),
        "rayon_threads": threads,
    }


def _serial(function, jobs: list[dict], bar, describe) -> list[tuple]:
    outcomes = []
    for job in jobs:
        what = describe(job)
        bar.set_postfix_str(what)
        token = _SHOW_STAGE.set(lambda stage, what=what: bar.set_postfix_str(f"{what}: {stage}"))
        try:
            outcomes.append(run_job(function, job))
        finally:
            _SHOW_STAGE.reset(token)
        bar.update()
    return outcomes


def _serial_then_local(function, jobs: list[dict], bar, describe) -> tuple[list[tuple], dict]:
    """The outcomes of the jobs run in this process until LOCAL_AFTER_SECONDS have passed
    with two or more left, then on a local cluster; and where the runs went (the
    cluster's description if one started)."""
    start, outcomes = time.perf_counter(), []
    for job in jobs:
        if len(jobs) - len(outcomes) >= 2 and time.perf_counter() - start > LOCAL_AFTER_SECONDS:
            break
        outcomes += _serial(function, [job], bar, describe)
    rest = jobs[len(outcomes) :]
    if not rest:
        return outcomes, dict(SERIAL_DESCRIPTION)
    with connect("local", len(rest)) as (client, description):
        outcomes += _on_cluster(client, function, rest, bar, describe)
    return outcomes, {**description, "serial_runs": len(jobs) - len(rest)}


def _on_cluster(client, function, jobs: list[dict], bar, describe) -> list[tuple]:
    tag = uuid.uuid4().hex[:8]
    futures = [
        client.submit(run_job, function, job, True, key=f"compatcloud-{tag}-{i}", pure=False)
        for i, job in enumerate(jobs)
    ]
    position = {future.key: i for i, future in enumerate(futures)}
    outcomes: dict[int, tuple] = {}
    try:
        return _gathered(futures, position, outcomes, jobs, bar, describe)
    except KeyboardInterrupt:  # the runs not done are not wanted any more
        with _quiet_shutdown():
            client.cancel(futures, force=True)
        raise


def _gathered(futures, position, outcomes, jobs, bar, describe) -> list[tuple]:
    """The outcomes of ``futures``, in the order of the jobs, as they complete."""
    from distributed import as_completed

    for future in as_completed(futures):
        i = position[future.key]
        try:
            outcomes[i] = future.result()
        except Exception as error:  # the worker died (KilledWorker) or the record was lost
            nowhere = {"address": None, "host": None, "pid": None}
            outcomes[i] = ("failed", _error_info(error), nowhere)
        future.release()
        bar.set_postfix_str(describe(jobs[i]))
        bar.update()
    return [outcomes[i] for i in range(len(jobs))]


def _default_describe(job: dict) -> str:
    """``method=… n=…`` of a job, with its γ and its tolerance where it has them (the
    tolerance only for the adaptations: the other methods do not use it)."""
    shown = [k for k in ("method", "n", "gamma", "tol") if k in job]
    if job.get("method", "adapted") != "adapted":
        shown = [k for k in shown if k != "tol"]
    return " ".join(f"{k}={job[k]}" for k in shown)


def run_sweep(
    function: Callable[..., dict],
    jobs: Sequence[dict],
    *,
    scheduler=None,
    progress: bool | None = None,
    desc: str = "sweep",
    describe: Callable[[dict], str] = _default_describe,
) -> SweepResult:
    """Runs ``function(**job)`` for every job on ``scheduler``
    (:mod:`compatcloud.workflow.sweep`).

    ``function`` must return a dict and be importable by the workers (a module-level
    function of an installed package). ``progress``: a progress bar on stderr (None: only
    on a terminal). Raises :class:`~compatcloud.errors.SweepError` when every run failed
    (it holds the failures), InputError for a scheduler that is not one.
    """
    jobs = [dict(job) for job in jobs]
    disable = None if progress is None else not progress
    _check_scheduler(scheduler)
    bar = tqdm(total=len(jobs), desc=desc, unit="run", disable=disable)
    with bar:
        if scheduler == "local":
            outcomes, description = _serial_then_local(function, jobs, bar, describe)
        else:
            with connect(scheduler, len(jobs)) as (client, description):
                if client is None:
                    outcomes = _serial(function, jobs, bar, describe)
                else:
                    outcomes = _on_cluster(client, function, jobs, bar, describe)
    result = SweepResult(scheduler=description)
    for i, (job, (status, value, where)) in enumerate(zip(jobs, outcomes)):
        if status == "ok":
            result.records.append({**value, "worker": where})
        else:
            result.failures.append({"index": i, "parameters": job, **value, "worker": where})
    if jobs and not result.records:
        first = result.failures[0]
        raise SweepError(
            f"every one of the {len(jobs)} runs failed; the first "
            f"({describe(first['parameters'])}): {first['type']}: {first['error']}",
            failures=result.failures,
        )
    return result


def describe_failures(failures: Sequence[dict]) -> list[str]:
    """One line per failed run: its parameters, the error and where it ran."""
    lines = []
    for failure in failures:
        where = failure.get("worker") or {}
        place = where.get("address") or f"pid {where.get('pid')}"
        lines.append(
            f"failed run {failure['index']} ({_default_describe(failure['parameters'])}) on "
            f"{place}: {failure['type']}: {failure['error']}"
        )
    return lines
