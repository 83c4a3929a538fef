"""Subject-specific calibration: one scaled model and one run per specimen, then the population.

:mod:`~pedopt.population.layout` names the files of a population run directory;
:mod:`~pedopt.population.inputs` turns a specimen folder into one study per specimen (scaled
model, optional scaled rig, the specimen's own corridor); :mod:`~pedopt.population.runs`
calibrates them through the parallel layer, one specimen per task;
:mod:`~pedopt.population.summary` writes ``population.csv`` and its statistics.
"""
