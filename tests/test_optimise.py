"""Optimiser: determinism, resume after a kill, --jobs invariance, outputs and bad input."""

from __future__ import annotations

import errno
import io
import json
import os
import pickle
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from pymoo.core.population import Population

from pedopt import cli
from pedopt import io as pedopt_io
from pedopt.config import repo_root
from pedopt.errors import RunInterrupted
from pedopt.optimise import driver, progress
from pedopt.optimise.driver import Run, execute, start_run
from pedopt.optimise.evaluate import Evaluator, chunk_bounds
from pedopt.optimise.select import pareto_indices, select
from pedopt.optimise.settings import load_settings, settings_from_dict
from pedopt.study import load_study


class Killed(Exception):
    """Stands in for SIGKILL: raised right after a checkpoint has been written."""


@pytest.fixture(scope="module")
def quick():
    return load_settings("quick")


@pytest.fixture(scope="module")
def reference_run(tmp_path_factory, quick):
    out = tmp_path_factory.mktemp("ref") / "run"
    return execute(start_run("thigh", quick, out_dir=out))


def _front(run_dir: Path) -> pd.DataFrame:
    return pd.read_csv(run_dir / "pareto.csv")


def test_run_writes_every_output(reference_run):
    d = reference_run.run_dir
    for name in [
        "config.toml",
        "manifest.json",
        "pareto.csv",
        "evaluations.csv",
        "history.csv",
        "doe.csv",
        "doe_q2.csv",
        "selected.json",
        "pareto.png",
        "fits.png",
        "convergence.png",
    ]:
        assert (d / name).is_file(), name
    evals = pd.read_csv(d / "evaluations.csv")
    manifest = json.loads((d / "manifest.json").read_text())
    assert len(evals) == manifest["evaluations"]
    assert manifest["seed"] == load_settings("quick").seed
    front = _front(d)
    F = front[["f1", "f2"]].to_numpy()
    # no front member is dominated by any evaluated design
    allF = evals[["f1", "f2"]].to_numpy()
    for f in F:
        dominated = np.all(allF <= f, axis=1) & np.any(allF < f, axis=1)
        assert not dominated.any()
    selected = json.loads((d / "selected.json").read_text())
    assert selected["f1"] in set(front.f1)
    table = selected["characteristics"]["mid_restraint"]
    assert table["angle_rad"][0] == 0.0 and table["angle_rad"][-1] == 0.6
    assert np.all(np.diff(table["moment_Nm"]) > 0)
    hist = pd.read_csv(d / "history.csv")
    assert list(hist.columns[:5]) == [
        "generation",
        "evaluations",
        "best_f1",
        "best_f2",
        "hypervolume",
    ]
    assert np.all(np.diff(hist.best_f1) <= 0)


def test_same_seed_same_front(tmp_path, quick, reference_run):
    again = execute(start_run("thigh", quick, out_dir=tmp_path / "again"))
    pd.testing.assert_frame_equal(_front(again.run_dir), _front(reference_run.run_dir))


@pytest.mark.parametrize("kill_at", ["doe", "nsga2"])
def test_killed_run_resumes_to_the_same_front(tmp_path, quick, reference_run, monkeypatch, kill_at):
    out = tmp_path / "killed"
    original = Run.save_checkpoint
    calls = {"n": 0}

    def dying_checkpoint(self):
        original(self)
        calls["n"] += 1
        # first DOE batch, or the second NSGA-II generation
        if (kill_at == "doe" and calls["n"] == 1) or (
            kill_at == "nsga2" and len(self.history) == 2
        ):
            raise Killed

    monkeypatch.setattr(Run, "save_checkpoint", dying_checkpoint)
    with pytest.raises(Killed):
        execute(start_run("thigh", quick, out_dir=out))
    assert not (out / "pareto.csv").exists()
    monkeypatch.setattr(Run, "save_checkpoint", original)
    resumed = execute(start_run("thigh", quick, resume=out))
    pd.testing.assert_frame_equal(_front(resumed.run_dir), _front(reference_run.run_dir))
    ref_evals = pd.read_csv(reference_run.run_dir / "evaluations.csv")
    pd.testing.assert_frame_equal(pd.read_csv(out / "evaluations.csv"), ref_evals)


