"""Evaluation backends: serial == loky == Dask bitwise, lost workers, chunking rule, bad input."""

from __future__ import annotations

import itertools
import logging
import math
import os
import signal
import sys

import numpy as np
import pytest

from pedopt import cli, parallel
from pedopt.optimise import evaluate
from pedopt.optimise.driver import start_run
from pedopt.optimise.evaluate import Evaluator, chunk_bounds
from pedopt.optimise.settings import load_settings
from pedopt.study import load_study


@pytest.fixture(scope="module")
def quick():
    return load_settings("quick")


@pytest.fixture(scope="module")
def study():
    return load_study("leg")  # three configurations


@pytest.fixture(scope="module")
def options(study):
    return {n: study.sim_options(n, output_interval=2e-4) for n in study.configurations}


@pytest.fixture(scope="module")
def X(study):
    sp = study.space
    rng = np.random.default_rng(11)
    # Table 4, the box centre and random designs (some of which diverge or stop early)
    rand = sp.lower + rng.random((10, sp.n_var)) * (sp.upper - sp.lower)
    return np.vstack([sp.table4(), sp.midpoint(), rand])


@pytest.fixture(scope="module")
def reference(study, quick, options, X):
    """The serial result: one in-process batch per configuration."""
    return Evaluator(study, quick.objectives, options).evaluate(X)


