"""One simulation stepped from Python, tick by tick."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

import diffsim_env._core as _core
from diffsim_env.problem import ProblemLike, load_problem


class Simulator:
    """One episode of a problem, advanced one tick at a time.

    Args:
        problem: a bundled name, a YAML path, a dict or a :class:`~diffsim_env.Problem`.
        seed: seed of the random stream (slip, encoder and measurement noise); the same seed
            gives the same episode, bit for bit. ``None`` draws one.
        log: keep every tick's record for :meth:`log`.

    Example::

        sim = Simulator("empty", seed=1)
        rec = sim.tick()                 # the controller drives; rec is a dict of signals
        rec = sim.tick((20.0, 10.0))     # these wheel speeds (rad/s) replace the controller
        metrics = sim.run()              # to the end
    """

    def __init__(self, problem: ProblemLike = "empty", seed: int | None = None, log: bool = True):
        self.base_problem = load_problem(problem)
        self._log = bool(log)
        self._sim = _core.Sim(self.base_problem, seed, self._log)
        self._start_history()

    def _start_history(self) -> None:
        # Pickling replays the episode: the seed and gains at its start, then every call that
        # changed it, in order ("t": a tick with its command, "g": new gains, "r": run).
        # The simulation is deterministic, so the replay is the same state bit for bit.
        self._history: list[tuple[Any, ...]] = []
        self._start = (self._sim.seed, list(self._sim.gains))

    def reset(self, seed: int | None = None) -> None:
        """Back to tick 0 with a new seed (``None``: random); the gains are kept."""
        self._sim.reset(seed)
        self._start_history()

    def __getstate__(self) -> dict[str, Any]:
        """Picklable (and ``copy.deepcopy``-able) mid-episode: the copy continues the same
        episode bit for bit. Its state is the seed, the gains and the calls since the last
        reset, replayed on unpickling (about 0.1 us a tick)."""
        return {
            "problem": self.base_problem,
            "log": self._log,
            "start": self._start,
            "history": list(self._history),
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.base_problem = state["problem"]
        self._log = state["log"]
        seed, gains = state["start"]
        self._sim = _core.Sim(self.base_problem, seed, self._log)
        self._sim.set_gains(gains)
        self._start_history()
        for call in state["history"]:
            if call[0] == "t":
                self.tick(call[1], call[2])
            elif call[0] == "g":
                self.set_gains(call[1])
            else:
                self.run()

    def tick(
        self, wheel_cmd: Sequence[float] | None = None, residual: bool = False
    ) -> dict[str, float]:
        """Advance one tick and return its record (the signals of :func:`diffsim_env.signals`).

        ``wheel_cmd=(u_r, u_l)`` in rad/s replaces the controller for this tick (clipped to
        ``max_wheel_speed``); with ``residual=True`` it is added to the controller's command.
        """
        rec = self._sim.tick(wheel_cmd, residual)
        cmd = None if wheel_cmd is None else tuple(float(v) for v in wheel_cmd)
        self._history.append(("t", cmd, bool(residual)))
        return rec

    def run(self) -> dict[str, float]:
        """Run with the controller to the end; returns :meth:`metrics`."""
        out = self._sim.run()
        self._history.append(("r",))
        return out

    def set_gains(self, gains: Sequence[float]) -> None:
        """Use ``[kx, ky, ktheta, kp_r, kp_l, ki_r, ki_l]`` from the next tick on."""
        self._sim.set_gains(gains)
        self._history.append(("g", [float(g) for g in gains]))

    def log(self) -> dict[str, np.ndarray]:
        """Every signal of every tick so far: a dict of 1-D float64 arrays."""
        return self._sim.log()

    def metrics(self) -> dict[str, float]:
        """``tracking_cost``, ``rms_pos``, ``rms_heading``, ``final_error``, ``collided``,
        ``ticks`` of the ticks run so far."""
        return self._sim.metrics()

    @property
    def problem(self) -> _core.Problem:
        """The problem of the current episode: ``base_problem``, or the task its seed draws
        when the problem has a ``randomize:`` section."""
        return self._sim.problem

    @property
    def t(self) -> float:
        """Time of the next tick (s)."""
        return self._sim.t

    @property
    def k(self) -> int:
        """Index of the next tick (ticks taken so far)."""
        return self._sim.k

    @property
    def done(self) -> bool:
        """Whether all ``round(sim_time/dt) + 1`` ticks have run."""
        return self._sim.done

    @property
    def pose(self) -> tuple[float, float, float]:
        """True pose ``(x, y, theta)``."""
        return self._sim.pose

    @property
    def estimate(self) -> tuple[float, float, float]:
        """The pose the controller used at the last tick."""
        return self._sim.estimate

    @property
    def mpc_prediction(self) -> np.ndarray:
        """MPC's predicted poses ``(x, y, theta)`` after 1..N ticks, from its last used solve
        (shape ``(N, 3)``; ``(0, 3)`` with the geometric law and before the first tick)."""
        return self._sim.mpc_prediction

    @property
    def reference(self) -> dict[str, float]:
        """The reference sample of the next tick."""
        return self._sim.reference

    @property
    def gains(self) -> list[float]:
        """The current gains."""
        return list(self._sim.gains)

    @property
    def seed(self) -> int:
        """The seed of the current episode."""
        return self._sim.seed

    @property
    def n_ticks(self) -> int:
        """Ticks in an episode."""
        return self._sim.n_ticks
