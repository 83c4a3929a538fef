"""The calibrated limb in a lateral vehicle strike (issue 21): files, engine, injuries.

Modules: :mod:`files` (the pedestrian and vehicle files), :mod:`model` (bodies, joints,
facets built from a calibration's export), :mod:`engine` (the planar multibody step),
:mod:`injuries` (fracture criteria and events), :mod:`strike` (one strike end to end).
"""
