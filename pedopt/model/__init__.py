"""The multi-body segment model: inertial data, joints, skin and decision variables."""

from pedopt.model.segment import SegmentModel, load_segment
from pedopt.model.space import Characteristics, ParameterSpace

__all__ = ["Characteristics", "ParameterSpace", "SegmentModel", "load_segment"]