def test_jobs_give_identical_results(quick):
    study = load_study("leg")
    rng = np.random.default_rng(3)
    sp = study.space
    X = sp.lower + rng.random((10, sp.n_var)) * (sp.upper - sp.lower)
    opts = {n: study.sim_options(n, output_interval=2e-4) for n in study.configurations}
    F1, m1 = Evaluator(study, quick.objectives, opts, jobs=1).evaluate(X)
    F2, m2 = Evaluator(study, quick.objectives, opts, jobs=2).evaluate(X)
    np.testing.assert_array_equal(F1, F2)
    pd.testing.assert_frame_equal(m1, m2)


def test_evaluator_caches_and_logs_once(quick):
    study = load_study("thigh")
    sp = study.space
    X = np.vstack([sp.midpoint(), sp.table4(), sp.midpoint()])
    ev = Evaluator(
        study,
        quick.objectives,
        {n: study.sim_options(n, output_interval=2e-4) for n in study.configurations},
    )
    F, _ = ev.evaluate(X)
    assert ev.n_evaluated == 2 and len(ev.table()) == 2
    np.testing.assert_array_equal(F[0], F[2])
    F_again, _ = ev.evaluate(X[1:2])
    np.testing.assert_array_equal(F_again[0], F[1])
    assert ev.n_evaluated == 2


def test_chunk_bounds_cover_all_rows():
    for n, k in [(10, 3), (5, 8), (1, 1), (1024, 7)]:
        b = chunk_bounds(n, k)
        assert b[0][0] == 0 and b[-1][1] == n
        assert all(b[i][1] == b[i + 1][0] for i in range(len(b) - 1))


def test_selection_rules():
    F = np.array([[0.01, 1.0], [0.02, 0.3], [0.05, 0.1], [0.2, 0.0]])
    assert pareto_indices(np.vstack([F, [0.3, 0.3], [10.0, 10.0]]), penalty=10.0).tolist() == [
        0,
        1,
        2,
        3,
    ]
    assert select(F, "asf", (0.999, 0.001)) == 0
    assert select(F, "asf", (0.001, 0.999)) == 3
    assert select(F, "knee", (0.5, 0.5)) in (1, 2)


class Stream(io.StringIO):
    def __init__(self, tty: bool) -> None:
        super().__init__()
        self.tty = tty

    def isatty(self) -> bool:
        return self.tty


def _status(gen: int, elapsed: float) -> progress.Status:
    return progress.Status(
        stage="NSGA-II",
        step=f"generation {gen} of at most 150",
        evaluations=320 + 120 * gen,
        best_f1=0.05123,
        best_f2=0.25,
        elapsed_s=elapsed,
        left_s=75.0,
        detail=f"gen {gen} live",
    )


def test_progress_off_a_terminal_is_one_plain_line_per_interval():
    now = [0.0]
    stream = Stream(tty=False)
    shown = progress.Progress("auto", interval_s=10.0, stream=stream, clock=lambda: now[0])
    for gen, t in enumerate([0.0, 4.0, 9.9, 10.0, 15.0, 20.5], start=1):
        now[0] = t
        shown.update(_status(gen, t))
    shown.close()
    lines = stream.getvalue().splitlines()
    # the first at once, then one whenever 10 s have passed since the last
    assert [line.split(",")[0] for line in lines] == [
        "pedopt: NSGA-II generation 1 of at most 150",
        "pedopt: NSGA-II generation 4 of at most 150",
        "pedopt: NSGA-II generation 6 of at most 150",
    ]
    assert lines[1] == (
        "pedopt: NSGA-II generation 4 of at most 150, 800 evaluations, best f1 0.0512, "
        "best f2 0.2500, elapsed 0:10, about 1:15 left (estimate)"
    )
    assert "\r" not in stream.getvalue()


def test_progress_on_a_terminal_is_a_live_line():
    stream = Stream(tty=True)
    live = progress.Progress("auto", stream=stream)
    live.update(_status(1, 0.0))
    live.update(_status(2, 0.1))
    assert stream.getvalue() == "\r\x1b[Kgen 1 live\r\x1b[Kgen 2 live"
    live.close()
    live.close()  # the line is ended once
    assert stream.getvalue().endswith("gen 2 live\n")


