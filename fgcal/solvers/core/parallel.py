"""Many independent solves: on a ``dask.distributed`` cluster, or one after the other in this process.

Everything in fgcal that is many independent solves of one kind — learning-curve points, bootstrap replicates,
the model-selection grid, a batch of datasets — goes through :func:`run_tasks` (or :func:`map_tasks`)::

    with parallel.cluster(workers=2) as client:        # a LocalCluster of 2 processes; workers=1: None (serial)
        rows = parallel.run_tasks(point, sizes, [f"n={n}" for n in sizes], shared=(problem,), client=client,
                                  stage="learning curve")

What it guarantees:

* **the serial answer**: results come back in input order; a task is a function of its input and the shared
  arguments only (callers draw every seed before the tasks, in the serial order), and each worker runs one task at
  a time with one BLAS thread (as the CLI does), so a parallel run gives the serial run's numbers.
* **named failures**: a task that raises comes back as that exception with the task's name in front of its
  message (``learning curve n=10: ...``); :func:`run_tasks` raises the first one (and cancels the rest),
  :func:`map_tasks` returns every outcome. Exceptions are not retried (they are deterministic).
* **dead workers**: a worker process that dies (killed, out of memory) has its task run again on another worker
  by the scheduler (``distributed.scheduler.allowed-failures``, 3 by default; then the task fails, named).
* **progress from the futures**: ``progress(stage, done, total)`` per finished task, an INFO log line per task
  (``-v`` on the CLI) and a per-stage count in the current :class:`Execution` (the CLI prints it at the end),
  also when stderr is not a terminal.

Inside :func:`using` (the CLI's ``--workers`` / ``--scheduler``) library calls that were not given a ``client``
use that one: the solves reached through callbacks (``CalibrationRun.solve`` → bootstrap) run on it too.
"""

from __future__ import annotations

import logging
import math
import os
import sys
import tempfile
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass, field
from typing import Any

from fgcal.errors import FgcalError, InputError

log = logging.getLogger(__name__)

#: environment variables by which a user sets the BLAS / OpenMP thread count: LocalCluster workers get one thread
#: per process (the CLI's own setting) unless the user set one (then it is inherited); the CLI reads them too
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


#: dask settings of fgcal's LocalCluster workers: no statistical profiler (a thread sampling the task's stack every
#: 10 ms, for the dashboard fgcal does not start) and the system monitor / event-loop tick 10x / 25x less often.
#: A worker thread that wants the GIL every few ms makes the solving thread wait for it whenever the OS has not
#: scheduled that thread (a loaded machine): measured with 6 graph solves of 100 configurations in one task on a
#: 2-worker cluster (AMD EPYC 2 cores, load 7-12, 2026-12-24): the task's wall time 13.5 / 12.7 s with dask's
#: defaults, 8.0 / 8.7 s with these, 7.2 / 8.5 s in this process; the worker's other threads used 0.42-0.46 s CPU
#: per ~3.5 s task with the defaults, 0.05-0.07 s with these (docs/speed.md).
#: The memory monitor (spill / pause / terminate thresholds, in the worker and its nanny) every 1 s instead of
#: 100 ms: an idle 2-worker cluster's CPU per 10 s, command (scheduler, nannies) 0.17 -> 0.09-0.11 s, each worker
#: 0.06-0.08 -> 0.03-0.04 s with ``NO_TASK_AHEAD``'s no work stealing (load 10-12, 2026-12-25, docs/speed.md 21).
QUIET_WORKERS = {"distributed.worker.profile.enabled": False, "distributed.admin.system-monitor.interval": "5s",
                 "distributed.admin.system-monitor.disk": False, "distributed.admin.tick.interval": "500ms",
                 "distributed.worker.memory.monitor-interval": "1s"}


#: dask settings of fgcal's LocalCluster scheduler: a worker is sent one task at a time (dask's default 1.1 sends a
#: second one ahead to a worker with one thread; the worker then starts that one when it finishes the first, even
#: when a task of higher priority, e.g. the next step of compare's main chain, has become ready meanwhile: measured
#: 3 s of wall time lost that way at load 8 on the demo, docs/speed.md section 8)
#: No work stealing either: :func:`_run_on` places every task itself, one per worker (the stealing extension's
#: periodic pass over the workers' queues then only costs the scheduler's event loop time).
NO_TASK_AHEAD = {"distributed.scheduler.worker-saturation": 1.0, "distributed.scheduler.work-stealing": False}

