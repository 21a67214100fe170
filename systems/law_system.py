"""A controller's law as one Python call per evaluation, in a Diagram with Drake's own
Integrator and Demultiplexer (C++) around it.

The law is a function calc(t, measured_state, measured_force, xc, out) that writes its
output y (e.g. the commanded torque) into out[:k] and the derivative of its own state xc into
out[k:]. LawSystem evaluates it once per context, for both (one cache entry, its inputs read
once), and:

    continuous (period 0):  LawSystem --[y, xc_dot]--> Demultiplexer --y--> out
                                 ^                              |xc_dot
                                 +--------xc----- Integrator <--+
    sampled (period T > 0): every T, xc <- xc + T xc_dot (forward Euler) and y held; both are
                            discrete state, given out by state output ports (no Python per
                            evaluation at all).

Analysis linearizes it by central differences (app/commands/analyze.py), so it needs no
AutoDiffXd form.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Demultiplexer, Integrator


class LawSystem(LeafSystem):
    """Inputs state_measured (2n), force_measured (3) and, continuous, controller_state (s);
    output "terms" = [y (k), xc_dot (s)] (continuous) or the held y and xc (sampled)."""

    def __init__(self, *, calc, num_joints: int, output_size: int, xc0, period: float = 0.0,
                 time_varying: bool = False, reads_force: bool = True):
        """calc(t, state, force, xc, out): see the module. reads_force False: the force
        input is not read (the law computes the ideal sensor's itself); time_varying: the
        law reads t (a moving target)."""
        super().__init__()
        self._calc, self._k = calc, int(output_size)
        self.xc0 = np.asarray(xc0, dtype=float).copy()
        s = self._s = len(self.xc0)
        self.period = float(period)
        self._reads_force, self._time_varying = reads_force, time_varying
        self._state_in = self.DeclareVectorInputPort("state_measured", 2 * num_joints)
        self._force_in = self.DeclareVectorInputPort("force_measured", 3)
        self._no_force = np.zeros(3)
        self._buffer = np.zeros(self._k + s)
        if self.period == 0:
            self._xc_in = self.DeclareVectorInputPort("controller_state", s)
            tickets = {self._state_in.ticket(), self._xc_in.ticket()}
            if reads_force:
                tickets.add(self._force_in.ticket())
            if time_varying:
                tickets.add(self.time_ticket())
            self.DeclareVectorOutputPort("terms", self._k + s, self._output_terms, tickets)
        else:
            self._xc_group = self.DeclareDiscreteState(self.xc0)
            self._y_group = self.DeclareDiscreteState(np.zeros(self._k))
            self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._sample)
            self.DeclareStateOutputPort("y", self._y_group)
            self.DeclareStateOutputPort("xc", self._xc_group)

    def _force(self, context):
        return self._force_in.Eval(context) if self._reads_force else self._no_force

    def _output_terms(self, context, output):
        out = output.get_mutable_value()
        self._calc(context.get_time(), self._state_in.Eval(context), self._force(context),
                   self._xc_in.Eval(context), out)

    def _sample(self, context, discrete_state):
        xc = context.get_discrete_state(self._xc_group).value()
        buffer = self._buffer
        self._calc(context.get_time(), self._state_in.Eval(context), self._force(context), xc, buffer)
        discrete_state.get_mutable_vector(self._xc_group).SetFromVector(xc + self.period * buffer[self._k:])
        discrete_state.get_mutable_vector(self._y_group).SetFromVector(buffer[:self._k])

    def declare_output(self, name: str, size: int, calc, *, state_only: bool = False) -> None:
        """A further output, calc(context) -> vector: e.g. the GSF's theta_hat (its Python runs
        only where something reads the port). state_only: it reads the law's own state only
        (no feedthrough from the measurements)."""
        depends = {self._xc_in.ticket()} if self.period == 0 else {self.xd_ticket()}
        if not state_only:
            depends |= {self.all_input_ports_ticket(), self.time_ticket()}
        self.DeclareVectorOutputPort(name, size, lambda context, output: output.SetFromVector(calc(context)),
                                     depends)

    def controller_state(self, context) -> np.ndarray:
        """xc at this context (the law's own context: sampled; continuous: its input)."""
        if self.period == 0:
            return self._xc_in.Eval(context)
        return context.get_discrete_state(self._xc_group).value()


class LawDiagram(Diagram):
    """A LawSystem wired to its Integrator (continuous) and exported: inputs state_measured and
    force_measured; outputs `output_name` (y) and `state_name` (xc). A factory adds its own
    attributes (e.g. the GSF's adaptation) to this object."""

    def __init__(self, law: LawSystem, *, name: str, output_name: str, state_name: str, extra=None):
        """extra(builder, law, y_port) -> the port to export as output_name (e.g. ref17's
        PID after its set point); None: y itself."""
        super().__init__()
        builder = DiagramBuilder()
        self.law = builder.AddNamedSystem("law", law)
        if law.period == 0:
            k, s = law._k, law._s
            split = builder.AddNamedSystem("split", Demultiplexer([k, s]))
            integrator = builder.AddNamedSystem("integrator", Integrator(s))
            integrator.set_default_integral_value(law.xc0)
            builder.Connect(law.GetOutputPort("terms"), split.get_input_port())
            builder.Connect(split.get_output_port(1), integrator.get_input_port())
            builder.Connect(integrator.get_output_port(), law.GetInputPort("controller_state"))
            y, xc = split.get_output_port(0), integrator.get_output_port()
        else:
            y, xc = law.GetOutputPort("y"), law.GetOutputPort("xc")
        builder.ExportInput(law.GetInputPort("state_measured"), "state_measured")
        builder.ExportInput(law.GetInputPort("force_measured"), "force_measured")
        if extra is not None:
            y = extra(builder, law, y)
        builder.ExportOutput(y, output_name)
        builder.ExportOutput(xc, state_name)
        self._export_extra(builder, law)
        builder.BuildInto(self)
        self.set_name(name)

    def _export_extra(self, builder, law) -> None:
        """Exports the law's own further output ports (beyond its terms, y and xc)."""
        for i in range(law.num_output_ports()):
            port = law.get_output_port(i)
            if port.get_name() not in ("terms", "y", "xc"):
                builder.ExportOutput(port, port.get_name())

    def law_context(self, root_context):
        return self.law.GetMyContextFromRoot(root_context)

