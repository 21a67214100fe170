"""The link's messages through Drake's own Panda driver systems (docs/link.md), for any n.

    robot: PandaStatusSender    (q, qdot, the torque commanded and applied) -> lcmt_panda_status bytes
           PandaCommandReceiver lcmt_panda_command bytes -> the commanded torque
    node:  PandaStatusReceiver  lcmt_panda_status bytes -> q, qdot
           PandaCommandSender   the torque -> lcmt_panda_command bytes (utime: the status's)

Each system runs in a context of its own, its message ports served by Drake's C++ LCM
serializer. That serializer ends the process on bytes it cannot parse, so every received
message is first decoded by LCM's Python type, which raises instead: a message that fails it,
or whose sizes or numbers are wrong, is foreign (returned as None) and never reaches Drake.
lcmt_force_torque has no Drake system; it is filled here.
"""

from __future__ import annotations

import numpy as np


TESTED_DRAKE = "1.40 to 1.51"  # pyproject's bound: _Serializer_ is pydrake's, not public


def _serializer(message_type):
    """Drake's C++ serializer of `message_type` (what its Panda systems' message ports hold:
    pydrake's public PySerializer holds Python messages, which those C++ systems refuse)."""
    try:
        from pydrake.systems.lcm import _Serializer_

        return _Serializer_[message_type]()
    except (ImportError, KeyError, TypeError, RuntimeError) as err:
        from importlib.metadata import version

        from bounded_force.errors import LinkError

        raise LinkError(f"this Drake ({version('drake')}) has no C++ serializer of {message_type.__name__} for "
                        f"the robot link (pydrake.systems.lcm._Serializer_, tested with Drake {TESTED_DRAKE}): "
                        f"{err}") from None


def set_fixed(fixed, value) -> None:
    """A fixed vector input's new value, in place (half a FixValue's cost; its dependents are
    invalidated as by FixValue)."""
    fixed.GetMutableData().get_mutable_value().SetFromVector(value)


def _stamp_time(t_us: int) -> float:
    """The context time whose stamp is t_us: Drake's senders stamp utime = trunc(t 1e6), and
    t_us 1e-6 can fall just below t_us; half a microsecond more keeps the stamp exact."""
    return (t_us + 0.5) * 1e-6


def _checked(message_type, data: bytes):
    """LCM's Python decode of `data`, or None for bytes of another type or cut short."""
    try:
        return message_type.decode(data)
    except Exception:  # LCM raises ValueError for a foreign fingerprint, struct.error for a short one
        return None


def _finite(values, n: int) -> bool:
    v = np.asarray(values, dtype=float)
    return v.shape == (n,) and bool(np.all(np.isfinite(v)))


class RobotMessages:
    """The robot's side: status out, command in."""

    def __init__(self, n: int):
        from drake import lcmt_panda_command, lcmt_panda_status
        from pydrake.manipulation import PandaCommandReceiver, PandaControlMode, PandaStatusSender

        self.n = n
        self._command_type = lcmt_panda_command
        self._torque_mode = lcmt_panda_status.CONTROL_MODE_TORQUE
        self._status = PandaStatusSender(n)
        self._status_context = self._status.CreateDefaultContext()
        fixed = {self._status.get_input_port(port).get_name():  # the desired q, qdot, qddot and tau_ext: 0
                 self._status.get_input_port(port).FixValue(self._status_context, np.zeros(n))
                 for port in range(self._status.num_input_ports())}
        self._inputs = [fixed[name] for name in
                        ("position_measured", "velocity_measured", "torque_commanded", "torque_measured")]
        self._status_serializer = _serializer(lcmt_panda_status)
        self._command = PandaCommandReceiver(n, PandaControlMode.kTorque)
        self._command_context = self._command.CreateDefaultContext()
        self._command.get_position_measured_input_port().FixValue(self._command_context, np.zeros(n))
        self._command_serializer = _serializer(lcmt_panda_command)
        self._command_value = self._command_serializer.CreateDefaultValue()
        self._torque = self._command.get_commanded_torque_output_port()

    def status(self, t_us: int, q, qdot, torque_commanded, torque_applied) -> bytes:
        """lcmt_panda_status stamped t_us (the robot's time in us), from Drake's PandaStatusSender."""
        c = self._status_context
        c.SetTime(_stamp_time(t_us))
        for fixed, value in zip(self._inputs, (q, qdot, torque_commanded, torque_applied)):
            set_fixed(fixed, value)
        return self._status_serializer.Serialize(self._status.get_output_port().EvalAbstract(c))

    def command(self, data: bytes):
        """(utime, torque) of an lcmt_panda_command, through Drake's PandaCommandReceiver; None
        for a foreign message: another type, or not a torque command of n joints as
        drake-franka-driver takes it (control_mode_expected CONTROL_MODE_TORQUE, no positions
        or velocities, n finite torques). Drake's receiver ends the process on another control
        mode (a DRAKE_DEMAND): checked here first."""
        msg = _checked(self._command_type, data)
        if (msg is None or msg.control_mode_expected != self._torque_mode or msg.num_joint_position != 0
                or msg.num_joint_velocity != 0 or msg.num_joint_torque != self.n
                or not _finite(msg.joint_torque, self.n)):
            return None
        self._command_serializer.Deserialize(data, self._command_value)
        self._command.get_message_input_port().FixValue(self._command_context, self._command_value)
        return int(msg.utime), self._torque.Eval(self._command_context).copy()


