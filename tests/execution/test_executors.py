"""Tests for gbrom.execution.executors (map_tasks, ExecutorSpec, TaskError) and gbrom.execution.progress."""

from __future__ import annotations

import io
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

import pytest

from gbrom.execution.executors import BLAS_THREAD_ENV_VARS, EXECUTOR_KINDS, ExecutorSpec, TaskError, map_tasks
from gbrom.execution.progress import NullProgress, Progress, format_duration, progress_from_flag

try:  # tests/ as a package or as a plain directory on sys.path (pytest "prepend" mode)
    from . import _executor_tasks as tasks
except ImportError:
    import _executor_tasks as tasks

ITEMS = list(range(7))
EXPECTED = [(x, x * x) for x in ITEMS]


class FakeClock:
    """Deterministic clock for Progress (no real timing in assertions)."""

    def __init__(self, t: float = 0.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


class TTYStringIO(io.StringIO):
    def isatty(self) -> bool:
        return True


# --------------------------------------------------------------------------- dask fixtures
@pytest.fixture(scope="module")
def dask_cluster():
    """In-process cluster with one single-threaded worker (for passed-in clients)."""
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0")
    yield cluster
    cluster.close()


@pytest.fixture(scope="module")
def dask_tcp_cluster():
    """In-process cluster reachable by a ``tcp://`` address; two workers so completion order shuffles."""
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=False,
        protocol="tcp://",
        host="127.0.0.1",
        dashboard_address=":0",
    )
    yield cluster
    cluster.close()


@pytest.fixture
def dask_client(dask_cluster):
    distributed = pytest.importorskip("distributed")
    client = distributed.Client(dask_cluster, set_as_default=False)
    yield client
    client.close()


# --------------------------------------------------------------------------- order
def test_serial_preserves_order():
    assert map_tasks(tasks.shuffled_square, ITEMS) == EXPECTED
    assert map_tasks(tasks.shuffled_square, iter(ITEMS), executor="serial") == EXPECTED


def test_process_preserves_order_and_uses_other_processes():
    results = map_tasks(tasks.shuffled_square, ITEMS, executor="process", workers=2)
    assert results == EXPECTED
    pids = map_tasks(tasks.pid_of_worker, range(4), executor="process", workers=2)
    assert os.getpid() not in pids


def test_process_limits_blas_threads_in_workers(monkeypatch):
    for name in BLAS_THREAD_ENV_VARS:
        monkeypatch.setenv(name, "4")
    seen = map_tasks(tasks.blas_env, range(2), executor="process", workers=2)
    assert seen == [dict.fromkeys(tasks.BLAS_VARS, "1")] * 2
    # the parent's environment is restored
    assert all(os.environ[name] == "4" for name in BLAS_THREAD_ENV_VARS)
    # blas_threads=None leaves the inherited environment alone
    seen = map_tasks(tasks.blas_env, range(1), executor="process", workers=1, blas_threads=None)
    assert seen == [dict.fromkeys(tasks.BLAS_VARS, "4")]


def test_dask_passed_client_preserves_order_and_stays_open(dask_client):
    results = map_tasks(tasks.shuffled_square, ITEMS, executor="dask", scheduler=dask_client)
    assert results == EXPECTED
    assert dask_client.status == "running"
    # a Client passed directly as the executor object works too
    assert map_tasks(tasks.shuffled_square, ITEMS, executor=dask_client) == EXPECTED
    assert dask_client.status == "running"
    # repeated items still give one result each
    assert map_tasks(tasks.shuffled_square, [2, 2, 1], executor=dask_client) == [(2, 4), (2, 4), (1, 1)]


def test_dask_scheduler_address_preserves_order(dask_tcp_cluster):
    address = dask_tcp_cluster.scheduler_address
    assert address.startswith("tcp://")
    assert map_tasks(tasks.shuffled_square, ITEMS, executor="dask", scheduler=address) == EXPECTED
    spec = ExecutorSpec.from_cli(workers=None, scheduler=address)
    assert spec.map(tasks.shuffled_square, ITEMS) == EXPECTED


def test_dask_without_scheduler_uses_default_client(dask_cluster):
    distributed = pytest.importorskip("distributed")
    with distributed.Client(dask_cluster):  # becomes the default client
        pids = map_tasks(tasks.pid_of_worker, range(3), executor="dask")
    assert pids == [os.getpid()] * 3  # ran on the in-process cluster