#: No active memory manager on fgcal's LocalCluster scheduler: its default policy (ReduceReplicas, every 2 s) drops
#: all but one copy of the inputs :func:`_run_on` broadcasts to every worker (measured: 2 replicas -> 1 after 2 s,
#: distributed 2026.11.0); when the worker holding the last copy dies, the scattered data cannot be recomputed and
#: every task that needs it is cancelled ("already forgotten") instead of run again on another worker — the
#: occasional failure of tests/test_parallel.py::test_a_worker_that_dies_has_its_task_run_again.
KEEP_BROADCAST_COPIES = {"distributed.scheduler.active-memory-manager.start": False}


class TaskError(FgcalError):
    """A task failed with an exception that cannot carry the task's name itself (or its worker died)."""


class NotRun(TaskError):
    """A task cancelled because an earlier one failed (:func:`run_tasks`)."""


@dataclass(frozen=True)
class TaskOutcome:
    """One task: its name, its value or error, its run time [s] and the CPU time of its thread [s] (in the
    worker)."""

    name: str
    value: Any = None
    error: BaseException | None = None
    seconds: float = float("nan")
    cpu_s: float = float("nan")

    @property
    def ok(self) -> bool:
        return self.error is None


@dataclass
class Execution:
    """Where tasks run (``client`` None: in this process) and what ran: per stage, finished / failed counts."""

    client: Any = None
    counts: dict[str, list[int]] = field(default_factory=dict)   # stage -> [done, failed, total]
    seconds: dict[str, float] = field(default_factory=dict)
    #: run once on each worker of ``client`` when it has nothing to do (every task of its stage handed out), e.g.
    #: the imports of a later stage's tasks: ``fgcal compare`` draws its report's figures on the workers after the
    #: solves, and a worker that is done with its solves imports matplotlib then, not at its first figure
    idle: Callable[[], Any] | None = None
    warmed: dict[str, Any] = field(default_factory=dict)         # worker address -> the future of its idle task

    @property
    def workers(self) -> int:
        """Workers of the cluster (1 in this process)."""
        if self.client is None:
            return 1
        return max(len(self.client.scheduler_info().get("workers", {})), 1)

    def summary(self) -> list[str]:
        """One line per stage: ``9 of 9 learning curve tasks done on 2 workers in 12.3 s``."""
        where = f"on {self.workers} workers" if self.client is not None else "in this process"
        return [f"{done} of {total} {stage} tasks done{f', {failed} failed' if failed else ''} {where} in "
                f"{self.seconds.get(stage, 0.0):.1f} s" for stage, (done, failed, total) in self.counts.items()]


_CURRENT: ContextVar[Execution | None] = ContextVar("fgcal_execution", default=None)


@contextmanager
def using(client: Any, idle: Callable[[], Any] | None = None) -> Iterator[Execution]:
    """Library calls inside that are given no ``client`` run their tasks on this one (None: in this process).
    ``idle``: :attr:`Execution.idle` (a module-level function; its value and errors are not used)."""
    ex = Execution(client, idle=idle)
    token = _CURRENT.set(ex)
    try:
        yield ex
    finally:
        _CURRENT.reset(token)
        ex.warmed.clear()


def current_client() -> Any:
    """The client of the enclosing :func:`using` (None: none, or serial)."""
    ex = _CURRENT.get()
    return None if ex is None else ex.client


