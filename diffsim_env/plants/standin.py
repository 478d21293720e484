"""A stand-in robot for the example plant: a differential-drive robot written apart from
diffsim's own model (NumPy and the standard library only), whose structure can differ from it.

With every setting off it is diffsim's robot (``src/model/robot.rs``) and sensors
(``src/model/estimator.rs``), per wheel and per tick of ``time_step`` ``dt``:

1. the command is clipped to ``+-max_wheel_speed``;
2. first-order motor lag ``u <- alpha u + (1 - alpha) cmd``, ``alpha = exp(-dt / tau)``
   (``alpha = 0`` when ``tau < 1e-3``); ``u`` is the motor output;
3. multiplicative slip ``u_eff = u (1 - eps)``, ``eps ~ U[-slip, slip]`` per wheel;
4. unicycle kinematics ``v = r (u_eff,r + u_eff,l) / 2``, ``omega = r (u_eff,r - u_eff,l) / L``,
   ``x += v cos(th) dt``, ``y += v sin(th) dt`` with the heading before the update,
   ``th <- wrap(th + omega dt)`` in ``[-pi, pi)``.

The sensors read the state the last tick left (what the next tick's controller sees): the
encoders the motor output before slip, ``u_hat = u + N(0, (enc_angle_noise / dt)^2)``, and the
pose sensor the true pose plus ``N(0, noise_pos^2)`` per axis and ``N(0, noise_angle^2)`` on
the heading (wrapped). The noise is the problem's ``sensors:`` section where it has one, else
its estimator's values, as in diffsim.

The structural settings, each off by default (see :class:`StandinRobot`): an actuation delay,
a second-order motor, a deadzone, speed-dependent slip, asymmetric wheels, a pose sensor at a
lower rate and/or with latency.

The interface is ros2_control's hardware split: :meth:`StandinRobot.read` returns the
readings of the current tick, :meth:`StandinRobot.write` sends the wheel commands and advances
the robot one tick.
"""

from __future__ import annotations

import math
import os
from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

#: Time constants below this are no lag (as in diffsim).
MIN_TIME_CONSTANT = 1e-3
#: The largest slip half-width speed-dependent slip reaches (the schema's bound on slip).
MAX_SLIP = 0.999
#: The longest actuation delay and pose latency, in ms.
MAX_DELAY_MS = 10_000.0
#: The highest second-order motor natural frequency, in Hz.
MAX_MOTOR_HZ = 10_000.0

Readings = tuple[tuple[float, float], tuple[float, float, float] | None]


def wrap_angle(a: float) -> float:
    """``a`` wrapped to ``[-pi, pi)``."""
    if -math.pi <= a < math.pi:
        return a
    w = math.fmod(a + math.pi, 2.0 * math.pi)
    if w < 0.0:
        w += 2.0 * math.pi
    w -= math.pi
    return w - 2.0 * math.pi if w >= math.pi else w


def ticks_of(ms: float, dt: float) -> int:
    """Whole ticks of ``ms`` milliseconds at a time step of ``dt`` seconds: rounded to the
    nearest, halves up (15 ms at 10 ms ticks: 2 ticks; 4 ms: 0 ticks, no delay)."""
    return math.floor(ms * 1e-3 / dt + 0.5 + 1e-9)


