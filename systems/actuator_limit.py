"""The actuators between controller and plant: tau_i = T_i sat(u_i / T_i) (Eq. 2), or ideal.

Both are Drake's C++ primitives (no Python call per evaluation); input "u" is the
commanded torque, output "y" the applied torque.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.primitives import PassThrough, Saturation

ACTUATOR_MODES = ("clipped", "ideal")


def make_actuators(mode: str, limits):
    """'clipped': Eq. (2) at `limits`; 'ideal': the commanded torque applied unclipped."""
    limits = np.asarray(limits, dtype=float)
    if mode not in ACTUATOR_MODES:
        raise ValueError(f"actuators must be one of {', '.join(ACTUATOR_MODES)}; got {mode!r}")
    if limits.shape != (3,) or np.any(~np.isfinite(limits)) or np.any(limits <= 0):
        raise ValueError(f"torque limits must be 3 numbers > 0 N m, got {limits.tolist()}")
    system = Saturation(-limits, limits) if mode == "clipped" else PassThrough(3)
    system.set_name(f"actuators_{mode}")
    return system
