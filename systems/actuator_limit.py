"""The torque-limited actuators of Eq. (2): tau_i = T_i sat(u_i / T_i).

Drake's C++ Saturation (no Python call per evaluation); input "u" is the commanded
torque, output "y" the applied torque. Ideal actuators are no block at all: the
controller drives the plant, whose own effort limits are then lifted.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.primitives import Saturation


def make_actuator_limit(limits):
    """Eq. (2) at `limits` (one number > 0 per joint, N m)."""
    limits = np.asarray(limits, dtype=float)
    if limits.ndim != 1 or not limits.size or np.any(~np.isfinite(limits)) or np.any(limits <= 0):
        raise ValueError(f"torque limits must be numbers > 0 N m, one per joint, got {limits.tolist()}")
    system = Saturation(-limits, limits)  # Eq. (2)
    system.set_name("actuator_limit")
    return system
