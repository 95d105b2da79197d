"""The iteration callback every iterative solver calls: callback(iteration, x, cost) -> stop.

iteration: 0 at the start point, then one more at every accepted step; x: the solver's own
unknowns there (a copy); cost: its objective (the estimator's `cost`, in its units). A True
return stops the solve: the solver returns that point with status not_converged and the message
STOPPED. Who calls it: newton.minimize and block_lm.minimize after each step; minpack.lm at
each residual evaluation that lowers the cost (MINPACK's loop runs in Fortran: its accepted
steps, and a finite-difference probe that happens to lower it); IPOPT through CasADi's
iteration_callback (ti_casadi), at each IPOPT iteration. The runner and benchmarks attach
Recorder to get the convergence curve (wall time, cost), as benchopt's callbacks do.
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np

Callback = Callable[[int, np.ndarray, float], bool]
STOPPED = "stopped by callback"


class Monitor:
    """One solve's view of an optional callback: numbers the iterations and remembers a stop."""

    def __init__(self, callback: Callback | None = None):
        self.callback = callback
        self.iteration = 0
        self.stopped = False

    def __bool__(self) -> bool:
        return self.callback is not None

    def __call__(self, x, cost: float) -> bool:
        """Report the point x of cost `cost`; True when the callback asks to stop."""
        if self.callback is None:
            return False
        stop = bool(self.callback(self.iteration, np.array(x, dtype=float), float(cost)))
        self.iteration += 1
        self.stopped = self.stopped or stop
        return stop


class Recorder:
    """A callback that records the convergence curve: wall time (s, from the first call or
    from start()) and cost at every call; it never stops the solve (stop_after: it stops after
    that many calls, for tests)."""

    def __init__(self, stop_after: int | None = None):
        self.t: list[float] = []
        self.cost: list[float] = []
        self.iterations: list[int] = []
        self.t0: float | None = None
        self.stop_after = stop_after
        self.overhead_s = 0.0  # time spent in the recorder's own bookkeeping

    def start(self) -> None:
        """Time zero: now (else the first call)."""
        self.t0 = time.perf_counter()

    def __call__(self, iteration: int, x: np.ndarray, cost: float) -> bool:
        now = time.perf_counter()
        if self.t0 is None:
            self.t0 = now
        self.t.append(now - self.t0)
        self.cost.append(float(cost))
        self.iterations.append(int(iteration))
        self.overhead_s += time.perf_counter() - now
        return self.stop_after is not None and len(self.cost) >= self.stop_after
