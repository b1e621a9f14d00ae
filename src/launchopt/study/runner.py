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
skips the stored cases and resumes each path from its last stored optima (the same warm
start and secant as an uninterrupted run).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import re
import signal
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path as FilePath
from typing import Any

from ..messages import shorten
from ..problem import Problem
from ..yamlfile import ProblemError, suggestion
from .grid import Grid, Path
from .paths import ProblemRef, problem_of, problem_ref, solve_path
from .progress import Progress
from .store import Store, StudyIdentity

#: How often the pool's driver looks at the store for newly finished cases (s).
POLL_INTERVAL = 0.02

#: Schemes of the Dask scheduler addresses accepted (``HOST:PORT`` alone is ``tcp://``).
SCHEDULER_SCHEMES = ("tcp", "tls", "inproc", "ws", "wss")

#: How long connecting to a Dask scheduler may take before the study gives up (s).
CONNECT_TIMEOUT = 5.0

_HOST = re.compile(r"[A-Za-z0-9_](?:[A-Za-z0-9_.-]*[A-Za-z0-9_])?|\[[0-9A-Fa-f:.]+\]")


class WorkerDied(RuntimeError):
    """A worker process ended without finishing its path (killed, or out of memory)."""


class SchedulerError(ProblemError):
    """A Dask scheduler address that is malformed, or where no scheduler answers (bad input).

    Attributes
    ----------
    address
        The address as given.
    detail
        What is wrong with it (the message without the address).
    """

    def __init__(self, address: object, detail: str):
        self.address, self.detail = address, detail
        super().__init__(f"scheduler address {shorten(str(address))!r}: {detail}")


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


def study_identity(kind: str, problem: Problem, grid: Grid) -> StudyIdentity:
    """The identity of a study of ``problem`` as it is (file, named parameters that differ
    from the file's, solver options) over ``grid`` (see :class:`StudyIdentity`)."""
    ref = problem_ref(problem)
    return StudyIdentity(kind, str(problem.path or problem.name), ref.content_hash, dict(ref.overrides),
                         grid.to_dict(), grid.names, tuple(problem.design.names), problem.source,
                         f"{problem.design.sense} {problem.design.objective.text}", repr(problem.solver_options))


def check_axes(problem: Problem, grid: Grid) -> None:
    """Every swept name must be a named parameter of the problem (ProblemError otherwise)."""
    if problem.design is None:
        raise ProblemError(f"{problem.path or problem.name}: has no design block: nothing to sweep")
    for name in grid.names:
        if name not in problem.parameters:
            hint = suggestion(name, problem.parameters) or f"; named parameters: {', '.join(problem.parameters)}"
            raise ProblemError(f"--grid {shorten(name)}: {problem.path or problem.name} has no named parameter "
                               f"{shorten(name)!r}{hint}")


