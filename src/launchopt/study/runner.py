"""Run a sweep: plan the continuation paths, hand them to a back end, store every case.

Back ends (the results never depend on which one ran them, see :mod:`.grid`):

- ``workers=1``: this process, path after path;
- ``workers=N``: a local pool of N processes (default: one per core). Each worker rebuilds
  the problem once and writes every finished case to the SQLite store itself, so a killed
  worker or a killed sweep loses only the cases being solved at that moment;
- ``scheduler=ADDRESS``: a Dask distributed cluster (``pip install launchopt[dask]``). Workers
  may be on other machines, so each path's rows come back to this process, which stores
  them as each path finishes.

A path whose warm start is a case of another path (a row of the grid, see :meth:`Grid.plan`)
is handed out as soon as that case is stored. Re-running the same sweep on the same store
skips the stored cases and resumes each path from its last stored optimum.
"""

from __future__ import annotations

import os
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path as FilePath
from typing import Any, Mapping

import multiprocessing

from ..problem import Problem
from ..yamlfile import ProblemError
from .grid import Grid, Path
from .paths import ProblemRef, problem_of, problem_ref, solve_path
from .progress import Progress
from .store import Store, StudyIdentity

#: How often the pool's driver looks at the store for newly finished cases (s).
POLL_INTERVAL = 0.02


class WorkerDied(RuntimeError):
    """A worker process ended without finishing its path (killed, or out of memory)."""


@dataclass
class SweepResult:
    """What a sweep did.

    Attributes
    ----------
    store
        The results store.
    rows
        Every stored case (also those of earlier runs), by case number.
    solved, skipped
        Cases solved by this run, and cases found in the store already.
    elapsed
        Wall time of this run (s), set-up included.
    backend
        ``serial``, ``processes N`` or ``dask ADDRESS``.
    """

    store: FilePath
    rows: list[dict[str, Any]]
    solved: int
    skipped: int
    elapsed: float
    backend: str
    total: int = 0

    @property
    def complete(self) -> bool:
        """True when every case of the grid has a row."""
        return len(self.rows) == self.total

    @property
    def statuses(self) -> dict[str, int]:
        """How many cases ended with each status."""
        out: dict[str, int] = {}
        for r in self.rows:
            out[r["status"]] = out.get(r["status"], 0) + 1
        return out


def study_identity(kind: str, problem: Problem, overrides: Mapping[str, str], grid: Grid) -> StudyIdentity:
    """The identity of a sweep of ``problem`` (see :class:`StudyIdentity`)."""
    ref = problem_ref(problem, overrides)
    return StudyIdentity(kind, str(problem.path or problem.name), ref.content_hash,
                         {k: str(v) for k, v in overrides.items()}, grid.to_dict(), grid.names,
                         tuple(problem.design.names), problem.source,
                         f"{problem.design.sense} {problem.design.objective.text}")


def check_axes(problem: Problem, grid: Grid) -> None:
    """Every swept name must be a named parameter of the problem (ProblemError otherwise)."""
    if problem.design is None:
        raise ProblemError(f"{problem.path or problem.name}: has no design block: nothing to sweep")
    for name in grid.names:
        problem.with_parameters({name: "0"})  # raises with a did-you-mean when it is not one


def run_sweep(problem: Problem, grid: Grid, store_path: str | FilePath, overrides: Mapping[str, str] | None = None,
              workers: int | None = None, scheduler: str | Any | None = None, progress: Progress | None = None,
              kind: str = "sweep", warm_starts: bool = True) -> SweepResult:
    """Solve every case of ``grid`` not yet in the store at ``store_path``.

    Parameters
    ----------
    problem
        The loaded problem (with ``overrides`` applied).
    grid
        The swept named parameters and their values.
    store_path
        The SQLite results store (created, or resumed when it holds this same study).
    overrides
        The ``--set`` values the problem was loaded with (part of the study's identity).
    workers
        Processes of the local pool (default: one per core; 1: this process).
    scheduler
        A Dask scheduler address (or a ``distributed.Client``): run on that cluster instead.
    progress
        Where progress is shown (default: a bar on stderr when it is a terminal).
    kind
        ``sweep`` or ``table`` (what the store holds).
    warm_starts
        False solves every case cold (to measure what continuation saves).
    """
    t0 = time.perf_counter()
    overrides = dict(overrides or {})
    check_axes(problem, grid)
    identity = study_identity(kind, problem, overrides, grid)
    ref = problem_ref(problem, overrides)
    store_path = FilePath(store_path)
    with Store(store_path, identity) as store:
        done = store.finished()
        skipped = len(done & set(range(grid.size)))
        progress = progress or Progress(grid.size, skipped, label=problem.name)
        progress.start(skipped)
        first, later = grid.plan()
        if workers is None:
            workers = os.cpu_count() or 1
        if scheduler is not None:
            backend = f"dask {scheduler if isinstance(scheduler, str) else 'client'}"
            _run_dask(ref, first, later, store, progress, scheduler, warm_starts)
        elif min(workers, len(first) + len(later)) <= 1:  # one process, or one path: no pool
            backend = "serial"
            _run_serial(ref, first, later, store, progress, warm_starts)
        else:
            workers = min(workers, len(first) + len(later))
            backend = f"processes {workers}"
            _run_pool(ref, first, later, store, progress, workers, store_path, identity, warm_starts)
        rows = store.rows()
    progress.finish()
    return SweepResult(store_path, rows, len(rows) - skipped, skipped, time.perf_counter() - t0, backend, grid.size)


