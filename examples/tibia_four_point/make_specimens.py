"""Make this example's synthetic specimen curves from the known design (known_design.toml).

Ten "tibiae" of scattered mass are tested in four-point bending at 2 m/s; each curve is
the known design's impactor force against time, un-scaled to its own mass, with its own
time and force scatter and a little noise, written with semicolons and decimal commas
(as a European spreadsheet exports them). SYNTHETIC: no curve here was measured.
"""

from pathlib import Path

from pedopt.synthetic import Scatter, known_curve, write_specimens

HERE = Path(__file__).resolve().parent

x, y = known_curve(
    HERE / "model.toml",
    HERE / "rig.toml",
    HERE / "known_design.toml",
    travel_m=0.012,
    quantity="force",
    cfc=180.0,  # filtered as test channels are (SAE J211), and as the objectives compare
    abscissa="time",
)
scatter = Scatter(n=10, reference_mass_kg=0.45, mass_cv=0.10, x_cv=0.03, y_cv=0.04, seed=4)
files = write_specimens(HERE / "specimens", x, y, scatter, quantity="force", decimal_comma=True)
print(f"wrote {len(files)} synthetic specimen curves to {HERE / 'specimens'}")
