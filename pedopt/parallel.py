"""Where the simulation chunks run: in-process, local joblib/loky processes, or Dask.

Three backends share one small interface (:class:`Backend`: ``map`` a function
over argument tuples, results in order). None of them schedules anything itself:

* ``serial`` -- in this process (``jobs=1``, no scheduler);
* ``loky`` -- ``joblib.Parallel(n_jobs=jobs, backend="loky")`` (``--jobs N``);
* ``dask`` -- a ``distributed.Client``: ``client.submit`` + ``client.gather`` on
  an existing cluster (``--scheduler tcp://HOST:PORT``) or on a LocalCluster
  started here (``--scheduler local:N``: N worker processes, one thread each,
  bound to 127.0.0.1, no dashboard).

Chunking rule (:func:`plan_chunks`)
-----------------------------------
A task (one configuration, one contiguous chunk of m designs) costs a fixed
overhead o (dispatch round trip, pickling the rig, decision space and options,
returning the metrics) plus m * t of simulation, t being the per-design time.
The overhead stays under 10% of the task's simulation time when

    o <= 0.1 * m * t   <=>   m >= m_min = ceil(o / (0.1 * t)).

o is measured once per backend, right after the workers have warmed up, by
timing no-op tasks that carry the real payload (:func:`measure_overhead`); t is
the median per-design time of the previous call's tasks, measured inside the
workers (a conservative 0.5 ms, the fast end of the simulator's range, before
any has run: a short t only makes chunks larger). With n designs per
configuration, C configurations and W worker slots, the number of chunks per
configuration is

    k = min(max(min(n // m_min, ceil(4 W / C)), ceil(W / C)), n)   (and >= 1).

Chunks are split as evenly as possible (:func:`pedopt.optimise.evaluate.chunk_bounds`),
so the smallest has floor(n / k) >= m_min designs whenever k <= n // m_min. About
four tasks per worker let the dynamic schedulers even out designs that stop early
and bound the work lost with a dead worker; more would only add overhead. When
the 10% bound allows fewer tasks than workers, it gives way to one task per
worker: an idle worker costs more wall time than the extra overhead (the measured
fraction is recorded, so such a call shows). In-process evaluation uses one chunk per configuration
(no dispatch cost, and numba's threads already span the batch).

Every design is simulated and scored independently of its batch-mates (the
kernel loops per design), so results are bitwise identical for any chunking and
backend (tests/test_parallel.py holds them to it).

Lost workers: Dask's scheduler reassigns the tasks of a worker that died to the
surviving ones (up to ``distributed.scheduler.allowed-failures`` deaths per task,
3 by default) and a LocalCluster's nannies restart it. joblib/loky gives up the
whole call when a worker dies (``TerminatedWorkerError``); that call is then run
again, up to ``retries`` times, which is safe because tasks are pure.

Dask is the optional extra ``pedopt[dask]``; it is imported only when a
scheduler is asked for. Workers of a ``tcp://`` cluster need the same pedopt,
numpy and numba as this process (checked on connecting) and are best started with
one thread each (``dask worker tcp://HOST:PORT --nworkers N --nthreads 1``): the
tasks already fill the cores, and numba's fallback ``workqueue`` threading layer
is not safe for concurrent calls from several threads of one process.
"""

from __future__ import annotations

import importlib
import math
import os
import re
import time
import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import ModuleType
from typing import Any
from urllib.parse import urlsplit

from pedopt.errors import UserError

MAX_OVERHEAD = 0.1
TASKS_PER_WORKER = 4
DEFAULT_PER_DESIGN_S = 0.5e-3
INSTALL_HINT = "pip install 'pedopt[dask]'  (or: pip install 'dask[distributed]')"
SCHEDULER_FORMS = "'local:N' (a LocalCluster of N >= 1 worker processes) or 'tcp://HOST:PORT'"
CONNECT_TIMEOUT_S = 10.0
"""How long ``tcp://`` waits for the scheduler before giving up (``--connect-timeout``)."""

_LOCAL = re.compile(r"local:(\S*)")


class SchedulerUnreachable(UserError, ConnectionError):
    """No Dask scheduler answered at the address within the connect timeout."""


# ------------------------------------------------------------------ scheduler strings
@dataclass(frozen=True)
class SchedulerSpec:
    """A parsed ``--scheduler``: a LocalCluster of ``workers`` or a cluster at ``address``."""

    text: str
    workers: int | None = None
    address: str | None = None

    @property
    def is_local(self) -> bool:
        return self.workers is not None