@contextmanager
def cluster(workers: int = 1, scheduler: str | None = None, timeout_s: float = 20.0, preload: Sequence[str] = ()
            ) -> Iterator[Any]:
    """A ``distributed.Client``: of the scheduler at ``scheduler`` (``tcp://host:port``, an existing cluster), or of
    a LocalCluster of ``workers`` processes (one thread each) when ``workers > 1``; None for ``workers == 1``
    without a scheduler (tasks then run in this process). Closed (and the LocalCluster stopped) on exit.

    The LocalCluster's workers start in the background: the client is returned once the scheduler runs (tasks
    wait for the workers), so the caller prepares its problem while they start. ``preload``: modules each worker
    imports as it starts (what the tasks will need: their import then overlaps with the caller's work instead of
    delaying the first task)."""
    if int(workers) < 1:
        raise InputError(f"workers must be >= 1, got {workers}")
    if scheduler is None and int(workers) == 1:
        yield None
        return
    try:
        from distributed import Client, LocalCluster
    except ImportError:   # pragma: no cover - a dependency of fgcal
        raise InputError("parallel solves need dask.distributed: pip install 'dask[distributed]'") from None
    if scheduler is not None:
        try:
            client = Client(scheduler, timeout=f"{timeout_s}s", set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            raise InputError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
        try:
            yield client
        finally:
            client.close()
        return
    import dask

    env = _blas_environment()
    # dask's nannies start workers with MALLOC_TRIM_THRESHOLD_=65536, which also turns off glibc's dynamic mmap
    # threshold: every large numpy array is then mapped and unmapped anew (select-model on the UR10 tracker set, 2
    # workers: 50.6 s system time, 120 s wall; without it 13.1 s, 75 s; 1 worker 64 s; AMD EPYC 2 cores, load 6-8,
    # 2026-12-24, docs/speed.md). The workers get the rest of dask's pre-spawn environment.
    # The BLAS thread count goes into that environment too: it must be set where numpy is imported, which is the
    # fork server for forked workers (it is set in this process while the cluster runs, as dask does, and restored).
    pre = {k: v for k, v in (dask.config.get("distributed.nanny.pre-spawn-environ", {}) or {}).items()
           if k != "MALLOC_TRIM_THRESHOLD_"}
    method = _start_method(preload)
    if method == "forkserver":
        env = {**env, **_path_environment()}
    saved = {v: os.environ.get(v) for v in env}
    with dask.config.set({"distributed.nanny.pre-spawn-environ": {**pre, **env}, **QUIET_WORKERS, **NO_TASK_AHEAD,
                          **KEEP_BROADCAST_COPIES, "distributed.worker.multiprocessing-method": method}), \
            tempfile.TemporaryDirectory(prefix="fgcal-dask-") as scratch, _restored(saved):
        local = LocalCluster(n_workers=0, threads_per_worker=1, processes=True, dashboard_address=None,
                             silence_logs=logging.ERROR, local_directory=scratch, env=env,
                             preload=[*preload, __name__])     # the last: dask_setup below
        try:
            local.scale(int(workers))       # started in the background (LocalCluster(n_workers=N) waits for them)
            # by address: a Client of the cluster object would wait for the workers
            client = Client(local.scheduler_address, set_as_default=False)
            _EXPECTED_THREADS[id(client)] = int(workers)
            try:
                yield client
            finally:
                _EXPECTED_THREADS.pop(id(client), None)
                client.close()
        finally:
            local.close()


def dask_setup(worker: Any) -> None:
    """dask's worker preload hook (this module is the last of :func:`cluster`'s ``preload``): ``gc.freeze()`` as
    the worker has started — the modules it was forked with (dask, numpy, scipy, gtsam, cv2, fgcal's solvers) and
    its own start-up objects go to the collector's permanent generation, so that the full collections during the
    tasks do not traverse them again and again (Python's documented use after a fork; measured in
    docs/speed.md section 21). Reference counting still frees them; the tasks' own objects are collected as
    before."""
    import gc

    global _OWN_WORKER
    _OWN_WORKER = True
    gc.freeze()


#: this process is a worker of :func:`cluster` (set by :func:`dask_setup`; not a worker of a ``--scheduler`` cluster,
#: whose collector fgcal leaves alone) and the :func:`_run_on` calls whose shared arguments it has frozen
_OWN_WORKER = False
_FROZEN_RUNS: set[str] = set()


def _start_method(preload: Sequence[str]) -> str:
    """How the LocalCluster's nannies start worker processes: ``forkserver`` where the platform has it (a server
    process started with the first worker imports dask and ``preload`` once; every worker is a fork of it, so the
    imports are not paid again per worker, 1.35 s CPU each for fgcal's solvers), else ``spawn`` (dask's default).
    The server's modules are those of the first cluster of this process (``preload`` of later ones is imported by
    their workers as they start)."""
    import multiprocessing

    if "forkserver" not in multiprocessing.get_all_start_methods():    # pragma: no cover - Windows
        return "spawn"
    import distributed.utils

    if not getattr(distributed.utils, "_forkserver_preload_set", False):
        # dask sets its own list on first use (and imports its optional packages here for it): set ours instead
        multiprocessing.get_context("forkserver").set_forkserver_preload(["distributed", *preload])
        distributed.utils._forkserver_preload_set = True
    return "forkserver"


def _blas_environment() -> dict[str, str]:
    """One BLAS thread per worker process, unless the user set a count (then it is inherited)."""
    return {v: "1" for v in BLAS_THREAD_VARIABLES} if not any(os.environ.get(v) for v in BLAS_THREAD_VARIABLES) else {}


def _path_environment() -> dict[str, str]:
    """The fork server imports with this process's ``sys.path`` (Python 3.11's fork server ignores it: a worker
    would unpickle functions from another checkout)."""
    return {"PYTHONPATH": os.pathsep.join(p or os.getcwd() for p in sys.path), "PYTHONSAFEPATH": "1"}


def start_fork_server(preload: Sequence[str] = ()) -> bool:
    """Start now the fork server that :func:`cluster`'s workers will be forked from (it imports dask and
    ``preload`` while this process does its own imports and reads its input, instead of after them); the same
    environment as the server :func:`cluster` would start (dask's pre-spawn environment without
    ``MALLOC_TRIM_THRESHOLD_``, dask's hash seed, one BLAS thread, this process's path; a server that runs already
    is kept). False where workers are spawned (no fork server)."""
    import multiprocessing

    if "forkserver" not in multiprocessing.get_all_start_methods():    # pragma: no cover - Windows
        return False
    from multiprocessing import forkserver

    # not _start_method: it imports distributed (0.2 s CPU) in this process before the server starts (the server
    # imports it; the command's cluster later sets dask's flag, docs/speed.md section 12.5)
    if "distributed" not in sys.modules:
        multiprocessing.get_context("forkserver").set_forkserver_preload(["distributed", *preload])
    else:
        _start_method(preload)
    pre = {k: str(v) for k, v in _pre_spawn_environ().items() if k != "MALLOC_TRIM_THRESHOLD_" and v is not None}
    env = {**{k: os.environ.get(k, v) for k, v in pre.items()}, **_blas_environment(), **_path_environment()}
    if env.get("PYTHONHASHSEED") in (None, "0"):    # as dask's nanny does
        env["PYTHONHASHSEED"] = "6640"
    with _restored({k: os.environ.get(k) for k in env}):
        os.environ.update(env)
        forkserver.ensure_running()
    return True


def _pre_spawn_environ() -> dict:
    """dask's ``distributed.nanny.pre-spawn-environ`` (the user's config over distributed's defaults) without
    importing distributed (which adds its defaults to dask's config as it is imported), and without importing dask
    either where no configuration of the user's can change it (:func:`_dask_config_sources` finds none):
    distributed's defaults then, 0.13 s sooner — the fork server that waits for this is what ``compare --workers
    2``'s first task waits for (docs/speed.md section 27)."""
    defaults = None if "distributed" in sys.modules else _distributed_pre_spawn_defaults()
    if defaults is not None and "dask" not in sys.modules and not _dask_config_sources():
        return dict(defaults)
    import dask.config

    user = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}) or {})
    return user if defaults is None else dict(dask.config.merge(defaults, user))