def test_progress_always_and_never():
    stream = Stream(tty=True)
    always = progress.Progress("always", interval_s=0, stream=stream)
    always.update(_status(1, 0.0))
    always.update(_status(2, 0.0))
    assert stream.getvalue().count("\n") == 2 and "\r" not in stream.getvalue()
    for mode in ("never", False):
        quiet = Stream(tty=True)
        progress.Progress(mode, stream=quiet).update(_status(1, 0.0))
        assert quiet.getvalue() == ""
    with pytest.raises(ValueError, match="progress = 'loud'; expected one of auto, always"):
        progress.Progress("loud")
    with pytest.raises(ValueError, match="progress interval = -1 s"):
        progress.Progress("auto", interval_s=-1)


def test_the_estimate_leaves_out_the_first_calls_compile():
    """A 30 s compile in the first DOE batch must not be charged to every later design."""
    settings = load_settings("default")
    n = settings.nsga2.n_offsprings
    first = {"designs": 160, "wall_s": 30.0 + 160 * 0.01}  # compile + simulation
    later = {"designs": 40, "wall_s": 40 * 0.01}
    run = SimpleNamespace(
        settings=settings,
        evaluator=SimpleNamespace(dispatch=[first, later], n_evaluated=200),
        stage="doe",
        doe_state=SimpleNamespace(X=np.zeros((200, 1))),
        timings={"doe_s": 30.0 + 200 * 0.02, "nsga2_s": 0.0},
        generation=0,
    )
    left = Run._time_left(run)
    doe_left = settings.doe.budget - 200
    generations = min(
        settings.termination.max_generations,
        (settings.termination.max_evaluations - 200 - doe_left) // n,
    )
    # the DOE's own 0.02 s per design (Kriging included) and 0.01 s per simulated design
    assert left == pytest.approx(doe_left * 0.02 + generations * n * 0.01, rel=1e-9)
    run.evaluator.dispatch = [first]
    assert Run._time_left(run) is None  # the first call alone: no estimate yet


def test_a_run_reports_progress_with_estimates(tmp_path, quick):
    stream = Stream(tty=False)
    shown = progress.Progress("always", interval_s=0, stream=stream)
    execute(start_run("thigh", quick, out_dir=tmp_path / "run", progress=shown))
    lines = stream.getvalue().splitlines()
    doe = [line for line in lines if line.startswith("pedopt: DOE batch")]
    gens = [line for line in lines if line.startswith("pedopt: NSGA-II generation")]
    # 24 initial designs then batches of 8 up to the budget of 40; 4 generations
    assert [d.split(",")[0] for d in doe] == [
        "pedopt: DOE batch 0 (24 of at most 40 designs)",
        "pedopt: DOE batch 1 (32 of at most 40 designs)",
        "pedopt: DOE batch 2 (40 of at most 40 designs)",
    ]
    # no estimate from the first call alone (it may carry the compile), then one each time
    assert "left" not in doe[0] and all("left" in d for d in doe[1:])
    assert len(gens) == quick.termination.max_generations
    assert gens[-1].startswith("pedopt: NSGA-II generation 4 of at most 4, ")
    assert all("elapsed" in g and "left" in g and "best f1" in g for g in gens)
    # the estimate is an upper bound that reaches zero with the last generation
    assert gens[-1].endswith("about 0:00 left (estimate)")


# ---------------------------------------------------------------- interruption
def _snapshot(folder: Path) -> dict[str, tuple[bytes, int]]:
    """Bytes and modification time of every file (not the temporaries of a write under way)."""
    return {
        str(p.relative_to(folder)): (p.read_bytes(), p.stat().st_mtime_ns)
        for p in sorted(folder.rglob("*"))
        if p.is_file() and not p.name.endswith(".tmp")
    }


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_ctrl_c_stops_with_one_line_and_resumes_to_the_same_front(tmp_path, reference_run, signum):
    """Ctrl-C, or SIGTERM (kill, a batch scheduler's time limit, docker stop), alike."""
    out = tmp_path / "run"
    argv = ["optimise", "thigh", "--profile", "quick", "--out", str(out), "--no-report"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "pedopt", *argv, "--progress", "never"],
        cwd=repo_root(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        # a hang guard (10 minutes), not a speed check: only a run that never checkpoints
        # meets it, however busy the machine
        for _ in range(12_000):
            if (out / "checkpoint" / "state.json").exists():
                break
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.05)
        else:
            pytest.fail("the run wrote no checkpoint in 10 minutes (hung?)")
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert re.fullmatch(
        r"pedopt: interrupted after (DOE batch \d+|generation \d+) \(\d+ evaluations\); the "
        r"last checkpoint \(.*checkpoint\) is safe; resume with: pedopt optimise thigh "
        r"--resume \S+ --profile quick --no-report",
        last,
    ), last
    assert not (out / "pareto.csv").exists()
    command = shlex.split(last.split("resume with: ")[1])
    assert command[:2] == ["pedopt", "optimise"] and Path(command[4]).resolve() == out.resolve()
    assert cli.main(command[1:]) == 0
    pd.testing.assert_frame_equal(_front(out), _front(reference_run.run_dir))
    ref_evals = pd.read_csv(reference_run.run_dir / "evaluations.csv")
    pd.testing.assert_frame_equal(pd.read_csv(out / "evaluations.csv"), ref_evals)


