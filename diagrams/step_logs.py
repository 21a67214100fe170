"""Per-step logs, folded chunk by chunk onto the log grid and into running peaks.

The loggers record at every integrator step (a periodic publish would cut the
error-controlled steps). After each chunk of simulated time the samples are resampled
onto the log_period grid, their peaks merged, and the loggers cleared, so memory does
not grow with the steps.
"""

from __future__ import annotations

import numpy as np

from bounded_force.errors import SimulationStopped
from bounded_force.metrics import TS

COMMAND = "torque_commanded"  # the controller's output: it must be finite at every step


def resample(t, t_raw, samples):
    """Linear interpolation of step samples (rows) onto the times t."""
    return np.column_stack([np.interp(t, t_raw, column) for column in samples.T])


class StepLogFolder:
    """Folds per-step logs, chunk by chunk, onto the log grid and into running peaks."""

    def __init__(self, loggers: dict, grid: np.ndarray, keep: bool, derive=None):
        """derive(chunk) -> {name: samples}: signals computed from the logged ones at the
        same step times (chunk: name -> (times, samples)), folded like logged ones."""
        self.loggers, self.grid, self.keep, self.derive = loggers, grid, keep, derive
        self.filled = 0  # grid points done
        self.carry = {}  # name -> (t, sample) of the previous chunk's last step
        self.out, self.peaks, self.kept = {}, {}, {}

    def fold(self, context, final: bool = False):
        chunk = {}
        for name, logger in self.loggers.items():
            log = logger.FindMutableLog(context)
            chunk[name] = (log.sample_times().copy(), log.data().T.copy())
            log.Clear()
        if self.derive is not None and chunk["state"][0].size:
            times = chunk["state"][0]
            chunk.update({name: (times, data) for name, data in self.derive(chunk).items()})
        upto = None
        for name, (times, data) in chunk.items():
            self.out.setdefault(name, None)
            self.peaks.setdefault(name, {"run": None, "ts": None})
            self.kept.setdefault(name, [])
            if times.size == 0:
                continue
            finite = np.all(np.isfinite(data), axis=1) if name == COMMAND else None
            if finite is not None and not finite.all():
                bad = times[np.argmin(finite)]  # the first non-finite step
                stop = SimulationStopped("the controller commanded a non-finite torque (inf or NaN), which "
                                         "Eq. (2) would have clipped to T silently")
                stop.t = float(bad)
                raise stop
            if self.keep:
                self.kept[name].append((times, data))
            self._peak(name, times, data)
            if name in self.carry:
                t_prev, d_prev = self.carry[name]
                times, data = np.concatenate([[t_prev], times]), np.vstack([d_prev, data])
            self.carry[name] = (times[-1], data[-1])
            if self.out[name] is None:
                self.out[name] = np.empty((len(self.grid), data.shape[1]))
            stop = len(self.grid) if final else int(np.searchsorted(self.grid, times[-1], side="right"))
            self.out[name][self.filled:stop] = resample(self.grid[self.filled:stop], times, data)
            upto = stop
        if upto is not None:
            self.filled = upto

    def _peak(self, name, times, data):
        def merge(old, new):
            return new if old is None else np.maximum(old, new)
        peaks = self.peaks[name]
        peaks["run"] = merge(peaks["run"], np.abs(data).max(axis=0))
        transient = times <= TS[1]
        if transient.any():
            peaks["ts"] = merge(peaks["ts"], np.abs(data[transient]).max(axis=0))

    def step_logs(self) -> dict:
        return {name: (np.concatenate([t for t, _ in pieces]), np.vstack([d for _, d in pieces]))
                for name, pieces in self.kept.items() if pieces}
