"""Every example runs end to end as its README says, and recovers its known design.

The commands are read from the example's README (its ``sh`` block), so the README
cannot drift from what works: each runs in a fresh copy of the example folder, the
specimen script first, then ``pedopt corridors build`` and ``pedopt optimise --study``.
The calibration must fit the corridor built from the known design's synthetic curves
to f1 <= 2 % (issue 12).
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from pedopt.config import repo_root
from pedopt.corridors import load_corridor
from pedopt.study import load_study

EXAMPLES = sorted(p.parent for p in (repo_root() / "examples").glob("*/study.toml"))


def readme_commands(folder: Path) -> list[list[str]]:
    """The command lines of the README's ``sh`` block, as argument lists."""
    text = (folder / "README.md").read_text()
    block = re.search(r"```sh\n(.*?)```", text, re.S)
    assert block, f"{folder / 'README.md'} has no sh block"
    return [shlex.split(line) for line in block.group(1).splitlines() if line.strip()]


def run(words: list[str], cwd: Path) -> subprocess.CompletedProcess:
    if words[0] == "python":
        words = [sys.executable, *words[1:]]
    elif words[0] == "pedopt":
        words = [sys.executable, "-m", "pedopt", *words[1:]]
    env = {"PYTHONPATH": str(repo_root())}
    return subprocess.run(
        words, cwd=cwd, capture_output=True, text=True, timeout=600, env=os.environ | env
    )


def test_there_are_examples_of_other_tests():
    from pedopt.model import load_segment
    from pedopt.sim.rig import load_rig_spec

    assert {p.name for p in EXAMPLES} >= {"tibia_four_point", "femur_pivot_pad"}
    sections, rigs = set(), set()
    for p in EXAMPLES:
        assert (p / "make_specimens.py").is_file() and (p / "known_design.toml").is_file()
        sections.add(load_segment(p.name, p / "model.toml").n_bodies)
        spec = load_rig_spec(p / "rig.toml")
        rigs.add((spec.support_kind, spec.loading, spec.pad is not None))
    assert sections - {4}, "at least one example has a number of sections other than 4"
    assert ("rollers", "four_point", True) in rigs and ("pivots", "three_point", True) in rigs


@pytest.mark.parametrize("folder", EXAMPLES, ids=lambda p: p.name)
def test_example_end_to_end(folder: Path, tmp_path: Path):
    work = tmp_path / folder.name
    shutil.copytree(folder, work, ignore=shutil.ignore_patterns("specimens", "corridors", "runs"))
    commands = readme_commands(folder)
    assert commands[0][:2] == ["python", "make_specimens.py"]
    assert any(w[:3] == ["pedopt", "corridors", "build"] for w in commands)
    assert any(w[:2] == ["pedopt", "optimise"] and "--study" in w for w in commands)
    for words in commands:
        out = run(words, work)
        assert out.returncode == 0, f"{' '.join(words)}\n{out.stdout}\n{out.stderr}"
    # the corridor says it is synthetic and where it comes from
    corridor_csv = next((work / "corridors").glob("*.csv"))
    corridor = load_corridor(corridor_csv)
    assert corridor.provenance == "synthetic" and corridor.build["specimens"]
    # the known design's curves are recovered: the fit's normalised RMS error <= 2 %
    run_dir = work / "runs" / "quick"
    selected = json.loads((run_dir / "selected.json").read_text())
    assert selected["f1"] <= 0.02, selected["f1"]
    front = pd.read_csv(run_dir / "pareto.csv")
    assert front["f1"].min() <= selected["f1"] + 1e-12
    study = load_study(work / "study.toml", corridor_dir=work / "corridors")
    assert study.configurations == [corridor.name]