def _distributed_pre_spawn_defaults() -> dict | None:
    """distributed's own ``nanny.pre-spawn-environ`` from its YAML file, without importing it (None: not found)."""
    import importlib.util

    import yaml

    spec = importlib.util.find_spec("distributed")
    if spec is None or spec.origin is None:    # pragma: no cover - a dependency of fgcal
        return None
    with open(os.path.join(os.path.dirname(spec.origin), "distributed.yaml"), encoding="utf-8") as f:
        # libyaml's loader where PyYAML has it: the same dict, 2 ms instead of 20-40 ms before the server can start
        defaults = yaml.load(f, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))  # noqa: S506 - a safe loader
    return defaults["distributed"]["nanny"]["pre-spawn-environ"] or {}


def _dask_config_sources() -> list[str]:
    """Where dask would find a configuration of the user's: the ``DASK_*`` environment variables and the folders
    of dask's YAML files that exist (``dask.config._get_paths()``'s list, which a test compares with this one)."""
    import site

    folders = [os.getenv("DASK_ROOT_CONFIG", "/etc/dask"), os.path.join(sys.prefix, "etc", "dask"),
               *[os.path.join(prefix, "etc", "dask") for prefix in site.PREFIXES],
               os.path.join(os.path.expanduser("~"), ".config", "dask"), os.environ.get("DASK_CONFIG", "")]
    found = [f for f in dict.fromkeys(folders) if f and os.path.isdir(f)]      # dask lists sys.prefix twice
    return [k for k in os.environ if k.startswith("DASK_")] + found


