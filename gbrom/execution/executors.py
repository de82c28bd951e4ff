"""One executor seam for long offline work (snapshot generation, parameter sweeps).

Everything that runs many independent full-order simulations goes through
:func:`map_tasks`::

    results = map_tasks(simulate_point, points, executor="process", workers=4,
                        progress=True, description="snapshots")

The result list is always in the order of ``items``, whatever order the tasks
complete in. Three back ends are available:

``"serial"`` (default)
    A plain loop in the calling process.
``"process"``
    :class:`concurrent.futures.ProcessPoolExecutor` with the ``"spawn"`` start
    method and BLAS/OpenMP thread pools limited to one thread per worker.
``"dask"``
    A :class:`distributed.Client`: connect to a scheduler address, use a
    client the caller passes in (never closed here), use the current default
    client, or start a temporary local cluster. Dask is imported lazily, only
    on this path.

An already constructed :class:`concurrent.futures.Executor` (or a
``distributed.Client``) may also be passed as ``executor``; it is used as is
and not shut down.

A failing task is re-raised in the caller as :class:`TaskError`, whose message
names the failing item and whose ``__cause__`` is the original exception;
outstanding tasks are cancelled.

:class:`ExecutorSpec` is the validated, CLI-friendly description of the
back end (``ExecutorSpec.from_cli(workers, scheduler)``).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing
import os
import pickle
import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

from .progress import NullProgress, Progress

__all__ = [
    "BLAS_THREAD_ENV_VARS",
    "EXECUTOR_KINDS",
    "ExecutorSpec",
    "TaskError",
    "map_tasks",
]

T = TypeVar("T")
R = TypeVar("R")

#: Allowed values of ``ExecutorSpec.kind`` / string values of ``map_tasks(executor=...)``.
EXECUTOR_KINDS: tuple[str, ...] = ("serial", "process", "dask")

#: Environment variables read by OpenMP / OpenBLAS / MKL / Accelerate / numexpr when
#: their thread pools are created (i.e. when numpy/scipy load their BLAS).
BLAS_THREAD_ENV_VARS: tuple[str, ...] = (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
    "NUMEXPR_NUM_THREADS",
)

#: Start method of the process pool. "spawn" starts every worker as a fresh
#: interpreter: forking a parent that already runs BLAS/OpenMP thread pools (numpy
#: and scipy start them on first use) can deadlock the child or break its thread
#: pool, fork is unavailable on Windows and not the default on macOS, and a fresh
#: interpreter is what lets the BLAS thread limit take effect *before* numpy loads.
#: "forkserver" would also be fork-safe but is POSIX-only; the extra start-up cost
#: of spawn (~0.1-0.5 s per worker) is negligible against full-order simulations.
_START_METHOD = "spawn"

_REPR_LIMIT = 200

_DASK_MISSING = "Dask is not installed: pip install 'gbrom[dask]'"


# --------------------------------------------------------------------------- errors
class TaskError(RuntimeError):
    """A task run through :func:`map_tasks` raised an exception.

    Parameters
    ----------
    message : str
        Full message; names the failing item and contains the original
        exception's type and text.
    index : int or None
        Position of the failing item in ``items``.
    item : object
        The failing item itself.

    Notes
    -----
    The original exception is attached as ``__cause__`` (for the process and
    Dask paths it carries the remote traceback).
    """

    def __init__(self, message: str, index: int | None = None, item: Any = None) -> None:
        super().__init__(message)
        self.index = index
        self.item = item

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (self.args[0], self.index, self.item))

    @classmethod
    def from_exception(cls, index: int, item: Any, exc: BaseException) -> TaskError:
        """Build the error for ``items[index]`` failing with ``exc``."""
        text = str(exc)
        detail = f"{type(exc).__name__}: {text}" if text else type(exc).__name__
        return cls(f"task {index} failed for item {_short_repr(item)}: {detail}", index, item)


def _short_repr(obj: Any, limit: int = _REPR_LIMIT) -> str:
    try:
        text = repr(obj)
    except Exception as exc:  # a broken __repr__ must not hide the real error
        text = f"<{type(obj).__name__} (repr failed: {type(exc).__name__})>"
    if len(text) > limit:
        text = text[: limit - 3] + "..."
    return text


# --------------------------------------------------------------------------- spec
@dataclass(frozen=True)
class ExecutorSpec:
    """Validated description of an execution back end.

    Parameters
    ----------
    kind : {"serial", "process", "dask"}
        Back end.
    workers : int or None
        Number of worker processes (``"process"``; default ``os.cpu_count()``)
        or of local Dask workers when no scheduler is given. Must be ``>= 1``;
        ``"serial"`` only accepts ``None`` or ``1``.
    scheduler : str or distributed.Client or None
        Only for ``kind="dask"``: a scheduler address such as
        ``"tcp://127.0.0.1:8786"`` or an existing client. Cannot be combined
        with ``workers`` (the cluster's size is set where the cluster runs).

    Raises
    ------
    ValueError
        Naming the offending parameter and the allowed values.
    """

    kind: str = "serial"
    workers: int | None = None
    scheduler: Any = None

    def __post_init__(self) -> None:
        if self.kind not in EXECUTOR_KINDS:
            allowed = ", ".join(repr(k) for k in EXECUTOR_KINDS)
            raise ValueError(f"kind must be one of {allowed}; got {self.kind!r}")
        if self.workers is not None:
            if isinstance(self.workers, bool) or not isinstance(self.workers, int):
                raise ValueError(f"workers must be an integer >= 1 or None; got {self.workers!r}")
            if self.workers < 1:
                raise ValueError(f"workers must be an integer >= 1 or None; got {self.workers!r}")
            if self.kind == "serial" and self.workers != 1:
                raise ValueError(
                    f"workers={self.workers} requires kind='process' or kind='dask'; "
                    "kind='serial' allows only workers=None or 1"
                )
        if self.scheduler is not None:
            if self.kind != "dask":
                raise ValueError(
                    f"scheduler is only valid with kind='dask'; got kind={self.kind!r} "
                    f"with scheduler={_short_repr(self.scheduler)}"
                )
            if isinstance(self.scheduler, str):
                if not self.scheduler.strip():
                    raise ValueError("scheduler must be a non-empty address such as 'tcp://127.0.0.1:8786'")
            elif not _is_dask_client(self.scheduler):
                raise ValueError(
                    "scheduler must be an address string (e.g. 'tcp://127.0.0.1:8786') or a "
                    f"distributed.Client; got {type(self.scheduler).__name__}"
                )
            if self.workers is not None:
                raise ValueError(
                    "workers cannot be combined with scheduler: the size of an existing Dask "
                    "cluster is set where the cluster is started"
                )

    @classmethod
    def from_cli(cls, workers: int | None = None, scheduler: str | None = None) -> ExecutorSpec:
        """Map command-line options to a spec.

        Parameters
        ----------
        workers : int or None
            Value of ``--workers``. ``None`` or ``1`` -> serial, ``N > 1`` ->
            process pool with ``N`` workers.
        scheduler : str or None
            Value of ``--scheduler``; an address selects Dask.

        Returns
        -------
        ExecutorSpec

        Raises
        ------
        ValueError
            If ``workers < 1`` or both options are given.
        """
        if scheduler is not None:
            if workers is not None:
                raise ValueError("--workers and --scheduler are mutually exclusive")
            return cls(kind="dask", scheduler=scheduler)
        if workers is None:
            return cls(kind="serial")
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ValueError(f"--workers must be an integer >= 1; got {workers!r}")
        if workers == 1:
            return cls(kind="serial", workers=1)
        return cls(kind="process", workers=workers)

    def map(
        self,
        fn: Callable[[T], R],
        items: Iterable[T],
        *,
        progress: bool | Progress | None = None,
        description: str = "",
        label: Callable[[T], str] | None = None,
    ) -> list[R]:
        """Shortcut for ``map_tasks(fn, items, executor=self, ...)``."""
        return map_tasks(fn, items, executor=self, progress=progress, description=description, label=label)


# --------------------------------------------------------------------------- map_tasks
def map_tasks(
    fn: Callable[[T], R],
    items: Iterable[T],
    *,
    executor: str | ExecutorSpec | Any = "serial",
    workers: int | None = None,
    scheduler: Any = None,
    progress: bool | Progress | None = None,
    description: str = "",
    label: Callable[[T], str] | None = None,
    blas_threads: int | None = 1,
) -> list[R]:
    """Apply ``fn`` to every item, possibly in parallel; return results in item order.

    Parameters
    ----------
    fn : callable
        Function of one argument. For ``"process"`` and ``"dask"`` it must be
        picklable, i.e. a top-level function of an importable module (not a
        lambda, closure or function defined interactively).
    items : iterable
        Task arguments; materialised into a list first. For the parallel
        paths they must be picklable.
    executor : {"serial", "process", "dask"}, ExecutorSpec or executor object
        Back end, see the module docstring. An object with ``submit`` returning
        :class:`concurrent.futures.Future` (e.g. a ``ThreadPoolExecutor``) or a
        ``distributed.Client`` is used as is and not shut down.
    workers : int or None
        Worker processes for ``"process"`` (default ``os.cpu_count()``,
        capped at ``len(items)``); local worker count when ``"dask"`` has to
        start its own cluster.
    scheduler : str or distributed.Client or None
        ``"dask"`` only: scheduler address (a client is created and closed
        here) or an existing client (left open). ``None``: the current default
        client if there is one, else a temporary ``LocalCluster``.
    progress : bool, Progress or None
        ``True`` for a :class:`~gbrom.execution.progress.Progress` on ``sys.stderr``
        (closed at the end), ``False``/``None`` for none, or a reporter owned by
        the caller (updated, not closed).
    description : str
        Label of the progress line.
    label : callable, optional
        ``label(item) -> str`` appended to the progress line when the item
        finishes (e.g. ``"100 krpm, Λ=25"``).
    blas_threads : int or None
        Thread count for BLAS/OpenMP in ``"process"`` workers (default 1, so
        that ``N`` workers on ``N`` cores do not oversubscribe). ``None`` leaves
        the environment alone.

    Returns
    -------
    list
        ``[fn(item) for item in items]``, in the order of ``items``.

    Raises
    ------
    TaskError
        If a task raises; names the item, chains the original exception.
    ValueError
        For an invalid executor kind / workers / scheduler combination.
    TypeError
        If ``fn`` cannot be pickled for the process path.
    ImportError
        If ``executor="dask"`` and ``distributed`` is not installed.

    Notes
    -----
    ``"process"`` workers are started with ``spawn`` and re-import the main
    script as ``__mp_main__``: scripts must guard their entry point with
    ``if __name__ == "__main__":``. BLAS thread variables
    (:data:`BLAS_THREAD_ENV_VARS`) are set in the environment the workers are
    started with and again in the pool initializer (plus ``threadpoolctl`` if
    installed); the caller's environment is restored afterwards. Dask workers
    started by a ``distributed`` nanny already default to one BLAS thread.
    Results and progress are collected in completion order; the returned
    list is in item order.
    """
    item_list = list(items)
    spec, pool = _resolve_executor(executor, workers, scheduler)
    reporter, owned = _resolve_progress(progress, len(item_list), description)
    try:
        if not item_list:
            return []

        def report(index: int) -> None:
            reporter.update(1, label(item_list[index]) if label is not None else "")

        if pool is not None:
            if _is_dask_client(pool):
                return _map_dask_client(fn, item_list, pool, report)
            return _map_futures_executor(fn, item_list, pool, report)
        if spec.kind == "serial":
            return _map_serial(fn, item_list, report)
        if spec.kind == "process":
            return _map_process(fn, item_list, spec.workers, blas_threads, report)
        return _map_dask(fn, item_list, spec, report)
    finally:
        if owned:
            reporter.close()


def _resolve_executor(executor: Any, workers: int | None, scheduler: Any) -> tuple[ExecutorSpec, Any]:
    """Return (spec, executor object or None)."""
    if isinstance(executor, ExecutorSpec):
        if workers is not None or scheduler is not None:
            raise ValueError("pass workers/scheduler inside the ExecutorSpec, not alongside it")
        return executor, None
    if isinstance(executor, str):
        return ExecutorSpec(kind=executor, workers=workers, scheduler=scheduler), None
    if _is_dask_client(executor) or isinstance(executor, cf.Executor) or callable(getattr(executor, "submit", None)):
        if workers is not None or scheduler is not None:
            raise ValueError("workers/scheduler cannot be combined with an executor object")
        return ExecutorSpec(kind="serial"), executor
    allowed = ", ".join(repr(k) for k in EXECUTOR_KINDS)
    raise ValueError(
        f"executor must be one of {allowed}, an ExecutorSpec, a concurrent.futures.Executor or a "
        f"distributed.Client; got {_short_repr(executor)}"
    )


def _resolve_progress(progress: bool | Progress | None, total: int, description: str) -> tuple[Progress, bool]:
    """Return (reporter, owned_by_map_tasks)."""
    if isinstance(progress, Progress):
        return progress, False
    if progress is None or progress is False:
        return NullProgress(total, description), True
    if progress is True:
        return Progress(total, description), True
    raise ValueError(f"progress must be True, False, None or a Progress instance; got {progress!r}")


# --------------------------------------------------------------------------- serial
def _map_serial(fn: Callable[[T], R], items: Sequence[T], report: Callable[[int], None]) -> list[R]:
    results: list[R] = []
    for index, item in enumerate(items):
        try:
            value = fn(item)
        except Exception as exc:
            raise TaskError.from_exception(index, item, exc) from exc
        results.append(value)
        report(index)
    return results


# --------------------------------------------------------------------------- futures
def _collect_futures(
    futures: dict[cf.Future[Any], int], items: Sequence[Any], report: Callable[[int], None]
) -> list[Any]:
    """Gather concurrent.futures futures as they complete; raise TaskError on the first failure."""
    results: list[Any] = [None] * len(items)
    for future in cf.as_completed(futures):
        index = futures[future]
        try:
            value = future.result()
        except Exception as exc:
            raise TaskError.from_exception(index, items[index], exc) from exc
        results[index] = value
        report(index)
    return results


def _map_futures_executor(
    fn: Callable[[T], R], items: Sequence[T], pool: Any, report: Callable[[int], None]
) -> list[R]:
    """Caller-owned executor: submit, gather, cancel leftovers on error, never shut down."""
    futures: dict[cf.Future[Any], int] = {}
    try:
        for index, item in enumerate(items):
            futures[pool.submit(fn, item)] = index
        return _collect_futures(futures, items, report)
    except BaseException:
        for future in futures:
            future.cancel()
        raise


def _check_picklable(fn: Callable[..., Any]) -> None:
    module = getattr(fn, "__module__", None)
    if module == "__main__" and not hasattr(sys.modules.get("__main__"), "__file__"):
        raise TypeError(
            f"fn={_short_repr(fn)} is defined in an interactive __main__, which spawned worker "
            "processes cannot import; move it to a module"
        )
    try:
        pickle.dumps(fn)
    except Exception as exc:
        raise TypeError(
            f"fn={_short_repr(fn)} cannot be pickled for executor='process' ({type(exc).__name__}: "
            f"{exc}); use a top-level function of an importable module (no lambda or closure)"
        ) from exc


@contextlib.contextmanager
def _blas_env(blas_threads: int | None) -> Iterator[None]:
    """Temporarily set the BLAS thread variables in ``os.environ``.

    Spawned workers inherit the parent's environment at the moment they are
    started, and ``ProcessPoolExecutor`` (3.9+, non-fork contexts) starts them
    inside ``submit``. Setting the variables around pool creation and submission
    therefore makes them visible in the child *before* its interpreter imports
    anything (in particular before ``__main__`` or ``gbrom`` import numpy).
    """
    if blas_threads is None:
        yield
        return
    value = str(blas_threads)
    saved = {name: os.environ.get(name) for name in BLAS_THREAD_ENV_VARS}
    try:
        for name in BLAS_THREAD_ENV_VARS:
            os.environ[name] = value
        yield
    finally:
        for name, old in saved.items():
            if old is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = old


def _init_worker(blas_threads: int | None) -> None:
    """Process-pool initializer: limit BLAS/OpenMP threads in this worker.

    Repeats the environment settings (for workers started outside
    :func:`_blas_env`) and, if ``threadpoolctl`` is installed, also limits thread
    pools of BLAS libraries that were already loaded (e.g. because the parent's
    ``__main__`` imports numpy and was re-imported by ``spawn``).
    """
    if blas_threads is None:
        return
    for name in BLAS_THREAD_ENV_VARS:
        os.environ[name] = str(blas_threads)
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return
    threadpool_limits(limits=blas_threads)


def _map_process(
    fn: Callable[[T], R],
    items: Sequence[T],
    workers: int | None,
    blas_threads: int | None,
    report: Callable[[int], None],
) -> list[R]:
    _check_picklable(fn)
    if blas_threads is not None and (
        isinstance(blas_threads, bool) or not isinstance(blas_threads, int) or blas_threads < 1
    ):
        raise ValueError(f"blas_threads must be an integer >= 1 or None; got {blas_threads!r}")
    max_workers = min(workers or os.cpu_count() or 1, len(items))
    pool = cf.ProcessPoolExecutor(
        max_workers=max_workers,
        mp_context=multiprocessing.get_context(_START_METHOD),
        initializer=_init_worker,
        initargs=(blas_threads,),
    )
    futures: dict[cf.Future[Any], int] = {}
    clean = False
    try:
        with _blas_env(blas_threads):
            for index, item in enumerate(items):
                futures[pool.submit(fn, item)] = index
        results = _collect_futures(futures, items, report)
        clean = True
        return results
    except Exception:
        # Task failure or broken pool: drop queued work, let running tasks finish.
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    except BaseException:
        # KeyboardInterrupt & co.: do not block on running simulations.
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    finally:
        if clean:
            pool.shutdown(wait=True)


# --------------------------------------------------------------------------- dask
def _import_distributed() -> Any:
    try:
        import distributed
    except ImportError as exc:
        raise ImportError(_DASK_MISSING) from exc
    return distributed


def _is_dask_client(obj: Any) -> bool:
    """True for a ``distributed.Client`` (or subclass), without importing dask."""
    return any(cls.__name__ == "Client" and cls.__module__.split(".")[0] == "distributed" for cls in type(obj).__mro__)


def _map_dask(fn: Callable[[T], R], items: Sequence[T], spec: ExecutorSpec, report: Callable[[int], None]) -> list[R]:
    distributed = _import_distributed()
    if spec.scheduler is not None and not isinstance(spec.scheduler, str):
        return _map_dask_client(fn, items, spec.scheduler, report)  # caller's client: leave it open
    with contextlib.ExitStack() as stack:
        if isinstance(spec.scheduler, str):
            client = stack.enter_context(distributed.Client(spec.scheduler, set_as_default=False))
        else:
            try:
                client = distributed.get_client()
            except ValueError:  # no default client: start a temporary local cluster
                n_workers = min(spec.workers or os.cpu_count() or 1, len(items))
                cluster = stack.enter_context(
                    distributed.LocalCluster(
                        n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=":0"
                    )
                )
                client = stack.enter_context(distributed.Client(cluster, set_as_default=False))
        results = _map_dask_client(fn, items, client, report)
    return results


def _map_dask_client(fn: Callable[[T], R], items: Sequence[T], client: Any, report: Callable[[int], None]) -> list[R]:
    distributed = _import_distributed()
    # pure=False: one task per item even if items repeat (and a unique key each).
    futures = client.map(fn, list(items), pure=False)
    index_of = {future.key: index for index, future in enumerate(futures)}
    results: list[Any] = [None] * len(items)
    try:
        for future in distributed.as_completed(futures, loop=client.loop):
            index = index_of[future.key]
            try:
                value = future.result()
            except Exception as exc:
                raise TaskError.from_exception(index, items[index], exc) from exc
            results[index] = value
            report(index)
    except BaseException:
        client.cancel(futures)
        raise
    finally:
        for future in futures:
            future.release()
    return results