def test_ctrl_c_during_a_checkpoint_write_waits_for_the_write(
    tmp_path, quick, reference_run, monkeypatch
):
    """Two Ctrl-C in the middle of generation 2's checkpoint: it completes, then the run stops."""
    real = driver.atomic_write_files
    pickles = {"n": 0}

    def write_while_interrupted(files):
        if any(p.name == "algorithm.pkl" for p in files):
            pickles["n"] += 1
            if pickles["n"] == 2:  # generation 2's checkpoint
                os.kill(os.getpid(), signal.SIGINT)  # first: noted
                os.kill(os.getpid(), signal.SIGINT)  # second, mid-write: still only noted
        return real(files)

    monkeypatch.setattr(driver, "atomic_write_files", write_while_interrupted)
    out = tmp_path / "run"
    run = start_run("thigh", quick, out_dir=out, progress=driver.Progress(False))
    with pytest.raises(RunInterrupted, match=r"interrupted after generation 2 \("):
        execute(run)
    state = json.loads((out / "checkpoint" / "state.json").read_text())
    assert [h["generation"] for h in state["history"]] == [1, 2]
    algorithm = pickle.loads((out / "checkpoint" / "algorithm.pkl").read_bytes())
    assert algorithm.n_gen - 1 == 2  # pymoo counts the initial population as generation 1
    monkeypatch.setattr(driver, "atomic_write_files", real)
    resumed = start_run("thigh", quick, resume=out, progress=driver.Progress(False))
    assert resumed.resume_point() == (
        f"resuming at generation 3 ({resumed.evaluator.n_evaluated} evaluations)"
    )
    execute(resumed)
    pd.testing.assert_frame_equal(_front(out), _front(reference_run.run_dir))


@pytest.mark.parametrize("where", ["final outputs", "injury table"])
def test_ctrl_c_after_the_search_ends_with_the_report_command(
    where, tmp_path, reference_run, monkeypatch, capsys
):
    """A Ctrl-C in the final tables or the injury table is not dropped: the run is complete."""
    from pedopt.cli import optimise as optimise_cli

    if where == "final outputs":
        real = driver.write_outputs

        def interrupted_outputs(run):
            os.kill(os.getpid(), signal.SIGINT)  # noted; the outputs are still written whole
            return real(run)

        monkeypatch.setattr(driver, "write_outputs", interrupted_outputs)
    else:

        def interrupted_injury(run_dir, corridors):
            raise KeyboardInterrupt

        monkeypatch.setattr(optimise_cli, "_injury_and_report", interrupted_injury)
    out = tmp_path / "run"
    argv = ["optimise", "thigh", "--profile", "quick", "--out", str(out), "--progress", "never"]
    assert cli.main(argv) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == (
        f"pedopt: interrupted; the run is complete; its injury table and report: "
        f"pedopt report {out}"
    )
    assert not (out / "report.html").exists()
    pd.testing.assert_frame_equal(_front(out), _front(reference_run.run_dir))


