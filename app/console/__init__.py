"""The browser console (viser): robots, constraint shapes coloured by state, master gizmos,
force arrows, tracking errors, live plots and a control panel, over one control loop."""

from .console import Console
from .masters import ARROW_M_PER_N

__all__ = ["ARROW_M_PER_N", "Console"]
