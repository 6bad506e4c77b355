"""The blind controller: pure math on joint angles and joint velocities (Tahara et al. 2010, Sec. III).

Nothing here imports ``sim`` or ``app``: the controller cannot see the object.
"""

from blindgrasp.control.errors import BlindgraspError, DegenerateGraspError
from blindgrasp.control.gains import Gains, Targets, Terms
from blindgrasp.control.kinematics import FINGERS, HandKinematics, TipState
from blindgrasp.control.law import BlindController, ControlOutput
from blindgrasp.control.virtual_frame import VirtualFrame, virtual_frame, virtual_position

__all__ = [
    "FINGERS",
    "BlindController",
    "BlindgraspError",
    "ControlOutput",
    "DegenerateGraspError",
    "Gains",
    "HandKinematics",
    "Targets",
    "Terms",
    "TipState",
    "VirtualFrame",
    "virtual_frame",
    "virtual_position",
]