@contextmanager
def _restored(saved: dict[str, str | None]) -> Iterator[None]:
    """Environment variables ``saved`` (name -> value or None: unset) as they were, on exit."""
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@dataclass(frozen=True)
class After:
    """An argument of a :class:`Task` that is the value of the task at this index of the same :func:`map_graph` (an
    earlier one): the task runs when that one has finished, with its value (on a cluster: where the scheduler puts
    it, the value sent there)."""

    index: int


@dataclass(frozen=True)
class Task:
    """One task of :func:`map_graph`: ``fn(*shared, *args)`` (arguments that are :class:`After` replaced by those
    tasks' values). ``priority``: among the tasks that are ready, a cluster runs the higher first (ties: the earlier
    in the list); the serial run ignores it (list order)."""

    name: str
    fn: Callable
    args: tuple = ()
    priority: int = 0

    @property
    def after(self) -> list[int]:
        """The indices of the tasks this one needs."""
        return [a.index for a in self.args if isinstance(a, After)]

    @property
    def after_positions(self) -> tuple[int, ...]:
        """The positions in :attr:`args` that are :class:`After` (what :func:`_call` replaces by values)."""
        return tuple(k for k, a in enumerate(self.args) if isinstance(a, After))


def _call(fn: Callable, n_shared: int, deps: tuple[int, ...], *args: Any) -> tuple[bool, Any, float, float]:
    """Run one task (in a worker or here): (ok, value or exception, seconds, thread CPU seconds); exceptions are
    returned, not raised, so that the scheduler does not retry them (it does retry a task whose worker died).
    ``deps``: the positions of ``args`` (after the ``n_shared`` shared ones) that are earlier tasks' results (as
    returned here): their values are passed; a failed one makes this task :class:`NotRun`."""
    t0, c0 = time.perf_counter(), time.thread_time()
    if deps:
        args = list(args)
        for k in deps:
            ok, value = args[n_shared + k][:2]
            if not ok:
                return False, NotRun(f"not run (a task it needs failed: {value})"), 0.0, 0.0
            args[n_shared + k] = value
    try:
        return True, fn(*args), time.perf_counter() - t0, time.thread_time() - c0
    except Exception as exc:  # noqa: BLE001 - handed back to the caller, named
        return False, _picklable(exc), time.perf_counter() - t0, time.thread_time() - c0


def _picklable(exc: BaseException) -> BaseException:
    import pickle

    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:  # noqa: BLE001 - any pickling failure: keep the message
        return TaskError(f"{type(exc).__name__}: {exc}")


def named(exc: BaseException, name: str) -> BaseException:
    """``exc`` with the task's name: an fgcal error of the same class with ``name: `` before its message (the CLI's
    exit code stays that of the class), anything else with a note naming the task."""
    if isinstance(exc, FgcalError):
        try:
            out = type(exc)(f"{name}: {exc}")
            out.__cause__ = exc
            return out
        except TypeError:
            return TaskError(f"{name}: {exc}")
    exc.add_note(f"(fgcal task {name})")
    return exc


