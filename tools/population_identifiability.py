"""Which variables one specimen's curve identifies, at one speed and at two (make target).

Makes the femur example's synthetic population struck at 1 and at 4 m/s, builds the
population corridor of each speed, then calibrates (``pedopt optimise --per-specimen``) and
analyses (``pedopt uncertainty``) it twice: with the 1 m/s curves alone
(``study_population.toml``) and with both speeds in one fit (``study_two_speeds.toml``).
Writes ``WORK/identifiability.md``, the table docs/per-specimen.md and the README quote, and
prints it. Every command it runs is printed first; each step is skipped when its output is
already there, so a killed run goes on where it stopped.

    python tools/population_identifiability.py [WORK_DIR] [--jobs N]
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "femur_pivot_pad"
SPEEDS = {"femur_pivot_pad": 1.0, "femur_pivot_pad_fast": 4.0}
BUILD = [
    "--segment", "femur", "--location", "mid_span", "--ram-position", "0.5",
    "--quantity", "force", "--abscissa", "deflection", "--method", "arclength",
    "--reference-mass-kg", "0.68",
    "--reference-description", "synthetic reference femoral shaft of 0.68 kg",
    "--failure-moment", "450", "--bottoming-out-mm", "0", "--synthetic",
    "--citation", "synthetic population of make_population.py",
]  # fmt: skip
ANALYSIS = [
    "--profile",
    "quick",
    "--seeds",
    "1",
    "--corridor-scatter",
    "none",
    "--sobol-n-base",
    "16",
]
"""The README walk's analysis options: its one-speed table is the walk's run."""


def _run(words: list[str], cwd: Path) -> None:
    print("$ " + " ".join(words), flush=True)
    subprocess.run([sys.executable, "-m", *words] if words[0] == "pedopt" else words,
                   cwd=cwd, check=True)  # fmt: skip


def _population(work: Path, study: str, specimens: str, out: str, jobs: int) -> Path:
    run = work / "runs" / out
    if not (run / "population.csv").is_file():
        resume = ["--resume", str(run)] if (run / "population.json").is_file() else []
        _run(
            ["pedopt", "optimise", "--study", study, "--corridors", "corridors_population",
             "--per-specimen", specimens, "--measurement-uncertainty", "0.05",
             "--jobs", str(jobs), "--progress-interval", "60",
             *(resume or ["--out", str(run)])],
            work,
        )  # fmt: skip
    if not (run / "identifiability_summary.csv").is_file():
        resume = ["--resume"] if (run / "corridor" / "uncertainty").exists() else []
        _run(["pedopt", "uncertainty", str(run), *ANALYSIS, *resume], work)
    return run


def table(one: Path, two: Path) -> str:
    """The Markdown table: per variable, the corridor fit and the specimens at 1 and 1+4 m/s."""
    a = pd.read_csv(one / "identifiability_summary.csv").set_index("variable")
    b = pd.read_csv(two / "identifiability_summary.csv").set_index("variable")
    lines = [
        "| variable | corridor fit, 1 m/s | specimens, 1 m/s | specimens, 1 and 4 m/s |",
        "|---|---|---|---|",
    ]

    def cell(row: pd.Series) -> str:
        return (
            f"{int(row.specimens_identified)}/{int(row.specimens)} "
            f"(spread {row.specimen_near_spread_median:.2f})"
        )

    for name in a.index:
        lines.append(
            f"| {name} | {a.loc[name, 'corridor_identified']} (spread "
            f"{a.loc[name, 'corridor_near_spread']:.2f}) | {cell(a.loc[name])} | "
            f"{cell(b.loc[name])} |"
        )
    totals = [int((t["specimens_identified"] * 2 > t["specimens"]).sum()) for t in (a, b)]
    corridor = int((a["corridor_identified"] == "yes").sum())
    lines.append(
        f"| identified (by most specimens) | {corridor} of {len(a)} | {totals[0]} of {len(a)} "
        f"| {totals[1]} of {len(b)} |"
    )
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("work", nargs="?", default=str(ROOT / "runs" / "identifiability-femur"))
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    work = Path(args.work).resolve()
    if not (work / "model.toml").is_file():
        shutil.copytree(EXAMPLE, work, dirs_exist_ok=True)
    if not (work / "population" / "femur_pivot_pad" / "metadata.csv").is_file():
        _run([sys.executable, "make_population.py", "population", "--fast"], work)
    for name, speed in SPEEDS.items():
        # its own folder: the example's corridors/ holds another corridor of the same name
        if not (work / "corridors_population" / f"{name}.csv").is_file():
            _run(
                ["pedopt", "corridors", "build", "--specimens", f"population/{name}",
                 "--configuration", name, "--ram-speed-m-s", str(speed), *BUILD,
                 "--out-dir", "corridors_population"],
                work,
            )  # fmt: skip
    one = _population(
        work, "study_population.toml", "population/femur_pivot_pad", "one-speed", args.jobs
    )
    two = _population(work, "study_two_speeds.toml", "population", "two-speeds", args.jobs)
    text = table(one, two)
    (work / "identifiability.md").write_text(text)
    print(text)
    print(f"wrote {work / 'identifiability.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