def _number(arg: str, value: Any) -> float:
    """``value`` as a float, or a ``TypeError``/``ValueError`` naming ``arg``."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise TypeError(f"{arg}: expected a number, got {type(value).__name__}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{arg}: must be finite, got {v}")
    return v


def _in(arg: str, value: Any, lo: float, hi: float) -> float:
    v = _number(arg, value)
    if not lo <= v <= hi:
        raise ValueError(f"{arg}: must be in [{lo:g}, {hi:g}], got {v:g}")
    return v


def _pair(arg: str, value: Any) -> tuple[Any, Any]:
    if isinstance(value, str | bytes) or not isinstance(value, Sequence | np.ndarray):
        raise TypeError(f"{arg}: expected two numbers, got {type(value).__name__}")
    if len(value) != 2:
        raise ValueError(f"{arg}: expected two numbers, got {len(value)}")
    return value[0], value[1]


def _problem_dict(problem: Any) -> dict[str, Any]:
    """A problem's dict: a dict as it is, anything else (a bundled name, a path, a
    ``Problem``) through ``diffsim_env.load_problem`` (its configuration only)."""
    if isinstance(problem, Mapping):
        return dict(problem)
    if not isinstance(problem, str | os.PathLike) and not hasattr(problem, "to_dict"):
        raise TypeError(
            "problem: expected a problem dict, a bundled name, a path or a Problem, got "
            f"{type(problem).__name__}"
        )
    from diffsim_env.problem import load_problem

    return load_problem(problem).to_dict()


def _field(d: Mapping[str, Any], path: str) -> Any:
    cur: Any = d
    for key in path.split("."):
        if not isinstance(cur, Mapping) or key not in cur:
            raise ValueError(f"problem: missing {path}")
        cur = cur[key]
    return cur


class _Motor2:
    """A second-order motor per wheel, ``u'' = w^2 (cmd - u) - 2 zeta w u'``, discretized
    exactly for a command held over the tick (zero-order hold): unit gain, overshoot
    ``exp(-zeta pi / sqrt(1 - zeta^2))`` on a step for ``zeta < 1``."""

    def __init__(self, freq_hz: float, damping: float, dt: float):
        w = 2.0 * math.pi * freq_hz
        m = np.zeros((3, 3))
        m[0, 1] = 1.0
        m[1, 0] = -w * w
        m[1, 1] = -2.0 * damping * w
        m[1, 2] = w * w
        e = _expm(m * dt)
        self.ad = e[:2, :2].copy()
        self.bd = e[:2, 2].copy()

    def step(self, s: list[float], cmd: float) -> None:
        """Advance the state ``s = [u, u']`` one tick in place."""
        a, b = self.ad, self.bd
        u, du = s
        s[0] = float(a[0, 0] * u + a[0, 1] * du + b[0] * cmd)
        s[1] = float(a[1, 0] * u + a[1, 1] * du + b[1] * cmd)


def _expm(m: np.ndarray) -> np.ndarray:
    """The matrix exponential by scaling and squaring of a Taylor series."""
    norm = float(np.abs(m).sum(axis=1).max())
    s = max(0, math.ceil(math.log2(norm)) + 1) if norm > 0 else 0
    a = m / (2.0**s)
    out = np.eye(len(m))
    term = np.eye(len(m))
    for i in range(1, 20):
        term = term @ a / i
        out = out + term
    for _ in range(s):
        out = out @ out
    return out


class StandinRobot:
    """A differential-drive robot standing in for hardware, built from a problem's
    ``robot:`` and sensor noise, with structural settings each off by default.

    Args:
        problem: a problem dict (``diffsim_env.load_problem(x).to_dict()``), a bundled name, a
            path or a ``Problem``. Read from it: ``time_step``, ``start`` (the robot's starting
            pose; heading 0 when not given), ``robot.wheel_radius, base_diameter,
            max_wheel_speed, time_constant, slip_r, slip_l``, and the true sensor noise
            ``sensors.*`` (each absent field: ``estimator.noise_pos, noise_angle,
            enc_angle_noise``). A problem with a ``randomize:`` section is refused (one robot:
            draw a task first, ``Problem.episode(seed)``).
        seed: the seed of the robot's own ``numpy.random.Generator`` (slip and sensor noise);
            ``None`` draws one.
        delay_ms: actuation delay: a command written at tick ``k`` is applied at tick ``k + N``
            (zero wheel commands before), ``N = delay_ticks`` the delay in whole ticks, rounded
            to the nearest, halves up (:func:`ticks_of`). In ``[0, 10000]``.
        motor: ``(freq_hz, damping)``: a second-order motor (natural frequency in Hz, damping
            ratio) instead of the first-order lag, discretized exactly with the command held
            over the tick; its output may overshoot ``max_wheel_speed`` (the command is
            clipped, not the output). ``freq_hz`` in ``(0, 10000]``, ``damping`` > 0.
        deadzone: a fraction of ``max_wheel_speed`` in ``[0, 1)``: a clipped command smaller
            than it in magnitude gives 0.
        slip_per_speed: speed-dependent slip, per rad/s: each wheel's slip half-width is
            ``slip + slip_per_speed * |u|`` (``u`` its motor output), at most 0.999.
        wheel_scale: ``(right, left)`` factors on the wheel radius (asymmetric wheels), > 0:
            ``v = r (s_r u_r + s_l u_l) / 2``, ``omega = r (s_r u_r - s_l u_l) / L``.
        pose_rate_hz: the pose sensor's rate, in ``(0, 1 / dt]``: a sample at every
            ``t = j / rate``, taken at the first tick at or after it (20 Hz at 100 Hz ticks:
            ticks 0, 5, 10, ...; 30 Hz: 0, 4, 7, 10, ...); between samples the measurement
            is ``None``. ``None``: every tick.
        pose_latency_ms: the pose sensor's latency, rounded to whole ticks as ``delay_ms``
            (``latency_ticks``): the measurement read at tick ``k`` is of the true pose of
            tick ``k - N``, sampled then (with ``pose_rate_hz``: ``k - N`` a sample tick);
            ``None`` before tick ``N``.

    Raises ``TypeError`` or ``ValueError`` naming the argument (``delay_ms: must be in [0,
    10000], got -1``) or the problem's field (``problem: robot.wheel_radius must be > 0``).
    """

    def __init__(
        self,
        problem: Any,
        seed: int | None = 0,
        *,
        delay_ms: float = 0.0,
        motor: tuple[float, float] | None = None,
        deadzone: float = 0.0,
        slip_per_speed: float = 0.0,
        wheel_scale: tuple[float, float] = (1.0, 1.0),
        pose_rate_hz: float | None = None,
        pose_latency_ms: float = 0.0,
    ):
        d = _problem_dict(problem)
        if d.get("randomize"):
            raise ValueError(
                "problem: has a randomize: section; the stand-in is one robot (draw a task "
                "first: Problem.episode(seed))"
            )
        self._read_problem(d)
        dt = self.dt
        self.delay_ms = _in("delay_ms", delay_ms, 0.0, MAX_DELAY_MS)
        self.delay_ticks = ticks_of(self.delay_ms, dt)
        self.pose_latency_ms = _in("pose_latency_ms", pose_latency_ms, 0.0, MAX_DELAY_MS)
        self.latency_ticks = ticks_of(self.pose_latency_ms, dt)
        self.deadzone = _number("deadzone", deadzone)
        if not 0.0 <= self.deadzone < 1.0:
            raise ValueError(f"deadzone: must be in [0, 1) (of max_wheel_speed), got {deadzone}")
        self.slip_per_speed = _number("slip_per_speed", slip_per_speed)
        if self.slip_per_speed < 0.0:
            raise ValueError(f"slip_per_speed: must be >= 0, got {slip_per_speed}")
        sr, sl = _pair("wheel_scale", wheel_scale)
        self.wheel_scale = (_number("wheel_scale", sr), _number("wheel_scale", sl))
        if min(self.wheel_scale) <= 0.0:
            raise ValueError(f"wheel_scale: must be > 0, got {self.wheel_scale}")
        self.motor: tuple[float, float] | None = None
        self._motor2: _Motor2 | None = None
        if motor is not None:
            f, z = _pair("motor", motor)
            f = _number("motor", f)
            if not 0.0 < f <= MAX_MOTOR_HZ:
                raise ValueError(
                    f"motor: the natural frequency must be in (0, {MAX_MOTOR_HZ:g}] Hz, got {f:g}"
                )
            z = _number("motor", z)
            if z <= 0.0:
                raise ValueError(f"motor: the damping must be > 0, got {z}")
            self.motor = (f, z)
            self._motor2 = _Motor2(f, z, dt)
        self.pose_rate_hz: float | None = None
        if pose_rate_hz is not None:
            rate = _number("pose_rate_hz", pose_rate_hz)
            if not 0.0 < rate <= 1.0 / dt * (1 + 1e-12):
                raise ValueError(
                    f"pose_rate_hz: must be in (0, {1.0 / dt:g}] Hz (the tick rate, 1 / "
                    f"time_step), got {rate:g}"
                )
            self.pose_rate_hz = rate
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int | np.integer)):
            raise TypeError(f"seed: expected an int or None, got {type(seed).__name__}")
        if seed is not None and seed < 0:
            raise ValueError(f"seed: must be >= 0, got {seed}")
        self.seed = seed
        self._rng = np.random.default_rng(seed)
        self._r_over_l = self.wheel_radius / self.base_diameter
        self._alpha = (
            0.0 if self.time_constant < MIN_TIME_CONSTANT else math.exp(-dt / self.time_constant)
        )
        self._beta = 1.0 - self._alpha
        self._k = 0
        self._pose = self.start
        # Motor state per wheel: [u, u'] (u' only for the second-order motor).
        self._mr = [0.0, 0.0]
        self._ml = [0.0, 0.0]
        self._queue: deque[tuple[float, float]] = deque(
            [(0.0, 0.0)] * self.delay_ticks, maxlen=self.delay_ticks + 1
        )
        self._past: deque[tuple[float, float, float]] = deque(maxlen=self.latency_ticks + 1)
        self._sense()

    def _read_problem(self, d: Mapping[str, Any]) -> None:
        def positive(path: str) -> float:
            v = _number(f"problem: {path}", _field(d, path))
            if v <= 0.0:
                raise ValueError(f"problem: {path} must be > 0, got {v}")
            return v

        def at_least_zero(path: str, value: Any, hi: float = math.inf) -> float:
            v = _number(f"problem: {path}", value)
            if not 0.0 <= v < hi:
                raise ValueError(f"problem: {path} must be in [0, {hi:g}), got {v}")
            return v

        self.dt = positive("time_step")
        self.wheel_radius = positive("robot.wheel_radius")
        self.base_diameter = positive("robot.base_diameter")
        self.max_wheel_speed = positive("robot.max_wheel_speed")
        self.time_constant = at_least_zero("robot.time_constant", _field(d, "robot.time_constant"))
        self.slip = (
            at_least_zero("robot.slip_r", _field(d, "robot.slip_r"), 1.0),
            at_least_zero("robot.slip_l", _field(d, "robot.slip_l"), 1.0),
        )
        sensors = d.get("sensors") or {}
        noise = {}
        for name in ("enc_angle_noise", "noise_pos", "noise_angle"):
            if sensors.get(name) is not None:
                noise[name] = at_least_zero(f"sensors.{name}", sensors[name])
            else:
                noise[name] = at_least_zero(f"estimator.{name}", _field(d, f"estimator.{name}"))
        #: The true sensor noise (standard deviations).
        self.noise = noise
        self._enc_std = noise["enc_angle_noise"] / self.dt
        start = list(_field(d, "start"))
        if len(start) not in (2, 3):
            raise ValueError(f"problem: start must be [x, y] or [x, y, heading], got {start}")
        x, y = (_number("problem: start", v) for v in start[:2])
        th = _number("problem: start", start[2]) if len(start) == 3 else 0.0
        self.start = (x, y, th)

    # -- the hardware interface

    def read(self) -> Readings:
        """The readings of the current tick: ``((ur_hat, ul_hat), measurement)``, the encoder
        speeds in rad/s (the motor outputs the last tick left, plus noise) and the pose
        measurement ``(x, y, theta)``, or ``None`` on a tick without one. Reading twice in a
        tick gives the same readings (they are drawn when the tick begins)."""
        return self._readings

    def write(self, ur_cmd: float, ul_cmd: float) -> None:
        """Send the wheel commands (rad/s) and advance the robot one tick."""
        cmd = (_number("ur_cmd", ur_cmd), _number("ul_cmd", ul_cmd))
        if self.delay_ticks:
            self._queue.append(cmd)
            cmd = self._queue.popleft()
        m = self.max_wheel_speed
        cr, cl = (min(max(c, -m), m) for c in cmd)
        if self.deadzone > 0.0:
            band = self.deadzone * m
            cr = 0.0 if abs(cr) < band else cr
            cl = 0.0 if abs(cl) < band else cl
        if self._motor2 is None:
            self._mr[0] = self._mr[0] * self._alpha + cr * self._beta
            self._ml[0] = self._ml[0] * self._alpha + cl * self._beta
        else:
            self._motor2.step(self._mr, cr)
            self._motor2.step(self._ml, cl)
        ur, ul = self._mr[0], self._ml[0]
        xi = self._rng.uniform(-1.0, 1.0, 2)
        slip_r, slip_l = self.slip
        if self.slip_per_speed > 0.0:
            slip_r = min(slip_r + self.slip_per_speed * abs(ur), MAX_SLIP)
            slip_l = min(slip_l + self.slip_per_speed * abs(ul), MAX_SLIP)
        # r_w u_w = r (s_w u_w): the scale on the slipped speed (a factor 1 is exact), then
        # diffsim's own arithmetic.
        sr = ur * (1.0 - slip_r * float(xi[0])) * self.wheel_scale[0]
        sl = ul * (1.0 - slip_l * float(xi[1])) * self.wheel_scale[1]
        v = (sr + sl) * self.wheel_radius * 0.5
        omega = (sr - sl) * self._r_over_l
        x, y, th = self._pose
        dt = self.dt
        self._pose = (
            x + v * math.cos(th) * dt,
            y + v * math.sin(th) * dt,
            wrap_angle(th + omega * dt),
        )
        self._body = (v, omega)
        self._k += 1
        self._sense()

    def _sense(self) -> None:
        """Draw the readings of the tick that begins (five normals, always)."""
        n = self._rng.standard_normal(5)
        enc = (
            self._mr[0] + self._enc_std * float(n[0]),
            self._ml[0] + self._enc_std * float(n[1]),
        )
        self._past.append(self._pose)
        meas = None
        j = self._k - self.latency_ticks  # the tick the measurement was taken at
        if j >= 0 and self._samples_at(j):
            x, y, th = self._past[0]
            meas = (
                x + self.noise["noise_pos"] * float(n[2]),
                y + self.noise["noise_pos"] * float(n[3]),
                wrap_angle(th + self.noise["noise_angle"] * float(n[4])),
            )
        self._readings: Readings = (enc, meas)

    def _samples_at(self, k: int) -> bool:
        """Whether the pose sensor takes a sample at tick ``k``."""
        if self.pose_rate_hz is None or k == 0:
            return True
        per_tick = self.dt * self.pose_rate_hz  # samples per tick, <= 1
        return math.floor(k * per_tick + 1e-9) > math.floor((k - 1) * per_tick + 1e-9)

    # -- the truth (what a real robot does not tell)

    @property
    def pose(self) -> tuple[float, float, float]:
        """The true pose ``(x, y, theta)``."""
        return self._pose

    @property
    def wheels(self) -> tuple[float, float]:
        """The true motor outputs ``(ur, ul)`` in rad/s (before slip)."""
        return (self._mr[0], self._ml[0])

    @property
    def body_speed(self) -> tuple[float, float]:
        """``(v, omega)`` the last tick achieved (after slip); ``(0, 0)`` before the first."""
        return getattr(self, "_body", (0.0, 0.0))

    @property
    def k(self) -> int:
        """Ticks written so far."""
        return self._k

    @property
    def t(self) -> float:
        """The time of the current tick, ``k * dt``."""
        return self._k * self.dt

    def __repr__(self) -> str:
        on = []
        if self.delay_ticks:
            on.append(f"delay {self.delay_ticks} ticks")
        if self.motor:
            on.append(f"motor {self.motor[0]:g} Hz, damping {self.motor[1]:g}")
        if self.deadzone:
            on.append(f"deadzone {self.deadzone:g}")
        if self.slip_per_speed:
            on.append(f"slip +{self.slip_per_speed:g}/(rad/s)")
        if self.wheel_scale != (1.0, 1.0):
            on.append(f"wheel scale {self.wheel_scale[0]:g}/{self.wheel_scale[1]:g}")
        if self.pose_rate_hz is not None:
            on.append(f"pose {self.pose_rate_hz:g} Hz")
        if self.latency_ticks:
            on.append(f"pose latency {self.latency_ticks} ticks")
        return f"StandinRobot({', '.join(on) or 'as diffsim'})"


__all__ = ["MAX_DELAY_MS", "StandinRobot", "ticks_of", "wrap_angle"]