def run_sweep(
    problem: Problem,
    grid: Grid,
    store_path: str | FilePath,
    workers: int | None = None,
    scheduler: str | Any | None = None,
    progress: Progress | None = None,
    kind: str = "sweep",
    warm_starts: bool = True,
) -> SweepResult:
    """Solve every case of ``grid`` not yet in the store at ``store_path``.

    Parameters
    ----------
    problem
        The loaded problem, as it is to be solved (``--set`` / ``with_parameters`` applied;
        the values the grid sets are replaced case by case).
    grid
        The swept named parameters and their values.
    store_path
        The SQLite results store (created, or resumed when it holds this same study).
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
    check_axes(problem, grid)
    identity = study_identity(kind, problem, grid)
    ref = problem_ref(problem)
    store_path = FilePath(store_path)
    with scheduler_client(scheduler) as client, Store(store_path, identity) as store:  # connected first
        store.forget_errors()  # cases that raised are tried again
        done = store.finished()
        skipped = len(done & set(range(grid.size)))
        progress = progress or Progress(grid.size, skipped, label=problem.name)
        progress.start(skipped)
        first, later = grid.plan()
        if workers is None:
            workers = default_workers()
        if client is not None:
            backend = f"dask {getattr(getattr(client, 'scheduler', None), 'address', None) or 'client'}"
            _run_dask(ref, first, later, store, progress, client, warm_starts)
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


def _remaining(path: Path, store: Store, done: set[int]) -> tuple[Path, list[dict]] | None:
    """The path's unfinished cases, and the stored optima they continue from (the last two
    before the first unfinished case along the path, its warm case included), or None when
    every case is done."""
    left = tuple(c for c in path.cases if c.index not in done)
    if not left:
        return None
    chain = ([path.warm_from] if path.warm_from is not None else []) + [c.index for c in path.cases]
    before = chain[: chain.index(left[0].index)]
    optima: list[dict] = []
    for k in reversed(before):  # the chain's last two optima, as an uninterrupted run had them
        row = store.row(k)
        if row is not None and row["status"] == "optimal":
            optima.insert(0, row)
            if len(optima) == 2:
                break
    return Path(left, path.warm_from), optima


def _ready(path: Path, done: set[int]) -> bool:
    return path.warm_from is None or path.warm_from in done


# -- back ends ---------------------------------------------------------------------------------


def _run_serial(ref: ProblemRef, first, later, store: Store, progress: Progress, warm_starts: bool) -> None:
    with _deferred_interrupts() as interrupted:
        for path in [*first, *later]:
            todo = _remaining(path, store, store.finished())
            if todo is None:
                continue

            def emit(row):
                store.add(row)
                progress.update(row)
                if interrupted():
                    raise KeyboardInterrupt

            solve_path(ref, todo[0], todo[1], emit, warm_starts)


@contextlib.contextmanager
def _deferred_interrupts():
    """Ctrl-C stops a study between two cases: CasADi swallows an interrupt inside IPOPT
    (and a case interrupted half-way would be stored as an error). A second Ctrl-C stops at
    once."""
    flag = []

    def handler(signum, frame):
        if flag:
            raise KeyboardInterrupt
        flag.append(signum)

    if threading.current_thread() is not threading.main_thread() or signal.getsignal(signal.SIGINT) in (
        signal.SIG_IGN,
        None,
    ):  # not ours to handle (e.g. a background job of a shell script)
        yield lambda: False
        return
    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield lambda: bool(flag)
    finally:
        signal.signal(signal.SIGINT, previous)


#: Stores opened by this worker process (pool workers write their rows themselves).
_STORES: dict[str, Store] = {}
_LOCK = threading.Lock()


def _pool_task(
    ref: ProblemRef, path: Path, warm_rows, store_path: str, identity: StudyIdentity, warm_starts: bool
) -> int:
    """A pool worker: solve a path, storing each case as it finishes."""
    with _LOCK:  # solvers are not thread-safe: one path at a time per process
        if store_path not in _STORES:
            _STORES[store_path] = Store(store_path, identity)
        store = _STORES[store_path]
        return len(solve_path(ref, path, warm_rows, store.add, warm_starts))


def _pool_worker_init() -> None:
    """Workers leave Ctrl-C to the driver, which stops them."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _pool_context():
    """fork where it exists: the workers inherit the loaded problem and its compiled NLP."""
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("fork" if "fork" in methods else "spawn")


def _run_pool(
    ref: ProblemRef,
    first,
    later,
    store: Store,
    progress: Progress,
    workers: int,
    store_path: FilePath,
    identity: StudyIdentity,
    warm_starts: bool,
) -> None:
    _prepare(problem_of(ref))  # built before the fork: every worker inherits it
    waiting = list(first) + list(later)
    running: dict = {}
    statuses = store.statuses()
    pool = ProcessPoolExecutor(workers, mp_context=_pool_context(), initializer=_pool_worker_init)
    try:
        while waiting or running:
            done = set(statuses)
            for path in [p for p in waiting if _ready(p, done)]:
                waiting.remove(path)
                todo = _remaining(path, store, done)
                if todo is not None:
                    running[pool.submit(_pool_task, ref, todo[0], todo[1], str(store_path), identity, warm_starts)] = (
                        path
                    )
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
        _stop(pool)
        raise WorkerDied("a worker process died (killed, or out of memory)") from None
    except BaseException:  # interrupted: stop at once; the stored cases stay
        _stop(pool)
        raise
    pool.shutdown()