def test_dask_without_scheduler_starts_local_cluster():
    distributed = pytest.importorskip("distributed")
    with pytest.raises(ValueError):
        distributed.get_client()  # precondition: no default client
    results = map_tasks(tasks.pid_of_worker, range(3), executor="dask", workers=1)
    assert len(set(results)) == 1 and os.getpid() not in results  # one separate worker process


def test_caller_executor_object_is_used_and_not_shut_down():
    with ThreadPoolExecutor(max_workers=3) as pool:
        assert map_tasks(tasks.shuffled_square, ITEMS, executor=pool) == EXPECTED
        assert pool.submit(tasks.fail_on_three, 2).result() == 4  # still usable


@pytest.mark.parametrize("kind", ["serial", "process"])
def test_empty_items(kind):
    assert map_tasks(tasks.shuffled_square, [], executor=kind) == []


# --------------------------------------------------------------------------- TaskError
def _check_task_error(excinfo: pytest.ExceptionInfo[TaskError]) -> None:
    err = excinfo.value
    message = str(err)
    assert "item 3" in message
    assert "task 3" in message
    assert "ValueError: cannot simulate point 3" in message
    assert isinstance(err.__cause__, ValueError)
    assert err.index == 3
    assert err.item == 3


@pytest.mark.parametrize("kind", ["serial", "process"])
def test_task_error_names_failing_item(kind):
    with pytest.raises(TaskError) as excinfo:
        map_tasks(tasks.fail_on_three, range(6), executor=kind, workers=2 if kind == "process" else None)
    _check_task_error(excinfo)


def test_task_error_dask_client(dask_client):
    with pytest.raises(TaskError) as excinfo:
        map_tasks(tasks.fail_on_three, range(6), executor="dask", scheduler=dask_client)
    _check_task_error(excinfo)
    assert dask_client.status == "running"


def test_task_error_dask_address(dask_tcp_cluster):
    address = dask_tcp_cluster.scheduler_address
    with pytest.raises(TaskError) as excinfo:
        map_tasks(tasks.fail_on_three, range(6), executor="dask", scheduler=address)
    _check_task_error(excinfo)


def test_task_error_caller_executor():
    with ThreadPoolExecutor(max_workers=2) as pool, pytest.raises(TaskError) as excinfo:
        map_tasks(tasks.fail_on_three, range(6), executor=pool)
    _check_task_error(excinfo)


def test_task_error_repr_of_dict_item_and_truncation():
    point = {"speed_krpm": 100, "Lambda": 25, "fail": True}
    with pytest.raises(TaskError, match=r"bearing solver diverged") as excinfo:
        map_tasks(tasks.fail_on_flag, [{"speed_krpm": 90}, point])
    assert repr(point) in str(excinfo.value)
    assert excinfo.value.index == 1

    big = {"speed_krpm": 1, "fail": True, "pad": "x" * 5000}
    with pytest.raises(TaskError) as excinfo:
        map_tasks(tasks.fail_on_flag, [big])
    assert "..." in str(excinfo.value)
    assert len(str(excinfo.value)) < 400


def test_task_error_pickles():
    import pickle

    err = TaskError("task 1 failed for item 7: ValueError: x", 1, 7)
    back = pickle.loads(pickle.dumps(err))
    assert (str(back), back.index, back.item) == (str(err), 1, 7)


def test_process_rejects_unpicklable_fn():
    with pytest.raises(TypeError, match="cannot be pickled"):
        map_tasks(lambda x: x, [1, 2], executor="process", workers=2)