def map_tasks(fn: Callable, inputs: Sequence[Any], names: Sequence[str], *, shared: Sequence[Any] = (),
              client: Any = None, stage: str = "tasks", progress: Callable[[str, int, int], None] | None = None,
              fail_fast: bool = False) -> list[TaskOutcome]:
    """``fn(*shared, x)`` for every ``x`` of ``inputs``, on ``client`` (default: the enclosing :func:`using`'s; None:
    here, in order); outcomes in input order (module docstring). ``names`` name each task in logs and errors;
    ``shared`` are sent to the cluster once; ``fn`` must be picklable (a module-level function)."""
    if len(names) != len(inputs):
        raise InputError(f"map_tasks: {len(names)} names for {len(inputs)} inputs")
    return map_graph([Task(names[i], fn, (x,)) for i, x in enumerate(inputs)], shared=shared, client=client,
                     stage=stage, progress=progress, fail_fast=fail_fast)


def map_graph(tasks: Sequence[Task], *, shared: Sequence[Any] = (), client: Any = None, stage: str = "tasks",
              progress: Callable[[str, int, int], None] | None = None, fail_fast: bool = False
              ) -> list[TaskOutcome]:
    """Tasks that may need earlier tasks' values (:class:`After`): each runs as soon as those have finished — on a
    cluster, while independent tasks run on the other workers — so a chain of dependent solves overlaps with the
    rest. Outcomes in list order; serial (``client`` None and no enclosing :func:`using`): in list order, which
    must put every task after those it needs. Otherwise as :func:`map_tasks` (whose tasks are independent)."""
    for i, t in enumerate(tasks):
        if any(not 0 <= j < i for j in t.after):
            raise InputError(f"map_graph: task {t.name} needs a task that is not before it in the list")
    client = client if client is not None else current_client()
    ex = _CURRENT.get()
    t0 = time.perf_counter()
    n = len(tasks)
    outcomes: list[TaskOutcome | None] = [None] * n
    done = failed = 0

    def finished(i: int, ok: bool, value: Any, secs: float, cpu: float) -> bool:
        nonlocal done, failed
        name = tasks[i].name
        outcomes[i] = TaskOutcome(name, value if ok else None, None if ok else named(value, name), secs, cpu)
        done += 1
        failed += not ok
        if ok:
            log.info("%s: %s done in %.1f s (%.2f s CPU; %d of %d)", stage, name, secs, cpu, done, n)
        else:
            log.info("%s: %s failed after %.1f s (%d of %d): %s", stage, name, secs, done, n, value)
        if progress is not None:
            progress(stage, done, n)
        return fail_fast and not ok

    try:
        if client is None:
            values: list[tuple[bool, Any, float, float]] = []
            for i, t in enumerate(tasks):
                args = [values[a.index] if isinstance(a, After) else a for a in t.args]
                values.append(_call(t.fn, len(shared), t.after_positions, *shared, *args))
                if finished(i, *values[-1]):
                    break
        else:
            _run_on(client, tasks, shared, stage, finished)
    finally:
        if ex is not None:
            c = ex.counts.setdefault(stage, [0, 0, 0])
            c[0], c[1], c[2] = c[0] + done - failed, c[1] + failed, c[2] + n
            ex.seconds[stage] = ex.seconds.get(stage, 0.0) + time.perf_counter() - t0
    return [o if o is not None else TaskOutcome(t.name, error=NotRun(f"{t.name}: not run (an earlier task failed)"))
            for o, t in zip(outcomes, tasks, strict=True)]


