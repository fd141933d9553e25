"""Controllers: the protocol every controller implements, and the paper's controllers.

A controller is an object with ``reset(context)`` and ``step(t, measurement) -> u`` (six
valve voltages [V]); the simulator never knows which one it runs (DESIGN.md section 2).
"""

from .controller import Controller, ControllerContext, Measurement
from .pd import JointPDController

__all__ = ["Controller", "ControllerContext", "JointPDController", "Measurement"]