def parse_scheduler(text: str) -> SchedulerSpec:
    """Validate a scheduler string: ``local:N`` or ``tcp://HOST:PORT``."""
    if not isinstance(text, str):
        raise TypeError(f"scheduler = {text!r}; expected a string, {SCHEDULER_FORMS}")
    text = text.strip()
    local = _LOCAL.fullmatch(text)
    if local:
        n = local.group(1)
        if not (n.isdigit() and int(n) >= 1):
            raise UserError(
                f"scheduler = {text!r}: {n!r} is not a worker count; expected 'local:N' "
                "with N a positive integer, e.g. 'local:2'"
            )
        return SchedulerSpec(text, workers=int(n))
    if text.startswith("tcp://"):
        parts = urlsplit(text)
        try:
            port = parts.port
        except ValueError:
            port = None
        if not parts.hostname or port is None or not 1 <= port <= 65535:
            raise UserError(
                f"scheduler = {text!r}: expected 'tcp://HOST:PORT' with a host name or "
                "address and a port in 1-65535, e.g. 'tcp://10.0.0.5:8786'"
            )
        if parts.path not in ("", "/") or parts.query or parts.fragment:
            raise UserError(
                f"scheduler = {text!r}: expected 'tcp://HOST:PORT' with nothing after the port"
            )
        return SchedulerSpec(text, address=f"tcp://{parts.netloc}")
    raise UserError(f"scheduler = {text!r}; expected {SCHEDULER_FORMS}")


def import_distributed(purpose: str = "a Dask scheduler") -> ModuleType:
    """``distributed``, or an ImportError that says how to install it."""
    try:
        return importlib.import_module("distributed")
    except ImportError as exc:
        raise ImportError(
            f"{purpose} needs Dask (dask.distributed), which is not installed; install "
            f"the optional extra: {INSTALL_HINT}"
        ) from exc


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity where the OS tells it)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # macOS and Windows have no affinity call
        return os.cpu_count() or 1


def check_worker_count(workers: int, what: str) -> int:
    """Refuse more local worker processes than cores: they only slow the run and its stop.

    Each worker is a whole process with its own simulator; past one per core they queue
    for the same cores, and a Ctrl-C must then stop every one of them.
    """
    cores = usable_cores()
    if workers > cores:
        raise UserError(
            f"{what} = {workers}; this machine gives pedopt {cores} core(s): expected at most "
            f"{cores} local workers (use --scheduler tcp://HOST:PORT for a cluster's workers)"
        )
    return workers


def check_connect_timeout(seconds: float) -> float:
    """A connect timeout must be a finite number of seconds > 0."""
    if isinstance(seconds, bool) or not isinstance(seconds, int | float):
        raise UserError(f"connect timeout = {seconds!r}; expected a number of seconds > 0")
    if not (math.isfinite(seconds) and seconds > 0):
        raise UserError(f"connect timeout = {seconds:g} s; expected a number of seconds > 0")
    return float(seconds)


def check_backend(
    jobs: int = 1, scheduler: str | None = None, connect_timeout: float = CONNECT_TIMEOUT_S
) -> SchedulerSpec | None:
    """Validate the parallel settings without starting anything (fails early)."""
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise UserError(f"jobs = {jobs!r}; expected a positive integer")
    check_worker_count(jobs, "jobs")
    check_connect_timeout(connect_timeout)
    if scheduler is None:
        return None
    spec = parse_scheduler(scheduler)
    if spec.workers is not None:
        check_worker_count(spec.workers, f"scheduler = {scheduler!r}: workers")
    if jobs != 1:
        raise UserError(
            f"jobs = {jobs} with scheduler = {scheduler!r}: give one or the other "
            "(a Dask cluster's workers set the parallelism)"
        )
    import_distributed(f"scheduler = {scheduler!r}")
    return spec


# ------------------------------------------------------------------ chunking rule
def min_chunk(overhead_s: float, per_design_s: float, max_overhead: float = MAX_OVERHEAD) -> int:
    """Fewest designs per task that keep ``overhead_s`` <= ``max_overhead`` of its simulation."""
    return max(1, math.ceil(overhead_s / (max_overhead * per_design_s) - 1e-9))