# -- what is left to do ----------------------------------------------------------------------


def _remaining(path: Path, store: Store, done: set[int]) -> tuple[Path, dict | None] | None:
    """The path's unfinished cases and the stored row they warm-start from (None: all done)."""
    left = tuple(c for c in path.cases if c.index not in done)
    if not left:
        return None
    warm = path.warm_from
    for c in path.cases:  # the last stored optimum before the first unfinished case
        if c.index == left[0].index:
            break
        row = store.row(c.index)
        if row is not None and row["status"] == "optimal":
            warm = c.index
    row = store.row(warm) if warm is not None else None
    return Path(left, path.warm_from), row


def _ready(path: Path, done: set[int]) -> bool:
    return path.warm_from is None or path.warm_from in done


# -- back ends ---------------------------------------------------------------------------------


def _run_serial(ref: ProblemRef, first, later, store: Store, progress: Progress, warm_starts: bool) -> None:
    for path in [*first, *later]:
        todo = _remaining(path, store, store.finished())
        if todo is None:
            continue

        def emit(row):
            store.add(row)
            progress.update(row)

        solve_path(ref, todo[0], todo[1], emit, warm_starts)


#: Stores opened by this worker process (pool workers write their rows themselves).
_STORES: dict[str, Store] = {}
_LOCK = threading.Lock()


def _pool_task(ref: ProblemRef, path: Path, warm_row, store_path: str, identity: StudyIdentity,
               warm_starts: bool) -> int:
    """A pool worker: solve a path, storing each case as it finishes."""
    with _LOCK:  # solvers are not thread-safe: one path at a time per process
        if store_path not in _STORES:
            _STORES[store_path] = Store(store_path, identity)
        store = _STORES[store_path]
        return len(solve_path(ref, path, warm_row, store.add, warm_starts))


def _pool_context():
    """fork where it exists: the workers inherit the loaded problem and its compiled NLP."""
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("fork" if "fork" in methods else "spawn")


def _run_pool(ref: ProblemRef, first, later, store: Store, progress: Progress, workers: int,
              store_path: FilePath, identity: StudyIdentity, warm_starts: bool) -> None:
    _prepare(problem_of(ref))  # built before the fork: every worker inherits it
    waiting = list(first) + list(later)
    running: dict = {}
    statuses = store.statuses()
    pool = ProcessPoolExecutor(workers, mp_context=_pool_context())
    try:
        while waiting or running:
            done = set(statuses)
            for path in [p for p in waiting if _ready(p, done)]:
                waiting.remove(path)
                todo = _remaining(path, store, done)
                if todo is not None:
                    running[pool.submit(_pool_task, ref, todo[0], todo[1], str(store_path), identity,
                                        warm_starts)] = path
            finished, _ = wait(list(running), timeout=POLL_INTERVAL, return_when=FIRST_COMPLETED)
            if store.count() != len(statuses):  # workers store their cases themselves
                now = store.statuses()
                for case in sorted(set(now) - set(statuses)):
                    progress.update({"status": now[case]})
                statuses = now
            for future in finished:
                running.pop(future)
                future.result()  # a worker's exception (or its death) surfaces here
            if not running and waiting and not any(_ready(p, set(statuses)) for p in waiting):
                waiting[:] = [Path(p.cases, None) for p in waiting]  # their warm cases failed to store: cold
    except BrokenProcessPool:
        pool.shutdown(wait=False, cancel_futures=True)
        raise WorkerDied("a worker process died (killed, or out of memory)") from None
    except BaseException:  # interrupted: stop at once; the stored cases stay
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()


def _prepare(problem: Problem) -> None:
    """Build the problem's NLP and its warm-start solver (loaded from the disk cache when
    compiled before), so that forked workers start with them."""
    from ..optimize.designer import design_nlp

    if problem.design is not None:
        design_nlp(problem, problem.solver_options)._warm_solver()


def _run_dask(ref: ProblemRef, first, later, store: Store, progress: Progress, scheduler, warm_starts: bool) -> None:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise ProblemError("--scheduler needs Dask distributed: pip install 'launchopt[dask]'") from None
    own = not isinstance(scheduler, Client)
    try:
        client = Client(scheduler, set_as_default=False, timeout=30) if own else scheduler
    except (OSError, TimeoutError) as err:
        raise ProblemError(f"--scheduler {scheduler}: cannot connect ({err})") from None
    try:
        waiting = list(first) + list(later)
        done = store.finished()

        def submit_ready() -> list:
            new = []
            for path in [p for p in waiting if _ready(p, done)]:
                waiting.remove(path)
                todo = _remaining(path, store, done)
                if todo is not None:
                    new.append(client.submit(solve_path, ref, todo[0], todo[1], None, warm_starts, pure=False))
            return new

        batch = submit_ready()
        futures = as_completed(batch, loop=client.loop) if batch else None
        pending = len(batch)
        while pending:
            future = next(futures)
            pending -= 1
            for row in future.result():
                store.add(row)
                progress.update(row)
                done.add(row["case"])
            if not pending and waiting and not any(_ready(p, done) for p in waiting):
                waiting[:] = [Path(p.cases, None) for p in waiting]  # their warm cases failed to store: cold
            for f in submit_ready():
                futures.add(f)
                pending += 1
    finally:
        if own:
            client.close()


def default_workers() -> int:
    """One process per core."""
    return os.cpu_count() or 1

