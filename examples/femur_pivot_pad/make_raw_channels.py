"""Make synthetic RAW test channels for this example: records as a test rig writes them.

Eight "femora" are struck through the foam pad by an impactor that slows from 1.7 to
1.2 m/s (a free-flying impactor loses speed to the specimen). Each record holds time,
impactor displacement and impactor force, starts about 3 ms before contact with a
130-250 N load-cell offset and noise, and runs on past a fracture, after which the force
falls. Usage: ``python make_raw_channels.py OUT_DIR`` (default ``raw``).
SYNTHETIC: no record here was measured; every property of it is an assumption.
"""

import sys
import tempfile
import tomllib
from pathlib import Path

import numpy as np
import tomli_w

from pedopt.synthetic import RawChannels, Scatter, known_channels, write_raw_channels

HERE = Path(__file__).resolve().parent
OUT = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("raw")

# the impactor's true motion: speed falling linearly in time from 1.7 to 1.2 m/s over 17 ms
t = np.linspace(0.0, 17.0, 35)
d = 1.7 * t - 0.5 * t**2 / (2 * 17.0)  # mm (m/s = mm/ms)
rig = tomllib.loads((HERE / "rig.toml").read_text())
rig["motion"] = {"table_ms_mm": [[float(a), float(b)] for a, b in zip(t, d, strict=True)]}
with tempfile.TemporaryDirectory() as tmp:
    rig_file = Path(tmp) / "rig_decelerating.toml"
    rig_file.write_text(tomli_w.dumps(rig))
    tt, dd, ff = known_channels(
        HERE / "model.toml",
        rig_file,
        HERE / "known_design.toml",
        travel_m=0.022,
        quantity="force",
        cfc=180.0,  # filtered as test channels are (SAE J211), and as the objectives compare
    )
scatter = Scatter(n=8, reference_mass_kg=0.68, mass_cv=0.12, x_cv=0.03, y_cv=0.05, seed=11)
files, _ = write_raw_channels(OUT, tt, dd, ff, scatter, RawChannels(), quantity="force")
print(f"wrote {len(files)} synthetic raw records to {OUT}")
