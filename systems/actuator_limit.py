"""The torque-limited actuators of Eq. (2): tau_i = T_i sat(u_i / T_i).

Drake's C++ Saturation (no Python call per evaluation); input "u" is the commanded
torque, output "y" the applied torque. Ideal actuators are no block at all: the
controller drives the plant, whose own effort limits are then lifted.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.primitives import Saturation


def make_actuator_limit(limits):
    """Eq. (2) at `limits` (3 numbers > 0, N m)."""
    limits = np.asarray(limits, dtype=float)
    if limits.shape != (3,) or np.any(~np.isfinite(limits)) or np.any(limits <= 0):
        raise ValueError(f"torque limits must be 3 numbers > 0 N m, got {limits.tolist()}")
    system = Saturation(-limits, limits)  # Eq. (2)
    system.set_name("actuator_limit")
    return system