# --------------------------------------------------------------------------- ExecutorSpec
@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"kind": "thread"}, r"kind must be one of 'serial', 'process', 'dask'; got 'thread'"),
        ({"kind": "process", "workers": 0}, r"workers must be an integer >= 1"),
        ({"kind": "process", "workers": -2}, r"workers must be an integer >= 1"),
        ({"kind": "process", "workers": 2.0}, r"workers must be an integer >= 1"),
        ({"kind": "process", "workers": True}, r"workers must be an integer >= 1"),
        ({"kind": "serial", "workers": 4}, r"workers=4 requires kind='process' or kind='dask'"),
        (
            {"kind": "process", "scheduler": "tcp://127.0.0.1:8786"},
            r"scheduler is only valid with kind='dask'",
        ),
        (
            {"kind": "serial", "scheduler": "tcp://127.0.0.1:8786"},
            r"scheduler is only valid with kind='dask'",
        ),
        ({"kind": "dask", "scheduler": "  "}, r"scheduler must be a non-empty address"),
        ({"kind": "dask", "scheduler": 8786}, r"scheduler must be an address string"),
        (
            {"kind": "dask", "scheduler": "tcp://h:1", "workers": 2},
            r"workers cannot be combined with scheduler",
        ),
    ],
)
def test_executor_spec_validation(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        ExecutorSpec(**kwargs)


def test_executor_spec_valid():
    assert EXECUTOR_KINDS == ("serial", "process", "dask")
    assert ExecutorSpec() == ExecutorSpec(kind="serial", workers=None, scheduler=None)
    assert ExecutorSpec(kind="process", workers=3).workers == 3
    assert ExecutorSpec(kind="dask", scheduler="tcp://127.0.0.1:8786").scheduler == "tcp://127.0.0.1:8786"
    assert ExecutorSpec(kind="dask", workers=2).workers == 2


@pytest.mark.parametrize(
    ("workers", "scheduler", "expected"),
    [
        (None, None, ExecutorSpec(kind="serial")),
        (1, None, ExecutorSpec(kind="serial", workers=1)),
        (2, None, ExecutorSpec(kind="process", workers=2)),
        (8, None, ExecutorSpec(kind="process", workers=8)),
        (None, "tcp://127.0.0.1:8786", ExecutorSpec(kind="dask", scheduler="tcp://127.0.0.1:8786")),
    ],
)
def test_from_cli_mapping(workers, scheduler, expected):
    assert ExecutorSpec.from_cli(workers, scheduler) == expected


@pytest.mark.parametrize(
    ("workers", "scheduler", "pattern"),
    [
        (0, None, r"--workers must be an integer >= 1"),
        (-1, None, r"--workers must be an integer >= 1"),
        (2, "tcp://127.0.0.1:8786", r"mutually exclusive"),
    ],
)
def test_from_cli_errors(workers, scheduler, pattern):
    with pytest.raises(ValueError, match=pattern):
        ExecutorSpec.from_cli(workers, scheduler)


def test_map_tasks_argument_errors():
    with pytest.raises(ValueError, match=r"kind must be one of 'serial', 'process', 'dask'"):
        map_tasks(tasks.fail_on_three, [1], executor="threads")
    with pytest.raises(ValueError, match=r"executor must be one of"):
        map_tasks(tasks.fail_on_three, [1], executor=42)
    with pytest.raises(ValueError, match=r"scheduler is only valid with kind='dask'"):
        map_tasks(tasks.fail_on_three, [1], executor="process", scheduler="tcp://127.0.0.1:1")
    with pytest.raises(ValueError, match=r"inside the ExecutorSpec"):
        map_tasks(tasks.fail_on_three, [1], executor=ExecutorSpec(), workers=2)
    with pytest.raises(ValueError, match=r"progress must be"):
        map_tasks(tasks.fail_on_three, [1], progress="yes")


def test_spec_runs_serial_via_map_tasks():
    assert map_tasks(tasks.fail_on_three, [1, 2], executor=ExecutorSpec.from_cli(None, None)) == [1, 4]


# --------------------------------------------------------------------------- dask optional dependency
def test_dask_missing_gives_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # makes `import distributed` fail
    with pytest.raises(ImportError, match=r"Dask is not installed: pip install 'gbrom\[dask\]'"):
        map_tasks(tasks.fail_on_three, [1], executor="dask", scheduler="tcp://127.0.0.1:8786")


def test_module_import_does_not_import_dask():
    code = (
        "import sys, gbrom.execution.executors, gbrom.execution.progress; "
        "bad = [m for m in ('dask', 'distributed') if m in sys.modules]; "
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


# --------------------------------------------------------------------------- Progress
def test_progress_plain_lines_reach_total():
    out = io.StringIO()
    with Progress(5, "snapshots", stream=out, min_interval=0.0, clock=FakeClock()) as p:
        for k in range(5):
            p.update(message=f"point {k}")
    lines = out.getvalue().splitlines()
    assert out.getvalue().endswith("\n")
    assert len(lines) == 5
    assert [line.split("]")[0] + "]" for line in lines] == [f"[{k}/5]" for k in range(1, 6)]
    assert "100%" in lines[-1]
    assert lines[-1].endswith("point 4")
    assert p.count == p.total == 5


def test_progress_line_format():
    clock = FakeClock()
    out = io.StringIO()
    p = Progress(9, "snapshots", stream=out, min_interval=0.0, clock=clock)
    clock.t = 12.3
    p.update(3, "100 krpm, Λ=25")
    assert out.getvalue() == "[3/9] snapshots  33% | elapsed 12.3 s | eta 24.6 s | 100 krpm, Λ=25\n"
    p = Progress(12, "sweep", stream=io.StringIO(), clock=FakeClock())
    p.count = 3
    assert p.format_line().startswith("[ 3/12] sweep  25% | elapsed 0.0 s")
    p.count = 0
    assert "eta ?" in p.format_line()


def test_progress_throttles_but_always_writes_first_and_last():
    clock = FakeClock()
    out = io.StringIO()
    with Progress(10, "x", stream=out, min_interval=1000.0, clock=clock) as p:
        for _ in range(10):
            clock.t += 1.0
            p.update()
    lines = out.getvalue().splitlines()
    assert [line.split("]")[0] for line in lines] == ["[ 1/10", "[10/10"]


def test_progress_close_writes_final_state_for_unknown_total():
    clock = FakeClock()
    out = io.StringIO()
    with Progress(None, "points", stream=out, min_interval=1000.0, clock=clock) as p:
        p.update()
        p.update()
        p.update()
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("[1] points | elapsed")
    assert lines[-1].startswith("[3] points | elapsed")
    assert "%" not in lines[-1] and "eta" not in lines[-1]


def test_progress_tty_redraws_single_line():
    out = TTYStringIO()
    with Progress(3, "snapshots", stream=out, min_interval=0.0, clock=FakeClock()) as p:
        for _ in range(3):
            p.update()
    text = out.getvalue()
    assert text.count("\r") == 3
    assert text.count("\n") == 1 and text.endswith("\n")
    assert text.rstrip("\n").rsplit("\r", 1)[-1].startswith("[3/3] snapshots 100%")


def test_null_progress_and_flag():
    out = io.StringIO()
    p = Progress(3, "x", stream=out, enabled=False)
    with p:
        p.update(3)
    assert out.getvalue() == "" and p.count == 3
    q = progress_from_flag(False, 4, "snapshots")
    assert isinstance(q, NullProgress)
    assert (q.total, q.description) == (4, "snapshots")
    r = progress_from_flag(True, 4, "snapshots")
    assert type(r) is Progress and r.enabled and r.stream is sys.stderr


def test_format_duration():
    assert format_duration(12.34) == "12.3 s"
    assert format_duration(-1.0) == "0.0 s"
    assert format_duration(245) == "4 min 05 s"
    assert format_duration(2 * 3600 + 3 * 60 + 10) == "2 h 03 min"


@pytest.mark.parametrize("kind", ["serial", "process"])
def test_map_tasks_updates_caller_progress(kind):
    out = io.StringIO()
    progress = Progress(len(ITEMS), "snapshots", stream=out, min_interval=0.0)
    results = map_tasks(
        tasks.shuffled_square,
        ITEMS,
        executor=kind,
        workers=2 if kind == "process" else None,
        progress=progress,
        label=lambda x: f"{100 + x} krpm",
    )
    assert results == EXPECTED
    assert progress.count == len(ITEMS)
    lines = out.getvalue().splitlines()
    assert len(lines) == len(ITEMS)
    assert lines[-1].startswith(f"[{len(ITEMS)}/{len(ITEMS)}] snapshots 100%")
    assert {line.rsplit("| ", 1)[-1] for line in lines} == {f"{100 + x} krpm" for x in ITEMS}


def test_map_tasks_progress_true_writes_to_stderr(capsys):
    assert map_tasks(tasks.fail_on_three, [1, 2], progress=True, description="sweep") == [1, 4]
    err = capsys.readouterr().err
    assert "[2/2] sweep 100%" in err
    assert map_tasks(tasks.fail_on_three, [1, 2], progress=False) == [1, 4]
    assert capsys.readouterr().err == ""