def _run_on(client: Any, tasks: Sequence[Task], shared: Sequence[Any], stage: str,
            finished: Callable[[int, bool, Any, float, float], bool]) -> None:
    """Run ``tasks`` on ``client`` and report each as it finishes (cancel the rest when ``finished`` says so).

    This process decides what runs when (a list scheduler): it keeps one task per worker thread in flight and,
    whenever one finishes, submits the ready task of highest priority (ties: the earlier in the list; ready: every
    task it needs has finished) to the worker that has just become free (where that task's inputs usually are).
    Left to dask, a task that becomes ready is given to a worker by the scheduler's estimates: compare's main graph
    solve went to the busy worker (the one without its staged start) while the free one took a low-priority task
    from the queue, and the chain every other task waits for started a task later (docs/speed.md section 12)."""
    import heapq

    from distributed import as_completed

    tag = uuid.uuid4().hex[:12]
    _wait_for_starting_workers(client)
    shared_f = client.scatter(list(shared), broadcast=True, hash=False) if shared else []   # a list: one each
    n = len(tasks)
    needs = [set(t.after) for t in tasks]
    needed_by: list[list[int]] = [[] for _ in tasks]
    for i, needed in enumerate(needs):
        for j in needed:
            needed_by[j].append(i)
    ready = [(-t.priority, i) for i, t in enumerate(tasks) if not needs[i]]
    heapq.heapify(ready)
    futures: list[Any] = [None] * n
    index: dict[str, int] = {}
    free = _worker_slots(client)         # workers with a free thread: all of them at first, then those whose
    #                                      task has finished and that have no other one
    ran_on: dict[int, str] = {}
    running = as_completed(loop=client.loop)
    slots = _Slots(client)
    ex = _CURRENT.get()
    idle = ex.idle if ex is not None and ex.client is client else None

    def submit() -> None:
        while ready and running.count() < slots():
            i = heapq.heappop(ready)[1]
            t = tasks[i]
            args = [futures[a.index] if isinstance(a, After) else a for a in t.args]
            where = {}
            if free:        # the free worker that holds an input of it, else the one free longest
                w = next((ran_on[j] for j in t.after if ran_on.get(j) in free), free[0])
                free.remove(w)
                where = {"workers": [w], "allow_other_workers": True}
            futures[i] = client.submit(_call_on_worker, t.fn, len(shared_f), t.after_positions, tag, *shared_f, *args,
                                       priority=t.priority, key=f"fgcal-{stage.replace(' ', '_')}-{i}-{tag}",
                                       pure=False, **where)
            index[futures[i].key] = i
            running.add(futures[i])
        if idle is not None and not ready and all(f is not None for f in futures):
            for w in [w for w in dict.fromkeys(free) if w not in ex.warmed]:   # nothing left for it in this stage
                ex.warmed[w] = client.submit(_idle_call, idle, key=f"fgcal-idle-{tag}-{len(ex.warmed)}",
                                             pure=False, workers=[w], allow_other_workers=False)

    try:
        submit()
        while running.count():
            f = next(running)
            i = index[f.key]
            try:
                *result, worker = f.result()
            except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker: the worker died too often running it
                result, worker = [False, TaskError(f"{type(exc).__name__}: {exc}"), float("nan"), float("nan")], None
            if finished(i, *result):
                break
            for k in needed_by[i]:
                needs[k].discard(i)
                if not needs[k]:
                    heapq.heappush(ready, (-tasks[k].priority, k))
            if worker is not None:
                ran_on[i] = worker
                free.append(worker)
            submit()
    finally:
        client.cancel([f for f in futures if f is not None] + shared_f)


def _worker_slots(client: Any) -> list[str]:
    """One address per worker thread, the workers in turn: where the first tasks go (left to dask, two of them could
    start on one worker while the other waits)."""
    try:
        workers = client.scheduler_info(n_workers=-1).get("workers", {})
    except Exception:  # noqa: BLE001 - no scheduler information: dask places the first tasks
        return []
    threads = {addr: int(w.get("nthreads", 1) or 1) for addr, w in sorted(workers.items())}
    return [addr for k in range(max(threads.values(), default=0)) for addr, n in threads.items() if k < n]


def _idle_call(fn: Callable[[], Any]) -> None:
    """:attr:`Execution.idle` on a worker: nothing comes back (an error would only matter to the task that needs
    what it prepares, which then does it itself)."""
    try:
        fn()
    except Exception as exc:  # noqa: BLE001 - a preparation only
        log.debug("idle task %s failed: %s", getattr(fn, "__name__", fn), exc)