def _stopped_at_generation(out: Path, quick, monkeypatch, generation: int) -> None:
    """A run stopped (as by Ctrl-C) right after generation ``generation``'s checkpoint."""
    real = Run.save_checkpoint

    def save_then_stop(self):
        real(self)
        if self.stage == "nsga2" and self.generation == generation:
            self.interrupts.requested = True

    monkeypatch.setattr(Run, "save_checkpoint", save_then_stop)
    with pytest.raises(RunInterrupted):
        execute(start_run("thigh", quick, out_dir=out, progress=driver.Progress(False)))
    monkeypatch.setattr(Run, "save_checkpoint", real)


def test_a_checkpoint_writes_only_the_new_evaluations(tmp_path, quick, reference_run, monkeypatch):
    out = tmp_path / "run"
    _stopped_at_generation(out, quick, monkeypatch, 2)
    state = json.loads((out / "checkpoint" / "state.json").read_text())
    files = state["evaluation_files"]
    # the DOE's batches, then one file per generation with new designs (generation 1 is
    # the DOE's own population): each starts where the last stopped, none is empty
    assert [f[1] for f in files[1:]] == [f[2] for f in files[:-1]] and files[0][1] == 0
    sizes = [f[2] - f[1] for f in files]
    assert sizes == [24, 8, 8, quick.nsga2.n_offsprings]
    # a save that did not complete leaves a file the state does not list: it is ignored
    # and overwritten, and the run resumes to the same front
    orphan = out / "checkpoint" / f"evaluations-{files[-1][2]:07d}.npz"
    orphan.write_bytes(b"torn")
    execute(start_run("thigh", quick, resume=out, progress=driver.Progress(False)))
    pd.testing.assert_frame_equal(_front(out), _front(reference_run.run_dir))
    ref_evals = pd.read_csv(reference_run.run_dir / "evaluations.csv")
    pd.testing.assert_frame_equal(pd.read_csv(out / "evaluations.csv"), ref_evals)


def test_a_checkpoint_of_the_earlier_format_resumes(tmp_path, quick, reference_run, monkeypatch):
    """Checkpoints written before the per-save files held every row in evaluations.npz."""
    out = tmp_path / "run"
    _stopped_at_generation(out, quick, monkeypatch, 1)
    ckpt = out / "checkpoint"
    state = json.loads((ckpt / "state.json").read_text())
    parts = [np.load(ckpt / name) for name, _, _ in state.pop("evaluation_files")]
    joined = {k: np.concatenate([d[k] for d in parts]) for k in ("X", "F", "metrics")}
    np.savez(ckpt / "evaluations.npz", metric_columns=parts[0]["metric_columns"], **joined)
    for f in ckpt.glob("evaluations-*.npz"):
        f.unlink()
    (ckpt / "state.json").write_text(json.dumps(state))
    resumed = start_run("thigh", quick, resume=out, progress=driver.Progress(False))
    assert resumed.resume_point().startswith("resuming at generation 2 (")
    execute(resumed)
    pd.testing.assert_frame_equal(_front(out), _front(reference_run.run_dir))


def test_the_checkpoint_leaves_out_the_doe_sampling_and_a_resume_rebuilds_it(
    tmp_path, quick, reference_run, monkeypatch
):
    """algorithm.pkl holds no initial sampling (doe_state.json has those designs); a resume
    rebuilds it from them, and a checkpoint that still holds it resumes as before."""
    out = tmp_path / "run"
    _stopped_at_generation(out, quick, monkeypatch, 2)
    ckpt = out / "checkpoint"
    assert pickle.loads((ckpt / "algorithm.pkl").read_bytes()).initialization.sampling is None
    resumed = start_run("thigh", quick, resume=out, progress=driver.Progress(False))
    sampling = resumed.algorithm.initialization.sampling
    np.testing.assert_array_equal(sampling.get("X"), resumed.doe_state.X)
    # the earlier format held a sampling: it is kept as it was (three rows here, to tell it
    # from a rebuilt one), and pymoo never reads it again
    full = pickle.loads((ckpt / "algorithm.pkl").read_bytes())
    full.initialization.sampling = Population.new("X", resumed.doe_state.X[:3])
    (ckpt / "algorithm.pkl").write_bytes(pickle.dumps(full))
    old = start_run("thigh", quick, resume=out, progress=driver.Progress(False))
    assert len(old.algorithm.initialization.sampling) == 3
    execute(old)
    pd.testing.assert_frame_equal(_front(out), _front(reference_run.run_dir))


