"""Make this example's synthetic *population*: eight femora, each with its own known design.

Each specimen's mass is drawn about the 0.68 kg reference; its design is the population's
mean design (known_design.toml) with every variable scattered by 10 %; its force-deflection
curve is simulated on the model scaled to its mass (pedopt model scale's rules), on this
rig at 1 m/s, with 0.5 % noise. The specimens go to population/ (curves and
metadata.csv, read by `pedopt optimise --per-specimen`); the truth, every specimen's own
design, to population_truth.csv beside it. SYNTHETIC: no curve here was measured.

    python make_population.py [OUT_DIR] [--fast]

--fast adds the same specimens struck at 4 m/s (rig_fast.toml): OUT_DIR/femur_pivot_pad/ and
OUT_DIR/femur_pivot_pad_fast/, for study_two_speeds.toml.
"""

import sys
from pathlib import Path

from pedopt.io import atomic_write_csv
from pedopt.synthetic import Population, write_population

HERE = Path(__file__).resolve().parent
args = [a for a in sys.argv[1:] if not a.startswith("--")]
out = Path(args[0] if args else HERE / "population")
rigs = {"femur_pivot_pad": HERE / "rig.toml"}
if "--fast" in sys.argv:
    rigs["femur_pivot_pad_fast"] = HERE / "rig_fast.toml"
truth = write_population(
    out,
    HERE / "model.toml",
    rigs,
    HERE / "known_design.toml",
    Population(n=8, reference_mass_kg=0.68, mass_cv=0.12, design_cv=0.10, noise=0.005, seed=5),
    travel_m=0.022,
    quantity="force",
)
truth_file = atomic_write_csv(out.parent / f"{out.name}_truth.csv", truth)
print(f"wrote {len(truth)} synthetic specimens to {out} and their designs to {truth_file}")
