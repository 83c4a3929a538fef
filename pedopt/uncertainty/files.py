"""The file names of an uncertainty analysis inside ``RUN_DIR/uncertainty/`` (imports nothing)."""

from __future__ import annotations

FOLDER = "uncertainty"
CONFIG = "config.json"
MANIFEST = "manifest.json"
CHECKPOINT = "checkpoint"
STATE = "state.json"

INJURY_SPREAD = "injury_spread.csv"
SOBOL = "sobol.csv"
IDENTIFIABILITY = "identifiability.csv"
NEAR_OPTIMAL = "near_optimal.csv"
NEAR_OPTIMAL_WALK = "near_optimal_walk.csv"
SEEDS = "seeds.csv"
CORRIDOR_SCATTER = "corridor_scatter.csv"
RISK_TARGET = "risk_target.csv"

PLOT_INTERVALS = "injury_intervals.png"
PLOT_VS_F1 = "injury_vs_f1.png"
PLOT_SOBOL = "sobol.png"
PLOT_SPREAD = "parameter_spread.png"

TABLES = (
    INJURY_SPREAD,
    SOBOL,
    IDENTIFIABILITY,
    NEAR_OPTIMAL,
    NEAR_OPTIMAL_WALK,
    SEEDS,
    CORRIDOR_SCATTER,
    RISK_TARGET,
)
PLOTS = (PLOT_INTERVALS, PLOT_VS_F1, PLOT_SOBOL, PLOT_SPREAD)
OUTPUTS = (*TABLES, *PLOTS, CONFIG, MANIFEST)
"""Every file a finished analysis holds (the checkpoint folder aside)."""

SEED_RUNS = "seeds"
"""Sub-folder of the seed calibrations, one run directory ``seed-<seed>`` each."""
SCATTER_RUNS = "corridor_scatter"
"""Sub-folder of the corridor-scatter fits: ``<draw>/corridors`` and ``<draw>/run``."""

SOURCES = (
    "pareto",
    "near_optimal",
    "near_optimal_walk",
    "seeds",
    "corridor_scatter",
    "risk_target",
    "calibration",
    "combined",
)
"""The sources of ``injury_spread.csv``, in the order tables and plots show them."""
COMBINED_SOURCES = ("near_optimal", "near_optimal_walk", "seeds", "corridor_scatter", "risk_target")
"""What the combined interval includes (the README and the report say so); ``calibration``
is the same without ``risk_target`` (every design at the nominal 50%-risk moment)."""
