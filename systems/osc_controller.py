"""`osc`: the shared explicit-force law, clipped per joint as robosuite's OSC does,

    tau = sat_T(tau*)       (per joint: np.clip(tau*, -T, T))

The controller commands tau* itself and the station's torque-limited actuators (Eq. 2, the
same Saturation every controller meets) apply sat_T: so the commanded torque may exceed T
and the applied one may not. Anti-windup by conditional integration: the force integral
stops while any joint of tau* is beyond its limit.
"""

from __future__ import annotations

from bounded_force.systems.explicit_force import ExplicitForceController


class ClippedOscController(ExplicitForceController):
    def command(self, tau_star, g_hat, JMinv, inside):
        return tau_star, inside


def make_osc(scenario, robot):
    """The registry's factory: the scenario's osc gains."""
    return ClippedOscController(scenario.osc, scenario=scenario, robot=robot, name="osc")


make_osc.title = "clipped OSC"
make_osc.paper_actuators = "clipped"