def plan_chunks(
    n_designs: int,
    n_configurations: int,
    n_workers: int,
    overhead_s: float,
    per_design_s: float,
    *,
    max_overhead: float = MAX_OVERHEAD,
    tasks_per_worker: int = TASKS_PER_WORKER,
) -> int:
    """Number of chunks per configuration for one call (rule in the module docstring)."""
    for name, value in [
        ("n_designs", n_designs),
        ("n_configurations", n_configurations),
        ("n_workers", n_workers),
        ("tasks_per_worker", tasks_per_worker),
    ]:
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise UserError(f"{name} = {value!r}; expected a positive integer")
    if not (math.isfinite(overhead_s) and overhead_s >= 0):
        raise UserError(f"overhead_s = {overhead_s!r}; expected a finite time >= 0 s")
    if not (math.isfinite(per_design_s) and per_design_s > 0):
        raise UserError(f"per_design_s = {per_design_s!r}; expected a finite time > 0 s")
    if not 0 < max_overhead < 1:
        raise UserError(f"max_overhead = {max_overhead!r}; expected a fraction in (0, 1)")
    k_overhead = max(1, n_designs // min_chunk(overhead_s, per_design_s, max_overhead))
    k_workers = math.ceil(n_workers / n_configurations)
    k_balance = math.ceil(tasks_per_worker * n_workers / n_configurations)
    return max(1, min(max(min(k_overhead, k_balance), k_workers), n_designs))


# ------------------------------------------------------------------ backends
def timed(fn: Callable[..., Any], *args: Any) -> tuple[Any, float]:
    """``fn(*args)`` and its duration inside the worker (feeds the per-design time)."""
    t0 = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t0


def _noop(*args: Any) -> None:
    return None


class Backend:
    """Runs ``fn(*args)`` for each tuple of ``calls``; results come back in order."""

    name = "serial"
    in_process = True

    def slots(self) -> int:
        """Tasks that can run at once."""
        return 1

    def map(self, fn: Callable[..., Any], calls: Sequence[tuple[Any, ...]]) -> list[Any]:
        return [fn(*args) for args in calls]

    def close(self) -> None:
        pass

    def describe(self) -> dict[str, Any]:
        return {"backend": self.name, "workers": self.slots()}


class LokyBackend(Backend):
    """joblib's loky processes; a call whose worker died is run again."""

    name = "loky"
    in_process = False

    def __init__(self, jobs: int, retries: int = 2) -> None:
        if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 2:
            raise UserError(f"jobs = {jobs!r}; the loky backend needs an integer >= 2")
        self.jobs = jobs
        self.retries = retries
        self.reruns = 0

    def slots(self) -> int:
        return self.jobs

    def map(self, fn: Callable[..., Any], calls: Sequence[tuple[Any, ...]]) -> list[Any]:
        from joblib import Parallel, delayed
        from joblib.externals.loky.process_executor import TerminatedWorkerError

        for attempt in range(self.retries + 1):
            try:
                # batch_size=1: our chunks are the batches; joblib's auto-batching would
                # regroup them behind the chunking rule's back.
                parallel = Parallel(n_jobs=self.jobs, backend="loky", batch_size=1)
                return list(parallel(delayed(fn)(*args) for args in calls))
            except TerminatedWorkerError:
                if attempt == self.retries:
                    raise
                self.reruns += 1
        raise AssertionError("unreachable")  # pragma: no cover

    def close(self) -> None:
        """Stop the pool's worker processes, so that no run leaves one behind.

        joblib keeps loky's pool alive for reuse after a ``Parallel`` call; an interrupted
        or finished run must not leave those processes running (they would outlive a
        Ctrl-C by minutes, or be orphaned by a second one).
        """
        from joblib.externals.loky import reusable_executor

        executor = getattr(reusable_executor, "_executor", None)
        if executor is not None:
            executor.shutdown(wait=True, kill_workers=True)

    def describe(self) -> dict[str, Any]:
        return {
            "backend": self.name,
            "workers": self.jobs,
            "reruns_after_worker_death": self.reruns,
        }


def _close_dask(client: Any, cluster: Any) -> None:
    try:
        client.close()
    finally:
        if cluster is not None:
            cluster.close()


def _worker_versions() -> dict[str, str]:
    import numba
    import numpy

    import pedopt

    return {"pedopt": pedopt.__version__, "numpy": numpy.__version__, "numba": numba.__version__}


class DaskBackend(Backend):
    """A ``distributed.Client`` on a cluster at an address, or on a LocalCluster started here."""

    name = "dask"
    in_process = False

    def __init__(self, scheduler: str, connect_timeout: float = CONNECT_TIMEOUT_S) -> None:
        self.spec = parse_scheduler(scheduler)
        timeout = check_connect_timeout(connect_timeout)
        distributed = import_distributed(f"scheduler = {scheduler!r}")
        self._KilledWorker = distributed.KilledWorker
        cluster = None
        if self.spec.is_local:
            cluster = distributed.LocalCluster(
                n_workers=self.spec.workers,
                processes=True,
                threads_per_worker=1,
                dashboard_address=None,
                host="127.0.0.1",
                # the scheduler's HTTP routes (health, metrics) stay up without a dashboard:
                # keep them on loopback and off the shared default port 8787
                scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
            )
            try:
                client = distributed.Client(cluster)
            except BaseException:
                cluster.close()
                raise
        else:
            try:
                client = distributed.Client(self.spec.address, timeout=timeout)
            except (OSError, TimeoutError) as exc:
                raise SchedulerUnreachable(
                    f"cannot reach the Dask scheduler at {self.spec.address} within "
                    f"{timeout:g} s ({' '.join(str(exc).split())}); expected 'dask scheduler' "
                    "running there with the port open (or a longer --connect-timeout)"
                ) from exc
        self.client = client
        self.cluster = cluster
        self._finalizer = weakref.finalize(self, _close_dask, client, cluster)
        try:
            self._check_workers()
        except BaseException:
            self.close()
            raise

    def _check_workers(self) -> None:
        # Bitwise reproducibility needs the same code on every worker; refuse a mixed cluster.
        mine = _worker_versions()
        try:
            theirs = self.client.run(_worker_versions)
        except Exception as exc:
            raise RuntimeError(
                f"the workers of {self.spec.text} cannot run pedopt ({exc!r}); install the "
                "same pedopt on every worker"
            ) from exc
        bad = {w: v for w, v in theirs.items() if v != mine}
        if bad:
            raise RuntimeError(
                f"workers of {self.spec.text} run other versions than this process {mine}: {bad}"
            )

    def slots(self) -> int:
        return max(1, sum(self.client.nthreads().values()))

    def map(self, fn: Callable[..., Any], calls: Sequence[tuple[Any, ...]]) -> list[Any]:
        # pure=False: no hashing of the (large) arguments, and no reuse of keys across calls.
        futures = [self.client.submit(fn, *args, pure=False) for args in calls]
        try:
            return list(self.client.gather(futures))
        except self._KilledWorker as exc:
            raise RuntimeError(
                f"Dask gave up on a task after it was running on workers that died "
                f"(distributed.scheduler.allowed-failures times): {exc}"
            ) from exc
        finally:
            for f in futures:
                f.release()

    def close(self) -> None:
        self._finalizer()

    def describe(self) -> dict[str, Any]:
        return {
            "backend": self.name,
            "scheduler": self.spec.text,
            "address": self.client.scheduler.address,
            "workers": self.slots(),
        }


def open_backend(
    jobs: int = 1, scheduler: str | None = None, connect_timeout: float = CONNECT_TIMEOUT_S
) -> Backend:
    """The backend for ``--jobs``/``--scheduler`` (validated first)."""
    check_backend(jobs, scheduler, connect_timeout)
    if scheduler is not None:
        return DaskBackend(scheduler, connect_timeout)
    return LokyBackend(jobs) if jobs > 1 else Backend()


def measure_overhead(backend: Backend, args: tuple[Any, ...], repeats: int = 4) -> float:
    """Per-task overhead in s: slot-time of no-op tasks that carry the payload ``args``.

    A first round starts and warms every worker (imports, unpickling the payload's
    classes); the better of two timed rounds of ``repeats`` tasks per slot gives
    wall * slots / tasks, which charges each task with its share of the dispatcher's
    serial work as if it held a slot (conservative).
    """
    if backend.in_process:
        return 0.0
    slots = backend.slots()
    n = repeats * slots
    backend.map(_noop, [args] * n)
    best = math.inf
    for _ in range(2):
        t0 = time.perf_counter()
        backend.map(_noop, [args] * n)
        best = min(best, time.perf_counter() - t0)
    return best * slots / n


__all__ = [
    "CONNECT_TIMEOUT_S",
    "DEFAULT_PER_DESIGN_S",
    "MAX_OVERHEAD",
    "Backend",
    "DaskBackend",
    "LokyBackend",
    "SchedulerSpec",
    "SchedulerUnreachable",
    "check_backend",
    "check_connect_timeout",
    "import_distributed",
    "measure_overhead",
    "min_chunk",
    "open_backend",
    "parse_scheduler",
    "plan_chunks",
    "timed",
]