def test_the_doe_state_is_written_while_it_changes_only(tmp_path, quick, monkeypatch):
    """doe_state.json is written at every DOE batch, then left as it is through NSGA-II."""
    real = driver.atomic_write_files
    saves = []

    def remember(files):
        saves.append(sorted(Path(p).name for p in files))
        return real(files)

    monkeypatch.setattr(driver, "atomic_write_files", remember)
    out = tmp_path / "run"
    _stopped_at_generation(out, quick, monkeypatch, 2)
    with_doe = [i for i, names in enumerate(saves) if "doe_state.json" in names]
    # the quick DOE: 24 designs, then two batches of 8; then the stage change and 2 generations
    assert with_doe == [0, 1, 2] and len(saves) == 6
    state = json.loads((out / "checkpoint" / "doe_state.json").read_text())
    assert len(state["X"]) == 40


def test_sigterm_as_ctrl_c_raises_keyboard_interrupt_and_restores_the_handler():
    """What `pedopt uncertainty` runs its analysis under: SIGTERM raises KeyboardInterrupt
    (which the command turns into its resume line), and the handler before is back after."""
    from pedopt.cli.common import sigterm_as_ctrl_c

    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt), sigterm_as_ctrl_c():
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)  # the handler runs at the next bytecode; never reached
    assert signal.getsignal(signal.SIGTERM) is before


def test_a_second_ctrl_c_outside_a_checkpoint_stops_at_once():
    interrupts = driver._Interrupts()
    interrupts._handler(signal.SIGINT, None)
    assert interrupts.requested
    interrupts.writing = True
    interrupts._handler(signal.SIGINT, None)  # during a checkpoint write: noted only
    interrupts.writing = False
    with pytest.raises(KeyboardInterrupt):
        interrupts._handler(signal.SIGINT, None)


