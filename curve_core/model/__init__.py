"""The CURVE model, one module per stage of the paper's pipeline (see docs/model.md)."""

from curve_core.model.curve import CurveModel
from curve_core.model.outputs import CurveOutput, FrameEncoding, Prediction

__all__ = ["CurveModel", "CurveOutput", "FrameEncoding", "Prediction"]