@pytest.fixture(scope="module")
def cluster():
    """Two single-threaded worker processes on loopback, shared by the Dask tests."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2,
        processes=True,
        threads_per_worker=1,
        dashboard_address=None,
        host="127.0.0.1",
        scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},  # HTTP routes on loopback
        silence_logs=logging.ERROR,
    ) as c:
        yield c


def assert_identical(result, reference):
    F, metrics = result
    F_ref, m_ref = reference
    np.testing.assert_array_equal(F, F_ref)
    assert list(metrics.columns) == list(m_ref.columns)
    np.testing.assert_array_equal(metrics.to_numpy(), m_ref.to_numpy())


def run(study, quick, options, X, **kw):
    with Evaluator(study, quick.objectives, options, **kw) as ev:
        out = ev.evaluate(X)
        summary = ev.parallel_summary()
    return out, summary


# ------------------------------------------------------------------ bitwise identity
# The chunkings below avoid one-design chunks: see test_single_design_chunks_are_identical.
@pytest.mark.parametrize("chunk_size", [2, 5, 12])
def test_serial_chunkings_are_bitwise_identical(study, quick, options, X, reference, chunk_size):
    out, summary = run(study, quick, options, X, chunk_size=chunk_size)
    assert_identical(out, reference)
    call = summary["calls"][0]
    assert call["tasks"] == len(study.configurations) * math.ceil(len(X) / chunk_size)
    assert call["chunk_max"] == min(chunk_size, len(X))


def test_single_design_chunks_are_identical(study, quick, options, X, reference):
    out, _ = run(study, quick, options, X, chunk_size=1)
    assert_identical(out, reference)


@pytest.mark.parametrize("chunk_size", [None, 3])
def test_loky_is_bitwise_identical(study, quick, options, X, reference, chunk_size):
    out, summary = run(study, quick, options, X, jobs=2, chunk_size=chunk_size)
    assert_identical(out, reference)
    assert summary["backend"] == "loky" and summary["workers"] == 2
    assert summary["task_overhead_s"] > 0
    assert 0 <= summary["calls"][0]["overhead_fraction"] < 1


@pytest.mark.parametrize("chunk_size", [None, 2, 7])
def test_dask_cluster_is_bitwise_identical(
    study, quick, options, X, reference, cluster, chunk_size
):
    out, summary = run(
        study, quick, options, X, scheduler=cluster.scheduler_address, chunk_size=chunk_size
    )
    assert_identical(out, reference)
    assert summary["backend"] == "dask" and summary["workers"] == 2
    assert summary["address"] == cluster.scheduler_address
    assert summary["task_overhead_s"] > 0


def test_local_scheduler_starts_and_stops_its_cluster(study, quick, options, X, reference):
    pytest.importorskip("distributed")
    ev = Evaluator(study, quick.objectives, options, scheduler="local:2")
    try:
        assert_identical(ev.evaluate(X[:6]), (reference[0][:6], reference[1].iloc[:6]))
        # the cache serves the first six; the adaptive rule sizes the rest from measured times
        assert_identical(ev.evaluate(X), reference)
        backend = ev.backend
        assert backend.cluster is not None and backend.slots() == 2
        assert len(ev.dispatch) == 2 and ev.dispatch[1]["designs"] == len(X) - 6
        assert ev.parallel_summary()["per_design_s"] > 0
    finally:
        ev.close()
    assert backend.cluster.status.name == "closed"


def test_unreachable_scheduler_is_named(study, quick, options):
    dask = pytest.importorskip("dask")
    ev = Evaluator(study, quick.objectives, options, scheduler="tcp://127.0.0.1:9")
    with dask.config.set({"distributed.comm.timeouts.connect": "0.5s"}):
        with pytest.raises(ConnectionError, match="cannot reach the Dask scheduler at tcp://"):
            ev.evaluate(study.space.table4())


# ------------------------------------------------------------------ lost workers
def _killing_simulate_chunk(marker: str):
    """simulate_chunk that SIGKILLs its worker process the first time any task runs."""
    real = evaluate.simulate_chunk
    parent = os.getpid()

    # nested: cloudpickle ships it by value, so the workers need not import this test file
    def simulate_chunk(*args):
        if os.getpid() != parent:
            try:
                os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
            except FileExistsError:
                pass
            else:
                os.kill(os.getpid(), signal.SIGKILL)
        return real(*args)

    return simulate_chunk


def test_dask_reassigns_the_tasks_of_a_dead_worker(
    study, quick, options, X, reference, cluster, tmp_path, monkeypatch
):
    marker = tmp_path / "killed"
    monkeypatch.setattr(evaluate, "simulate_chunk", _killing_simulate_chunk(str(marker)))
    out, summary = run(study, quick, options, X, scheduler=cluster.scheduler_address, chunk_size=3)
    assert marker.exists(), "no worker was killed"
    assert_identical(out, reference)
    assert summary["calls"][0]["tasks"] == 3 * math.ceil(len(X) / 3)
    cluster.wait_for_workers(2, timeout=30)  # the nanny restarts it; leave the cluster whole


def test_loky_reruns_a_call_whose_worker_died(
    study, quick, options, X, reference, tmp_path, monkeypatch
):
    marker = tmp_path / "killed"
    monkeypatch.setattr(evaluate, "simulate_chunk", _killing_simulate_chunk(str(marker)))
    out, summary = run(study, quick, options, X, jobs=2, chunk_size=4)
    assert marker.exists(), "no worker was killed"
    assert_identical(out, reference)
    assert summary["reruns_after_worker_death"] == 1


# ------------------------------------------------------------------ chunking rule
def test_chunk_rule():
    for n, c, w, o, t in itertools.product(
        (1, 2, 7, 16, 40, 120, 1000),  # designs per configuration
        (1, 3),  # configurations
        (1, 2, 5, 64),  # worker slots
        (0.0, 0.5e-3, 3e-3, 20e-3),  # per-task overhead, s
        (0.5e-3, 3e-3, 15e-3),  # per-design time, s
    ):
        case = f"n={n} configurations={c} workers={w} overhead={o} per_design={t}"
        k = parallel.plan_chunks(n, c, w, o, t)
        bounds = chunk_bounds(n, k)
        sizes = [b - a for a, b in bounds]
        # covers every row once, in order
        assert len(bounds) == k and bounds[0][0] == 0 and bounds[-1][1] == n, case
        assert all(bounds[i][1] == bounds[i + 1][0] for i in range(k - 1)), case
        # every worker gets a task when there are enough (configuration, design) pairs
        assert c * k >= min(w, c * n), case
        m_min = parallel.min_chunk(o, t)
        if n // m_min >= math.ceil(w / c):  # the worker floor does not bind
            assert o <= parallel.MAX_OVERHEAD * min(sizes) * t * (1 + 1e-12), case
        # never more than ~4 tasks per worker, unless the worker floor asks for them
        assert k <= math.ceil(parallel.TASKS_PER_WORKER * w / c), case


def test_chunk_rule_examples():
    # 2 loky workers, leg (3 configurations), a generation of 120: 3 chunks of 40
    assert parallel.plan_chunks(120, 3, 2, 3e-3, 5e-3) == 3
    # expensive dispatch: 30 ms / (0.1 * 5 ms) = 60 designs per task at least
    assert parallel.min_chunk(30e-3, 5e-3) == 60
    assert parallel.plan_chunks(120, 1, 8, 30e-3, 5e-3) == 8  # worker floor beats the bound
    assert parallel.plan_chunks(120, 1, 1, 30e-3, 5e-3) == 2
    # a large cluster: at least one task for each of 64 workers
    assert 3 * parallel.plan_chunks(120, 3, 64, 5e-3, 5e-3) >= 64


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_designs": 0}, "n_designs = 0; expected a positive integer"),
        ({"n_workers": 2.0}, "n_workers = 2.0"),
        ({"overhead_s": -1.0}, r"overhead_s = -1.0; expected a finite time >= 0"),
        ({"per_design_s": 0.0}, r"per_design_s = 0.0; expected a finite time > 0"),
        ({"per_design_s": float("nan")}, "per_design_s = nan"),
        ({"max_overhead": 1.5}, r"max_overhead = 1.5; expected a fraction in \(0, 1\)"),
    ],
)
def test_chunk_rule_rejects_bad_input(kwargs, match):
    args = {"n_designs": 10, "n_configurations": 3, "n_workers": 2}
    args |= {"overhead_s": 1e-3, "per_design_s": 1e-3}
    args |= kwargs
    with pytest.raises(ValueError, match=match):
        parallel.plan_chunks(**args)


# ------------------------------------------------------------------ scheduler strings
@pytest.mark.parametrize(
    ("text", "workers", "address"),
    [
        ("local:2", 2, None),
        (" local:16 ", 16, None),
        ("tcp://127.0.0.1:8786", None, "tcp://127.0.0.1:8786"),
        ("tcp://scheduler.cluster:8786/", None, "tcp://scheduler.cluster:8786"),
        ("tcp://[::1]:8786", None, "tcp://[::1]:8786"),
    ],
)
def test_scheduler_strings(text, workers, address):
    spec = parallel.parse_scheduler(text)
    assert (spec.workers, spec.address) == (workers, address)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("local:0", r"'local:0': '0' is not a worker count; expected 'local:N'"),
        ("local:", r"'local:': '' is not a worker count"),
        ("local:-1", "'-1' is not a worker count"),
        ("local:two", "'two' is not a worker count"),
        ("tcp://", r"'tcp://': expected 'tcp://HOST:PORT'"),
        ("tcp://10.0.0.5", "port in 1-65535"),
        ("tcp://10.0.0.5:0", "port in 1-65535"),
        ("tcp://10.0.0.5:99999", "port in 1-65535"),
        ("tcp://10.0.0.5:port", "port in 1-65535"),
        ("tcp://10.0.0.5:8786/x", "nothing after the port"),
        ("garbage", r"scheduler = 'garbage'; expected 'local:N' .* or 'tcp://HOST:PORT'"),
        ("10.0.0.5:8786", "expected 'local:N'"),
        ("", "scheduler = ''; expected"),
    ],
)
def test_bad_scheduler_strings_are_named(text, match):
    with pytest.raises(ValueError, match=match):
        parallel.parse_scheduler(text)


def test_bad_parallel_settings_fail_before_anything_starts(study, quick, options, tmp_path):
    with pytest.raises(ValueError, match="'local:0'"):
        Evaluator(study, quick.objectives, options, scheduler="local:0")
    with pytest.raises(ValueError, match="jobs = 2 with scheduler = 'local:2': give one"):
        Evaluator(study, quick.objectives, options, jobs=2, scheduler="local:2")
    with pytest.raises(ValueError, match="jobs = 0; expected a positive integer"):
        Evaluator(study, quick.objectives, options, jobs=0)
    with pytest.raises(ValueError, match="chunk_size = 0; expected a positive integer or None"):
        Evaluator(study, quick.objectives, options, chunk_size=0)
    out = tmp_path / "run"
    with pytest.raises(ValueError, match="'garbage'"):
        start_run("leg", quick, out_dir=out, scheduler="garbage")
    assert not out.exists()


def test_cli_rejects_a_bad_scheduler(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["optimise", "leg", "--scheduler", "local:0"])
    assert exc.value.code == 2
    assert "argument --scheduler: scheduler = 'local:0'" in capsys.readouterr().err


# ------------------------------------------------------------------ Dask not installed
@pytest.fixture
def no_dask(monkeypatch):
    # a None entry makes `import distributed` raise ImportError, as on an install without it
    monkeypatch.setitem(sys.modules, "distributed", None)


def test_missing_dask_says_how_to_install(no_dask, study, quick, options, tmp_path, capsys):
    with pytest.raises(ImportError, match=r"needs Dask.*pip install 'pedopt\[dask\]'"):
        parallel.import_distributed()
    with pytest.raises(ImportError, match=r"scheduler = 'local:2' needs Dask"):
        Evaluator(study, quick.objectives, options, scheduler="local:2")
    out = tmp_path / "run"
    with pytest.raises(ImportError, match=r"pip install 'pedopt\[dask\]'"):
        start_run("leg", quick, out_dir=out, scheduler="tcp://127.0.0.1:8786")
    assert not out.exists()
    with pytest.raises(SystemExit) as exc:
        cli.main(["optimise", "leg", "--scheduler", "local:2", "--out", str(out)])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--scheduler needs Dask" in err and "pip install 'pedopt[dask]'" in err
    assert not out.exists()
    # local processes need no Dask
    Evaluator(study, quick.objectives, options, jobs=2)


# ------------------------------------------------------------------ unreachable cluster
def test_unreachable_scheduler_fails_fast_in_one_line_and_leaves_nothing(tmp_path, capsys):
    pytest.importorskip("distributed")
    out = tmp_path / "run"
    argv = ["optimise", "leg", "--profile", "quick", "--out", str(out)]
    argv += ["--scheduler", "tcp://127.0.0.1:1", "--connect-timeout", "1.5"]
    for attempt in range(2):  # the same command again meets the same error, not a leftover
        assert cli.main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err == [
            "pedopt: error: cannot reach the Dask scheduler at tcp://127.0.0.1:1 within 1.5 s "
            "(Timed out trying to connect to tcp://127.0.0.1:1 after 1.5 s); expected 'dask "
            "scheduler' running there with the port open (or a longer --connect-timeout)"
        ], attempt
        assert not out.exists()


def test_connect_timeout_defaults_to_ten_seconds_and_is_checked(capsys):
    args = cli.build_parser().parse_args(["optimise", "leg"])
    assert args.connect_timeout == parallel.CONNECT_TIMEOUT_S == 10.0
    for bad in ("0", "-1", "nan", "soon"):
        with pytest.raises(SystemExit) as exc:
            cli.main(["optimise", "leg", "--connect-timeout", bad])
        assert exc.value.code == 2
        assert "argument --connect-timeout" in capsys.readouterr().err
    with pytest.raises(ValueError, match="connect timeout = 0 s; expected a number of seconds"):
        parallel.check_backend(1, "tcp://127.0.0.1:8786", connect_timeout=0.0)
