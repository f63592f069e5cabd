"""Layer 1, the model: every input format read into one validated description.

``robot`` (model files, the :class:`RobotModel`), ``urdf`` (URDF in and out),
``frames`` (numeric link frames), ``motion`` (joint-space motion programs and their
sampling), ``study`` (parameter-study files).  Pure Python and numpy; nothing here
imports a later layer.
"""
from sdt_sym.model.robot import ModelError, RobotModel, bundled_models, load_model, parse_model

__all__ = ["ModelError", "RobotModel", "bundled_models", "load_model", "parse_model"]