def _call_on_worker(fn: Callable, n_shared: int, deps: tuple[int, ...], run: str, *args: Any
                    ) -> tuple[bool, Any, float, float, str | None]:
    """:func:`_call` on a worker, with the worker's address at the end (the dispatcher of :func:`_run_on` sends the
    next task there). On a worker of :func:`cluster` (:func:`dask_setup`) the first task of a run (``run``: the
    :func:`_run_on` call) with shared arguments first freezes them, e.g. compare's problem, which every task of the
    run reads: the full collections during its tasks then leave them alone, as the modules (docs/speed.md 21). A
    collection first frees what earlier runs left as cyclic garbage, which a freeze would otherwise keep for good
    (frozen objects are never collected; the shared arguments themselves are freed by their reference counts)."""
    if n_shared and _OWN_WORKER and run not in _FROZEN_RUNS:
        import gc

        _FROZEN_RUNS.add(run)
        gc.collect()     # earlier runs' cyclic garbage (e.g. a hand-eye solve's memo) is freed, not frozen for good
        gc.freeze()
    try:
        from distributed import get_worker

        where = get_worker().address
    except (ImportError, ValueError):     # pragma: no cover - not in a worker
        where = None
    return (*_call(fn, n_shared, deps, *args), where)


#: worker threads a LocalCluster of :func:`cluster` will have (by client id) while its workers are still starting
_EXPECTED_THREADS: dict[int, int] = {}


def _wait_for_starting_workers(client: Any, timeout_s: float = 30.0) -> None:
    """Wait until the workers of a LocalCluster of :func:`cluster` have started (they start in the background):
    the first tasks are given to the workers there are, and one that came later would have none."""
    expected = _EXPECTED_THREADS.get(id(client), 0)
    if expected:
        try:
            client.wait_for_workers(expected, timeout=timeout_s)
        except TimeoutError:  # pragma: no cover - a worker that does not start: run on those there are
            log.warning("%d worker(s) did not start within %.0f s", expected, timeout_s)


class _Slots:
    """How many tasks to keep in flight on a client: its workers' threads (those of a LocalCluster of
    :func:`cluster` counted while they start), at least 1; asked of the scheduler at most every ``every_s``."""

    def __init__(self, client: Any, every_s: float = 2.0) -> None:
        self.client, self.every_s, self.asked, self.threads = client, every_s, -math.inf, 1

    def __call__(self) -> int:
        if time.perf_counter() - self.asked >= self.every_s:
            try:
                threads = int(self.client.scheduler_info(n_workers=0).get("total_threads", 0))
            except Exception:  # noqa: BLE001 - no scheduler information (e.g. closing): keep the last count
                threads = self.threads
            self.threads = max(threads, _EXPECTED_THREADS.get(id(self.client), 0), 1)
            self.asked = time.perf_counter()
        return self.threads


def run_tasks(fn: Callable, inputs: Sequence[Any], names: Sequence[str], **kwargs: Any) -> list[Any]:
    """:func:`map_tasks`, values only: the first failure (in completion order) is raised, named, and the tasks not
    yet finished are cancelled."""
    return _values(map_tasks(fn, inputs, names, fail_fast=True, **kwargs))


def run_graph(tasks: Sequence[Task], **kwargs: Any) -> list[Any]:
    """:func:`map_graph`, values only, failures as in :func:`run_tasks`."""
    return _values(map_graph(tasks, fail_fast=True, **kwargs))


def _values(outcomes: Sequence[TaskOutcome]) -> list[Any]:
    for o in outcomes:
        if not o.ok and not isinstance(o.error, NotRun):
            raise o.error
    for o in outcomes:      # only tasks not run: the first (a cancelled task of a failed run)
        if not o.ok:
            raise o.error
    return [o.value for o in outcomes]


def detach(result: Any) -> Any:
    """A :class:`~fgcal.records.result.CalibrationResult` without what it keeps for later in-process work (its
    ``solve_state``: the GTSAM graph for the noise estimate, a deferred covariance, the outlier refit's robust start;
    and any private attribute code attached), in place. Pickling drops them anyway
    (``CalibrationResult.__getstate__``); detach also frees them in this process."""
    for name in result.in_process_attachments():
        setattr(result, name, None)
    return result