def test_full_disk_at_a_checkpoint_keeps_the_last_one_and_names_the_resume(
    tmp_path, reference_run, monkeypatch, capsys
):
    out = tmp_path / "run"
    real = pedopt_io._staged
    real_save = Run.save_checkpoint
    calls = {"pkl": 0}
    last_good = {}

    def save_and_remember(self):
        real_save(self)
        last_good.clear()
        last_good.update(_snapshot(out / "checkpoint"))

    def full_disk(path, write):
        if path.name == "algorithm.pkl":
            calls["pkl"] += 1
            if calls["pkl"] == 2:  # generation 2's checkpoint; generation 1's is on disk

                def half_then_full(tmp):
                    tmp.write_bytes(b"partial")
                    raise OSError(errno.ENOSPC, "No space left on device", str(tmp))

                return real(path, half_then_full)
        return real(path, write)

    monkeypatch.setattr(Run, "save_checkpoint", save_and_remember)
    monkeypatch.setattr(pedopt_io, "_staged", full_disk)
    argv = ["optimise", "thigh", "--profile", "quick", "--out", str(out), "--no-report"]
    assert cli.main([*argv, "--progress", "never"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("pedopt: error: No space left on device writing in ")
    assert err[-1].endswith(
        f"the last checkpoint is intact: free some space (or make the folder writable), "
        f"then resume with: pedopt optimise thigh --resume {out} --profile quick --no-report"
    )
    assert "Traceback" not in "\n".join(err)
    # generation 1's checkpoint, not one byte changed
    assert json.loads(last_good["state.json"][0])["history"][-1]["generation"] == 1
    assert _snapshot(out / "checkpoint") == last_good
    assert not list(out.rglob("*.tmp"))
    monkeypatch.setattr(pedopt_io, "_staged", real)
    monkeypatch.setattr(Run, "save_checkpoint", real_save)
    resume = ["optimise", "thigh", "--resume", str(out), "--profile", "quick", "--no-report"]
    assert cli.main(resume) == 0
    assert "resuming at generation 2 (" in capsys.readouterr().err
    pd.testing.assert_frame_equal(_front(out), _front(reference_run.run_dir))


def test_resuming_a_finished_run_changes_nothing_unless_forced(
    tmp_path, reference_run, monkeypatch, capsys
):
    run_dir = tmp_path / "done"
    shutil.copytree(reference_run.run_dir, run_dir)
    before = _snapshot(run_dir)
    argv = ["optimise", "thigh", "--resume", str(run_dir), "--profile", "quick"]
    assert cli.main(argv) == 0
    err = capsys.readouterr().err
    assert f"{run_dir} is complete (stopped: max_generations (4)); nothing was changed" in err
    assert "report is missing: pedopt report" in err  # this run was made without one
    assert _snapshot(run_dir) == before

    def no_search(*args, **kwargs):
        raise AssertionError("--force re-ran the search")

    monkeypatch.setattr(Evaluator, "_simulate", no_search)
    assert cli.main([*argv, "--force", "--no-report"]) == 0
    assert "the search is complete" in capsys.readouterr().err
    after = _snapshot(run_dir)
    assert set(after) == set(before)
    rewritten = [name for name in before if after[name][1] != before[name][1]]
    assert {"pareto.csv", "evaluations.csv", "selected.json", "manifest.json"} <= set(rewritten)
    assert not any(name.startswith("checkpoint") for name in rewritten)
    for name in ("pareto.csv", "evaluations.csv", "history.csv", "selected.json"):
        assert after[name][0] == before[name][0], name
    assert cli.main(["optimise", "thigh", "--profile", "quick", "--force"]) == 2
    assert "--force applies to --resume RUN_DIR" in capsys.readouterr().err
    assert cli.main([*argv, "--out", str(tmp_path / "elsewhere")]) == 2
    assert "with --resume" in capsys.readouterr().err and not (tmp_path / "elsewhere").exists()


# ---------------------------------------------------------------- bad input
def test_unknown_settings_key_is_rejected(quick):
    table = quick.to_dict()
    table.pop("profile")
    table["nsga2"]["popsize"] = 10
    with pytest.raises(ValueError, match="unknown key.*popsize"):
        settings_from_dict(table, "x", "test")


def test_bad_corridor_dir_leaves_no_run_dir(tmp_path, quick):
    out = tmp_path / "run"
    with pytest.raises(FileNotFoundError, match="corridor directory"):
        start_run("leg", quick, out_dir=out, corridor_dir=tmp_path / "nope")
    assert not out.exists()


def test_subset_of_corridors_is_fitted_and_named(tmp_path, quick):
    src = repo_root() / "corridors"
    dst = tmp_path / "corridors"
    shutil.copytree(src, dst)
    (dst / "leg_mid_span.csv").unlink()
    (dst / "leg_mid_span.toml").unlink()
    run = start_run("leg", quick, out_dir=tmp_path / "run", corridor_dir=dst)
    assert run.study.configurations == ["leg_proximal_third", "leg_distal_third"]
    summary = run.study.describe()
    assert summary.startswith("fitting 2 of 3 leg configurations")
    assert summary.endswith("not in the folder: leg_mid_span")
    empty = tmp_path / "empty"
    empty.mkdir()
    out = tmp_path / "run2"
    with pytest.raises(ValueError, match="none of the study's configurations"):
        start_run("leg", quick, out_dir=out, corridor_dir=empty)
    assert not out.exists()


def test_inverted_bounds_are_rejected(tmp_path, quick, monkeypatch):
    cfg = tmp_path / "configs"
    shutil.copytree(repo_root() / "configs", cfg)
    text = (cfg / "leg.toml").read_text()
    text = text.replace("damping_Nms = [0.0, 15.0]", "damping_Nms = [15.0, 0.0]")
    (cfg / "leg.toml").write_text(text)
    monkeypatch.setenv("PEDOPT_CONFIGS", str(cfg))
    out = tmp_path / "run"
    with pytest.raises(ValueError, match="prox_damping"):
        start_run("leg", quick, out_dir=out)
    assert not out.exists()


def test_resume_refuses_other_segment_and_changed_config(reference_run, quick):
    with pytest.raises(ValueError, match="'thigh' run"):
        start_run("leg", quick, resume=reference_run.run_dir)
    table = quick.to_dict()
    table.pop("profile")
    table["nsga2"]["pop_size"] = 20
    changed = settings_from_dict(table, "quick", "test")
    with pytest.raises(ValueError, match="nsga2.pop_size: 16 -> 20"):
        start_run("thigh", changed, resume=reference_run.run_dir)


def test_existing_run_dir_is_not_overwritten(reference_run, quick):
    with pytest.raises(FileExistsError, match="--resume"):
        start_run("thigh", quick, out_dir=reference_run.run_dir)
