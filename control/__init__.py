"""The blind controller: pure math on joint angles and joint velocities (Tahara et al. 2010, Sec. III).

Nothing here imports ``sim`` or ``app``: the controller cannot see the object.
"""

from control.compiled import use_source_keyed_cache

use_source_keyed_cache()  # before any compiled function is defined
# ruff: noqa: E402 (the imports below define compiled functions: the cache folder must be set first)
from control.errors import BlindgraspError, DegenerateGraspError
from control.gains import Gains, Targets, Terms
from control.kinematics import FINGERS, HandKinematics, TipState
from control.law import BlindController, ControlOutput
from control.virtual_frame import VirtualFrame, virtual_frame, virtual_position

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
