"""pedopt: calibrate multi-body pedestrian lower-extremity models."""

__version__ = "0.1.0"
