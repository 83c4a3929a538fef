"""Uncertainty, global sensitivity and identifiability of a calibration (``pedopt uncertainty``).

Modules: :mod:`~pedopt.uncertainty.files` (the ``RUN_DIR/uncertainty/`` file names),
:mod:`~pedopt.uncertainty.settings` (the analysis profiles and stated assumptions),
:mod:`~pedopt.uncertainty.moments` (batched injury moments of any designs),
:mod:`~pedopt.uncertainty.explore` (random walks through the near-optimal set),
:mod:`~pedopt.uncertainty.calibrations` (seed and corridor-scatter calibrations),
:mod:`~pedopt.uncertainty.sobol` (Sobol' indices on the simulator or a Kriging surrogate),
:mod:`~pedopt.uncertainty.spread` (intervals per source, identifiability) and
:mod:`~pedopt.uncertainty.pipeline` (the checkpointed stages; :func:`run_uncertainty`).
This file imports none of them, so the report can read the file names without a cycle.
"""
