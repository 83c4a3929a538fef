"""The calibrated limb in a lateral vehicle strike (issue 21).

Modules, one job each: :mod:`files` (the pedestrian and vehicle files), :mod:`model`
(bodies, joints, skin facets and vehicle pairs built from a calibration's export or
Table 4), :mod:`engine` (the planar multibody step and its force evaluation),
:mod:`injuries` (fracture criteria and events), :mod:`strike` (the standing start and
the run), :mod:`outputs` (tables and figures), :mod:`pipeline` (runs to files, for the
command) and :mod:`rigcheck` (the same limb on the bending rig, to compare with
``pedopt simulate``).
"""
