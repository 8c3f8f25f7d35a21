"""Robot descriptions (generated URDFs with primitive visuals) and the Robot type.

``psm()`` and ``smartarm()`` build the two models of the paper's experiments;
``MODELS`` maps the scene files' model names to these factories; any other URDF is
declared with ``Robot.from_urdf``.
"""

from __future__ import annotations

from collections.abc import Callable

from .loading import RobotModelError
from .models import psm, smartarm
from .robot import Robot, RobotKinematics

__all__ = ["MODELS", "Robot", "RobotKinematics", "RobotModelError", "psm", "smartarm"]

MODELS: dict[str, Callable[..., Robot]] = {"psm": psm, "smartarm": smartarm}
"""Model name (as in scene files) -> factory ``f(name=..., base=None) -> Robot``."""