def _stop(pool: ProcessPoolExecutor) -> None:
    """Stop the workers now (a case being written is rolled back by SQLite)."""
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        process.terminate()
    pool.shutdown(wait=False, cancel_futures=True)


def _prepare(problem: Problem) -> None:
    """Build the problem's NLP and the solvers a solve starts with (loaded from the disk cache
    when compiled before), so that forked workers start with them."""
    from ..optimize.context import design_nlp

    if problem.design is not None:
        design = problem.design_problem()
        design_nlp(design).prepare(design.options.time_limit)


def check_scheduler_address(address: object) -> str:
    """A Dask scheduler address, checked without connecting.

    Accepted: ``SCHEME://HOST:PORT`` with a scheme of :data:`SCHEDULER_SCHEMES` (``tcp``,
    ``tls``, ``ws``, ``wss``; ``inproc://`` takes any non-empty location), or ``HOST:PORT``
    (tcp). HOST is a name, an IPv4 address or a bracketed IPv6 address; PORT is 1 to 65535.

    Returns
    -------
    str
        The address, surrounding spaces removed.

    Raises
    ------
    SchedulerError
        For anything else: an empty address, an unknown scheme, a missing or bad port.
    """
    if not isinstance(address, str):
        raise SchedulerError(address, f"expected an address string, got {type(address).__name__}")
    text = address.strip()
    expected = "expected tcp://HOST:PORT, tls://, ws://, wss://, inproc:// or HOST:PORT"
    if not text:
        raise SchedulerError(address, f"empty; {expected}")
    if any(ch.isspace() for ch in text):
        raise SchedulerError(address, f"contains spaces; {expected}")
    scheme, sep, location = text.partition("://")
    if not sep:
        scheme, location = "tcp", text
    elif scheme.lower() not in SCHEDULER_SCHEMES:
        raise SchedulerError(address, f"unknown scheme {shorten(scheme)!r}; {expected}")
    if not location:
        raise SchedulerError(address, f"no location after {scheme}://; {expected}")
    if scheme.lower() == "inproc":
        return text
    host, colon, port = location.rpartition(":")
    if not colon or not host:
        after = f" after {scheme}://" if sep else ""
        raise SchedulerError(address, f"expected HOST:PORT{after}, got {shorten(location)!r}")
    if not _HOST.fullmatch(host) or len(host) > 253 or max(len(label) for label in host.split(".")) > 63:
        raise SchedulerError(address, f"{shorten(host)!r} is not a host name or IP address")
    if not port.isdigit() or not 1 <= int(port[:6]) <= 65535:
        raise SchedulerError(address, f"port {shorten(port)!r} is not a number from 1 to 65535")
    return text


def connect_scheduler(address: str, timeout: float = CONNECT_TIMEOUT):
    """A ``distributed.Client`` connected to the scheduler at ``address``.

    The address is checked first (:func:`check_scheduler_address`), then asked who it is
    over Dask's own protocol within ``timeout`` seconds, and only then is the client made:
    whatever fails (a closed port, an unroutable host, something that is not a Dask
    scheduler, even the huge allocation Dask attempts on a reply in another protocol) is a
    :class:`SchedulerError` within about ``timeout`` seconds.
    """
    address = check_scheduler_address(address)
    try:
        from distributed import Client
    except ImportError:
        raise SchedulerError(address, "needs Dask distributed: pip install 'launchopt[dask]'") from None
    _probe(address, timeout)
    try:
        return Client(address, set_as_default=False, timeout=timeout)
    except Exception as err:  # noqa: BLE001 - Dask raises many kinds here (OSError, ValueError, MemoryError)
        raise SchedulerError(address, f"cannot connect ({_reason(err, timeout)})") from None


