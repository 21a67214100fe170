"""The project's own stop conditions, raised from inside a simulation."""


class SimulationStopped(RuntimeError):
    """A run stopped by a condition of this project: divergence (|qdot| too large), a
    singular configuration, a Ref. [17] target outside the workspace, or a step budget.
    Anything else raised while simulating is a bug and surfaces as itself."""


class EngineError(RuntimeError):
    """The Dask engine could not do the work: a cluster that did not start, a scheduler
    that went away, a worker that died (one line naming the cause)."""


class UserCodeError(SimulationStopped):
    """A user's controller raised (on import, in its factory or while the loop ran), said in
    one line with the user's file and line (bounded_force.user_code). Bad input: exit 2.
    `original` keeps the exception for --traceback."""

    def __init__(self, text: str, original: BaseException | None = None):
        super().__init__(text)
        self.original = original


class MachineRefused(RuntimeError):
    """The machine refused the work (a full disk, a read-only file system): one line, exit 1."""


class LinkError(RuntimeError):
    """The robot link could not run: a bus that cannot be reached, a node that did not start
    or ended early, a robot that no controller answered (one line, exit 1)."""
