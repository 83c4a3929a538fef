"""Make this example's synthetic specimen curves from the known design (known_design.toml).

Eight "femora" of scattered mass are struck through the foam pad at 1 m/s; each curve is
the known design's impactor force against impactor displacement, un-scaled to its own
mass, with its own displacement and force scatter and a little noise. SYNTHETIC: no
curve here was measured.
"""

from pathlib import Path

from pedopt.synthetic import Scatter, known_curve, write_specimens

HERE = Path(__file__).resolve().parent

x, y = known_curve(
    HERE / "model.toml",
    HERE / "rig.toml",
    HERE / "known_design.toml",
    travel_m=0.022,
    quantity="force",
    cfc=180.0,  # filtered as test channels are (SAE J211), and as the objectives compare
    abscissa="deflection",
)
scatter = Scatter(n=8, reference_mass_kg=0.68, mass_cv=0.12, x_cv=0.03, y_cv=0.05, seed=11)
files = write_specimens(HERE / "specimens", x, y, scatter, quantity="force")
print(f"wrote {len(files)} synthetic specimen curves to {HERE / 'specimens'}")