def _reason(err: BaseException, timeout: float) -> str:
    import asyncio

    if isinstance(err, (TimeoutError, asyncio.TimeoutError)) and not str(err):  # distinct before Python 3.11
        return f"no answer within {timeout:g} s"
    if isinstance(err, MemoryError):  # a length prefix read from a reply that is not Dask's
        return "the reply is not Dask's protocol: is it a Dask scheduler?"
    return shorten(" ".join(str(err).split()) or type(err).__name__)


def _probe(address: str, timeout: float) -> None:
    """Ask the scheduler at ``address`` for its identity, in a thread of its own (so that a
    running event loop of the caller does not matter), within ``timeout`` seconds."""
    import asyncio
    import socket
    from concurrent.futures import ThreadPoolExecutor

    from distributed.core import rpc
    from distributed.security import Security

    scheme, sep, location = address.partition("://")
    if not sep or scheme.lower() == "tcp":  # a closed port or an unknown host: at once, not after the timeout
        host, _, port = (location if sep else address).rpartition(":")
        try:
            socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
        except (OSError, UnicodeError, ValueError) as err:
            reason = (
                f"no answer within {timeout:g} s"
                if isinstance(err, TimeoutError)
                else shorten(getattr(err, "strerror", None) or str(err) or type(err).__name__)
            )
            raise SchedulerError(address, f"cannot connect ({reason})") from None

    async def identity() -> Any:
        async with rpc(address, timeout=timeout, connection_args=Security().get_connection_args("client")) as r:
            return await r.identity()

    def ask() -> Any:
        return asyncio.run(asyncio.wait_for(identity(), timeout))

    with ThreadPoolExecutor(1) as executor:
        try:
            reply = executor.submit(ask).result()
        except Exception as err:  # noqa: BLE001 - see connect_scheduler
            raise SchedulerError(address, f"cannot connect ({_reason(err, timeout)})") from None
    if not isinstance(reply, dict) or reply.get("type") != "Scheduler":
        raise SchedulerError(address, "answers, but is not a Dask scheduler")


@contextlib.contextmanager
def scheduler_client(scheduler):
    """The ``distributed.Client`` of ``scheduler``: None for None, a given client as it is, or
    a client connected to an address (:func:`connect_scheduler`) and closed afterwards."""
    if scheduler is None or not isinstance(scheduler, str) and hasattr(scheduler, "submit"):
        yield scheduler
        return
    client = connect_scheduler(scheduler)
    try:
        yield client
    finally:
        client.close()


def _run_dask(ref: ProblemRef, first, later, store: Store, progress: Progress, client, warm_starts: bool) -> None:
    from distributed import as_completed
    from distributed.scheduler import KilledWorker

    waiting = list(first) + list(later)
    done = store.finished()

    def submit_ready() -> list:
        new = []
        for path in [p for p in waiting if _ready(p, done)]:
            waiting.remove(path)
            todo = _remaining(path, store, done)
            if todo is not None:
                new.append(client.submit(_dask_task, ref, todo[0], todo[1], warm_starts, pure=False))
        return new

    batch = submit_ready()
    futures = as_completed(batch, loop=client.loop) if batch else None
    pending = len(batch)
    while pending:
        future = next(futures)
        pending -= 1
        try:
            rows = future.result()
        except KilledWorker as err:
            raise WorkerDied(f"a Dask worker died ({err})") from None
        for row in rows:
            store.add(row)
            progress.update(row)
            done.add(row["case"])
        if not pending and waiting and not any(_ready(p, done) for p in waiting):
            waiting[:] = [Path(p.cases, None) for p in waiting]  # their warm cases failed to store: cold
        for f in submit_ready():
            futures.add(f)
            pending += 1


def _dask_task(ref: ProblemRef, path: Path, warm_rows, warm_starts: bool) -> list[dict]:
    """A Dask task: one path (one at a time per worker process, whatever its threads)."""
    with _LOCK:
        return solve_path(ref, path, warm_rows, None, warm_starts)


def default_workers() -> int:
    """One process per core."""
    return os.cpu_count() or 1