class NodeMessages:
    """The node's side: status in, command out."""

    def __init__(self, n: int):
        from drake import lcmt_panda_command, lcmt_panda_status
        from pydrake.manipulation import PandaCommandSender, PandaControlMode, PandaStatusReceiver

        self.n = n
        self._status_type = lcmt_panda_status
        self._status = PandaStatusReceiver(n)
        self._status_context = self._status.CreateDefaultContext()
        self._status_serializer = _serializer(lcmt_panda_status)
        self._status_value = self._status_serializer.CreateDefaultValue()
        self._q = self._status.GetOutputPort("position_measured")
        self._v = self._status.GetOutputPort("velocity_measured")
        self._command = PandaCommandSender(n, PandaControlMode.kTorque)
        self._command_context = self._command.CreateDefaultContext()
        self._torque = self._command.get_input_port().FixValue(self._command_context, np.zeros(n))
        self._command_serializer = _serializer(lcmt_panda_command)

    def status(self, data: bytes):
        """(utime, q, qdot) of an lcmt_panda_status, through Drake's PandaStatusReceiver; None for
        a foreign message (another type, another n, numbers not finite)."""
        msg = _checked(self._status_type, data)
        if (msg is None or msg.num_joints != self.n or not _finite(msg.joint_position, self.n)
                or not _finite(msg.joint_velocity, self.n)):
            return None
        self._status_serializer.Deserialize(data, self._status_value)
        self._status.get_input_port().FixValue(self._status_context, self._status_value)
        return int(msg.utime), self._q.Eval(self._status_context), self._v.Eval(self._status_context)

    def command(self, utime: int, torque) -> bytes:
        """lcmt_panda_command of `torque`, stamped with the status's utime (PandaCommandSender)."""
        c = self._command_context
        c.SetTime(_stamp_time(utime))
        set_fixed(self._torque, torque)
        return self._command_serializer.Serialize(self._command.get_output_port().EvalAbstract(c))


def force_message(t_us: int, force, moment=(0.0, 0.0, 0.0)) -> bytes:
    """lcmt_force_torque of a force (N) and a moment (N m), stamped t_us."""
    from drake import lcmt_force_torque

    msg = lcmt_force_torque()
    msg.timestamp = t_us
    msg.fx, msg.fy, msg.fz = (float(f) for f in force)
    msg.tx, msg.ty, msg.tz = (float(t) for t in moment)
    return msg.encode()


def wrench_from(data: bytes):
    """(timestamp in us, [fx, fy, fz, tx, ty, tz]) of an lcmt_force_torque, or None for a foreign message."""
    from drake import lcmt_force_torque

    msg = _checked(lcmt_force_torque, data)
    if msg is None:
        return None
    wrench = np.array([msg.fx, msg.fy, msg.fz, msg.tx, msg.ty, msg.tz])
    return (int(msg.timestamp), wrench) if np.all(np.isfinite(wrench)) else None


def force_from(data: bytes):
    """(timestamp in us, the 3 forces) of an lcmt_force_torque, or None for a foreign message."""
    from drake import lcmt_force_torque

    msg = _checked(lcmt_force_torque, data)
    if msg is None:
        return None
    force = np.array([msg.fx, msg.fy, msg.fz])
    return (int(msg.timestamp), force) if np.all(np.isfinite(force)) else None
