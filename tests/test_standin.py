"""The example plant's stand-in robot (``diffsim_env/plants/standin.py``): with every setting
off it is diffsim's robot and sensors (bit for bit, without slip and noise); each structural
setting shows its signature; bad settings are refused by name. Work is bounded in ticks."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import diffsim_env
from diffsim_env.identify import read_log
from diffsim_env.plants import example
from diffsim_env.plants.standin import StandinRobot, ticks_of, wrap_angle

DATA = Path(__file__).parent / "data"
NOISE = ("noise_pos", "noise_angle", "enc_angle_noise")


def problem(
    r: float = 0.02,
    base: float = 0.1,
    tau: float = 0.0,
    slip: float = 0.0,
    noise: float = 0.0,
    max_speed: float = 50.0,
) -> dict:
    """``empty`` with a chosen robot; no slip, no noise, no lag unless given."""
    d = diffsim_env.load_problem("empty").to_dict()
    d["robot"] |= {
        "wheel_radius": r,
        "base_diameter": base,
        "time_constant": tau,
        "slip_r": slip,
        "slip_l": slip,
        "max_wheel_speed": max_speed,
    }
    for k in NOISE:
        d["estimator"][k] = noise
    return d


def drive(robot: StandinRobot, cmds, n: int | None = None):
    """Readings before each write, and the pose after it: ``(encoders, measurements, poses)``
    (``cmds`` one pair for every tick, or a list)."""
    if isinstance(cmds, tuple):
        cmds = [cmds] * n
    enc, meas, poses = [], [], []
    for c in cmds:
        e, m = robot.read()
        enc.append(e)
        meas.append(m)
        robot.write(*c)
        poses.append(robot.pose)
    return np.array(enc), meas, np.array(poses)


def test_a_constant_command_gives_the_exact_arc():
    # v = 0.02 (30 + 20) / 2 = 0.5 m/s, omega = 0.02 (30 - 20) / 0.1 = 2 rad/s.
    rb = StandinRobot(problem())
    dt, n = rb.dt, 300
    enc, _, poses = drive(rb, (30.0, 20.0), n)
    assert np.array_equal(enc[1:], np.tile([30.0, 20.0], (n - 1, 1)))
    v, w = 0.5, 2.0
    assert rb.body_speed == pytest.approx((v, w), abs=1e-15)
    # Forward Euler with the heading before the update: p_n = v dt sum_{j<n} e^{i j phi},
    # phi = w dt, in closed form, on a circle of radius R = v dt / (2 sin(phi / 2)) ~ v / w
    # about R (sin(phi / 2), cos(phi / 2)).
    phi = w * dt
    k = np.arange(1, n + 1)
    x = v * dt * np.sin(k * phi / 2) * np.cos((k - 1) * phi / 2) / np.sin(phi / 2)
    y = v * dt * np.sin(k * phi / 2) * np.sin((k - 1) * phi / 2) / np.sin(phi / 2)
    th = (k * phi + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(poses[:, 0], x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(poses[:, 1], y, rtol=0, atol=1e-12)
    np.testing.assert_allclose(poses[:, 2], th, rtol=0, atol=1e-12)
    radius = v * dt / (2 * math.sin(phi / 2))
    assert abs(radius - v / w) < 1e-4
    centre = radius * np.array([math.sin(phi / 2), math.cos(phi / 2)])
    np.testing.assert_allclose(np.hypot(*(poses[:, :2] - centre).T), radius, atol=1e-12)
    assert np.all((-np.pi <= poses[:, 2]) & (poses[:, 2] < np.pi))


@pytest.mark.parametrize("name", ["empty", "ideal"])
def test_with_settings_off_it_is_diffsims_robot(name):
    """Without slip and noise (whose draws come from another generator), the simulator's own
    commands give its encoder readings exactly and its true poses to round-off (diffsim has
    its own ``sin_cos``, within an ulp of the C library's), tick by tick."""
    d = diffsim_env.load_problem(name).to_dict()
    d["robot"].update(slip_r=0.0, slip_l=0.0)
    for k in NOISE:
        d["estimator"][k] = 0.0
    d.pop("sensors", None)
    sim = diffsim_env.Simulator(d, seed=0)
    sim.run()
    log = sim.log()
    cmds = list(zip(log["ur_cmd"], log["ul_cmd"], strict=True))
    enc, meas, poses = drive(StandinRobot(d), cmds)
    assert np.array_equal(enc, np.column_stack([log["ur_hat"], log["ul_hat"]]))
    truth = np.column_stack([log["x"], log["y"], log["theta"]])
    np.testing.assert_allclose(poses, truth, rtol=0, atol=1e-12)
    # The measurement of tick k is the pose the last tick left.
    assert np.array_equal(np.array(meas[1:]), poses[:-1])


@pytest.mark.parametrize("name", ["empty", "feasible"])
def test_the_delay_is_diffsims_delay_ticks(name):
    """The stand-in's ``delay_ms=40`` (written apart) and diffsim's ``robot.delay_ticks: 4``
    at 10 ms ticks, slip and noise off: the simulator's own commands give its encoder readings
    exactly and its true poses to round-off."""
    d = diffsim_env.load_problem(name).to_dict()
    assert d["time_step"] == 0.01
    d["robot"].update(slip_r=0.0, slip_l=0.0)
    for k in NOISE:
        d["estimator"][k] = 0.0
    d.pop("sensors", None)
    late = {**d, "robot": {**d["robot"], "delay_ticks": 4}}
    sim = diffsim_env.Simulator(late, seed=0)
    sim.run()
    log = sim.log()
    cmds = list(zip(log["ur_cmd"], log["ul_cmd"], strict=True))
    # The motor stays at rest until the first command arrives (read one tick later).
    assert np.all(log["ur_hat"][:5] == 0.0) and np.any(log["ur_cmd"][:4] != 0.0)
    rb = StandinRobot(d, delay_ms=40)
    assert rb.delay_ticks == 4
    enc, _, poses = drive(rb, cmds)
    assert np.array_equal(enc, np.column_stack([log["ur_hat"], log["ul_hat"]]))
    truth = np.column_stack([log["x"], log["y"], log["theta"]])
    np.testing.assert_allclose(poses, truth, rtol=0, atol=1e-12)


@pytest.mark.parametrize(("tau", "zeta"), [(0.05, 0.3), (0.1, 0.7), (0.02, 1.6)])
def test_the_second_order_motor_is_diffsims_motor_damping(tau, zeta):
    """The stand-in's ``motor=(f, zeta)`` (written apart) and diffsim's
    ``robot.motor_damping: zeta`` with ``time_constant = 1 / (2 pi f)``, slip and noise off: on
    the simulator's own commands (a step, then the controller's) the motor outputs agree to
    round-off, and so do the poses."""
    d = diffsim_env.load_problem("feasible").to_dict()
    d["robot"].update(slip_r=0.0, slip_l=0.0, time_constant=tau, motor_damping=zeta)
    for k in NOISE:
        d["estimator"][k] = 0.0
    d.pop("sensors", None)
    sim = diffsim_env.Simulator(d, seed=0)
    for _ in range(80):
        sim.tick(wheel_cmd=(20.0, -10.0))
    sim.run()
    log = sim.log()
    cmds = list(zip(log["ur_cmd"], log["ul_cmd"], strict=True))
    assert np.all(np.asarray(cmds[:80]) == (20.0, -10.0))
    rb = StandinRobot(d, motor=(1.0 / (2.0 * math.pi * tau), zeta))
    wheels, poses = [], []
    for c in cmds:
        rb.write(*c)
        wheels.append(rb.wheels)
        poses.append(rb.pose)
    ours = np.column_stack([log["ur"], log["ul"]])
    scale = np.abs(ours).max()
    assert scale > 1.0
    np.testing.assert_allclose(np.asarray(wheels), ours, rtol=0, atol=1e-9 * scale)
    truth = np.column_stack([log["x"], log["y"], log["theta"]])
    np.testing.assert_allclose(np.asarray(poses), truth, rtol=0, atol=1e-9)
    # An underdamped motor overshoots the step (the first-order lag never does).
    if zeta < 1.0:
        assert ours[:80, 0].max() > 20.0


def test_a_name_a_path_or_a_problem_is_read_as_its_dict(tmp_path):
    p = diffsim_env.load_problem("empty")
    path = tmp_path / "p.yaml"
    path.write_text(p.to_yaml())
    for src in ("empty", path, p, p.to_dict()):
        rb = StandinRobot(src)
        assert (rb.dt, rb.wheel_radius, rb.slip) == (0.01, 0.016, (0.4, 0.5))
        assert rb.noise == {"enc_angle_noise": 0.01, "noise_pos": 0.0001, "noise_angle": 0.07}
    d = p.to_dict()
    d["sensors"] = {"noise_pos": 0.003}
    assert StandinRobot(d).noise["noise_pos"] == 0.003  # the true noise, where given
    d["start"] = [1.0, 2.0]
    assert StandinRobot(d).pose == (1.0, 2.0, 0.0)


def test_the_noise_and_slip_are_seeded_and_scaled():
    d = problem(slip=0.2, noise=0.01)
    a = drive(StandinRobot(d, seed=3), (20.0, 20.0), 2000)
    b = drive(StandinRobot(d, seed=3), (20.0, 20.0), 2000)
    c = drive(StandinRobot(d, seed=4), (20.0, 20.0), 2000)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[2], b[2])
    assert not np.array_equal(a[0], c[0])
    # Encoders: N(0, (0.01 / dt)^2) = 1 rad/s on the motor output (20 after the first tick).
    assert np.std(a[0][1:] - 20.0) == pytest.approx(1.0, rel=0.1)
    # The measurement of tick k: the pose after tick k - 1 plus N(0, 0.01^2).
    err = np.array(a[1][1:]) - a[2][:-1]
    assert np.std(err[:, 0]) == pytest.approx(0.01, rel=0.1)
    rb = StandinRobot(d, seed=5)
    assert rb.read() == rb.read()  # one tick's readings, however often read


def test_slip_is_bounded_around_the_command():
    rb = StandinRobot(problem(slip=0.3))
    ratios = []
    for _ in range(400):
        rb.write(10.0, 10.0)
        ratios.append(rb.body_speed[0] / (0.02 * 10.0))
    ratios = np.array(ratios)
    assert np.all(np.abs(ratios - 1.0) <= 0.3 + 1e-12)
    assert abs(ratios.mean() - 1.0) < 0.03 and ratios.std() > 0.05


def test_first_order_lag_is_diffsims():
    rb = StandinRobot(problem(tau=0.25))
    enc, _, _ = drive(rb, (10.0, -10.0), 51)
    expect = 10.0 * (1.0 - math.exp(-50 * 0.01 / 0.25))
    assert enc[50] == pytest.approx([expect, -expect], abs=1e-9)
    assert StandinRobot(problem(tau=0.0009))._alpha == 0.0


# ---- the structural settings, each by its signature


def test_the_delay_starts_the_response_n_ticks_later():
    assert [ticks_of(ms, 0.01) for ms in (0, 4, 5, 14, 15, 30, 1000)] == [0, 0, 1, 1, 2, 3, 100]
    d = problem(tau=0.05)
    base, _, _ = drive(StandinRobot(d), (10.0, 5.0), 60)
    rb = StandinRobot(d, delay_ms=30)
    assert rb.delay_ticks == 3
    late, _, _ = drive(rb, (10.0, 5.0), 60)
    assert np.all(late[:4] == 0.0)  # ticks 1..3 still read zero speed
    assert np.array_equal(late[3:], base[:-3])
    # Without lag the command shows at tick N + 1 exactly.
    enc, _, _ = drive(StandinRobot(problem(), delay_ms=20), (7.0, 7.0), 5)
    assert enc[:, 0].tolist() == [0.0, 0.0, 0.0, 7.0, 7.0]


def test_a_second_order_motor_overshoots_a_step_below_unit_damping():
    f, z = 5.0, 0.3
    rb = StandinRobot(problem(), motor=(f, z))
    enc, _, _ = drive(rb, (10.0, 10.0), 200)
    u = enc[:, 0]
    overshoot = math.exp(-z * math.pi / math.sqrt(1 - z * z))  # 37 %
    assert u.max() > 10.0 * (1 + 0.9 * overshoot)
    assert abs(u[-1] - 10.0) < 0.01
    # Exact at the ticks: the continuous step response.
    w = 2 * math.pi * f
    wd = w * math.sqrt(1 - z * z)
    t = np.arange(200) * rb.dt
    exact = 10.0 * (
        1 - np.exp(-z * w * t) * (np.cos(wd * t) + z / math.sqrt(1 - z * z) * np.sin(wd * t))
    )
    np.testing.assert_allclose(u, exact, atol=1e-9)
    for damping in (1.0, 2.0):  # critically damped and overdamped: no overshoot
        enc, _, _ = drive(StandinRobot(problem(), motor=(f, damping)), (10.0, 10.0), 200)
        assert enc[:, 0].max() <= 10.0 + 1e-9 and enc[-1, 0] > 9.9


def test_a_deadzone_gives_no_motion_to_small_commands():
    d = problem(max_speed=40.0)
    rb = StandinRobot(d, deadzone=0.1)  # below 4 rad/s: 0
    _, _, poses = drive(rb, (3.9, -3.9), 50)
    assert np.all(poses == 0.0) and rb.wheels == (0.0, 0.0)
    _, _, poses = drive(rb, (4.1, 4.1), 50)
    assert poses[-1, 0] > 0.0 and rb.wheels == (4.1, 4.1)
    _, _, poses = drive(StandinRobot(d), (3.9, 3.9), 50)  # without it, it moves
    assert poses[-1, 0] > 0.0


def test_speed_dependent_slip_grows_with_the_wheel_speed():
    def spread(rb: StandinRobot, speed: float) -> np.ndarray:
        out = []
        for _ in range(300):
            rb.write(speed, speed)
            out.append(rb.body_speed[0] / (rb.wheel_radius * speed) - 1.0)
        return np.array(out)

    rb = StandinRobot(problem(), slip_per_speed=0.01)
    slow, fast = spread(rb, 5.0), spread(rb, 30.0)
    assert np.all(np.abs(slow) <= 0.05 + 1e-12) and np.all(np.abs(fast) <= 0.3 + 1e-12)
    assert fast.std() > 4 * slow.std() > 0
    assert np.all(spread(StandinRobot(problem()), 30.0) == 0.0)  # off: no slip at all
    rb = StandinRobot(problem(), slip_per_speed=1.0)  # capped below 1: never backwards
    assert np.all(spread(rb, 30.0) > -1.0)


def test_asymmetric_wheels_curve_a_straight_command():
    _, _, poses = drive(StandinRobot(problem()), (20.0, 20.0), 100)
    assert np.all(poses[:, 1:] == 0.0)
    rb = StandinRobot(problem(), wheel_scale=(1.05, 1.0))
    _, _, poses = drive(rb, (20.0, 20.0), 100)
    # omega = r (1.05 - 1) 20 / L = 0.2 rad/s to the left; v = r 20 (2.05) / 2.
    assert rb.body_speed == pytest.approx((0.02 * 20 * 1.025, 0.2), abs=1e-12)
    assert poses[-1, 2] == pytest.approx(0.2, abs=1e-12) and poses[-1, 1] > 0.0


@pytest.mark.parametrize(
    ("rate", "ticks"),
    [(20.0, [0, 5, 10, 15, 20]), (30.0, [0, 4, 7, 10, 14, 17, 20]), (100.0, list(range(21)))],
)
def test_a_slower_pose_sensor_reads_none_between_samples(rate, ticks):
    rb = StandinRobot(problem(), pose_rate_hz=rate)
    _, meas, _ = drive(rb, (10.0, 8.0), 21)
    assert [k for k, m in enumerate(meas) if m is not None] == ticks


def test_pose_latency_returns_the_pose_of_n_ticks_earlier():
    rb = StandinRobot(problem(), pose_latency_ms=50)
    assert rb.latency_ticks == 5
    _, meas, poses = drive(rb, (10.0, 8.0), 40)
    truth = np.vstack([[rb.start], poses])  # the pose at tick k: truth[k]
    assert meas[:5] == [None] * 5
    for k in range(5, 40):
        assert meas[k] == tuple(truth[k - 5])
    # With a rate: the sample of tick j arrives at tick j + N.
    rb = StandinRobot(problem(), pose_rate_hz=20, pose_latency_ms=20)
    _, meas, poses = drive(rb, (10.0, 8.0), 21)
    truth = np.vstack([[rb.start], poses])
    got = {k: m for k, m in enumerate(meas) if m is not None}
    assert sorted(got) == [2, 7, 12, 17]
    assert all(got[k] == tuple(truth[k - 2]) for k in got)


def test_the_settings_are_off_by_default():
    rb = StandinRobot(problem())
    assert (rb.delay_ticks, rb.motor, rb.deadzone, rb.slip_per_speed) == (0, None, 0.0, 0.0)
    assert (rb.wheel_scale, rb.pose_rate_hz, rb.latency_ticks) == ((1.0, 1.0), None, 0)
    assert repr(rb) == "StandinRobot(as diffsim)"


# ---- refusals


@pytest.mark.parametrize(
    ("kwargs", "arg"),
    [
        ({"delay_ms": -1}, "delay_ms"),
        ({"delay_ms": float("nan")}, "delay_ms"),
        ({"delay_ms": 1e9}, "delay_ms"),
        ({"motor": (5.0, 0.0)}, "motor"),
        ({"motor": (5.0, -0.5)}, "motor"),
        ({"motor": (0.0, 0.5)}, "motor"),
        ({"motor": (float("nan"), 0.5)}, "motor"),
        ({"motor": (5.0,)}, "motor"),
        ({"deadzone": 1.0}, "deadzone"),
        ({"deadzone": float("nan")}, "deadzone"),
        ({"deadzone": -0.1}, "deadzone"),
        ({"slip_per_speed": -0.01}, "slip_per_speed"),
        ({"slip_per_speed": float("inf")}, "slip_per_speed"),
        ({"wheel_scale": (1.0, 0.0)}, "wheel_scale"),
        ({"wheel_scale": (1.0, float("nan"))}, "wheel_scale"),
        ({"pose_rate_hz": 0.0}, "pose_rate_hz"),
        ({"pose_rate_hz": float("nan")}, "pose_rate_hz"),
        ({"pose_rate_hz": 101.0}, "pose_rate_hz"),  # faster than the ticks
        ({"pose_latency_ms": -5}, "pose_latency_ms"),
        ({"pose_latency_ms": float("inf")}, "pose_latency_ms"),
        ({"seed": -1}, "seed"),
    ],
)
def test_bad_settings_are_refused_by_name(kwargs, arg):
    with pytest.raises(ValueError, match=f"^{arg}: "):
        StandinRobot(problem(), **kwargs)


@pytest.mark.parametrize(
    ("kwargs", "arg"),
    [
        ({"delay_ms": "10"}, "delay_ms"),
        ({"delay_ms": True}, "delay_ms"),
        ({"motor": 5.0}, "motor"),
        ({"wheel_scale": "ab"}, "wheel_scale"),
        ({"seed": 1.5}, "seed"),
    ],
)
def test_wrong_types_are_refused_by_name(kwargs, arg):
    with pytest.raises(TypeError, match=f"^{arg}: "):
        StandinRobot(problem(), **kwargs)


def test_bad_commands_and_problems_are_refused():
    rb = StandinRobot(problem())
    with pytest.raises(ValueError, match=r"^ur_cmd: must be finite"):
        rb.write(float("nan"), 0.0)
    with pytest.raises(ValueError, match=r"^ul_cmd: must be finite"):
        rb.write(0.0, float("inf"))
    assert rb.k == 0 and rb.pose == (0.0, 0.0, 0.0)  # nothing moved
    with pytest.raises(ValueError, match="randomize"):
        StandinRobot("random_tracks")
    d = problem()
    d["robot"]["wheel_radius"] = -1.0
    with pytest.raises(ValueError, match=r"^problem: robot\.wheel_radius must be > 0"):
        StandinRobot(d)
    del d["robot"]["wheel_radius"]
    with pytest.raises(ValueError, match=r"^problem: missing robot\.wheel_radius"):
        StandinRobot(d)
    with pytest.raises(TypeError, match=r"^problem: "):
        StandinRobot(42)


def test_wrap_angle_is_half_open():
    assert wrap_angle(math.pi) == -math.pi
    assert wrap_angle(-math.pi) == -math.pi
    assert wrap_angle(3 * math.pi + 0.5) == pytest.approx(-math.pi + 0.5)
    assert wrap_angle(-1e-300) == -1e-300


# ---- the example plant: the stand-in driven through Onboard


def experiment(tmp_path, seconds: float = 1.0):
    """``active_model.yaml`` shortened to ``seconds`` (``seconds / 0.01 + 1`` ticks)."""
    d = diffsim_env.load_problem(DATA / "active_model.yaml").to_dict()
    d["sim_time"] = seconds
    path = tmp_path / "round_1.yaml"
    path.write_text(diffsim_env.load_problem(d).to_yaml())
    return path


class Recording(StandinRobot):
    """The stand-in, recording what was written to it."""

    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.written = []

    def write(self, ur_cmd, ul_cmd):
        self.written.append((ur_cmd, ul_cmd))
        super().write(ur_cmd, ul_cmd)


@pytest.fixture
def recording(monkeypatch):
    """The example plant's robot, kept for the test to look at."""
    made = []

    def make(problem, seed, **settings):
        made.append(Recording(problem, seed=seed, **settings))
        return made[-1]

    monkeypatch.setattr(example, "make_robot", make)
    monkeypatch.setattr(example, "stop_requested", False)
    return made


def test_the_plant_drives_the_standin_through_onboard(tmp_path, recording):
    exp = experiment(tmp_path)
    r = example.drive(exp, tmp_path / "log.csv", seed=3, pose_rate_hz=20, delay_ms=10)
    (rb,) = recording
    assert r.ticks == 101 and rb.k == 102  # every tick, then a zero command
    assert rb.written[-1] == (0.0, 0.0)
    log = read_log(r.log)
    assert tuple(log) == example.COLUMNS and len(log["t"]) == 101
    np.testing.assert_allclose(log["t"], np.arange(101) * 0.01, rtol=0, atol=1e-12)
    assert [tuple(c) for c in zip(log["ur_cmd"], log["ul_cmd"], strict=True)] == rb.written[:-1]
    assert np.flatnonzero(np.isfinite(log["meas_x"])).tolist() == list(range(0, 101, 5))
    # The commands are Onboard's on the readings logged.
    onboard = diffsim_env.Onboard(exp)
    for k in range(101):
        meas = (log["meas_x"][k], log["meas_y"][k], log["meas_theta"][k])
        cmd = onboard.step(
            (log["ur_hat"][k], log["ul_hat"][k]), None if np.isnan(meas[0]) else meas
        )
        assert cmd == (log["ur_cmd"][k], log["ul_cmd"][k])


def test_the_plant_stops_the_motors_on_sigterm(tmp_path, recording, monkeypatch):
    monkeypatch.setattr(example, "stop_requested", True)  # as the SIGTERM handler does
    with pytest.raises(example.StoppedError):
        example.drive(experiment(tmp_path), tmp_path / "log.csv")
    assert recording[0].written == [(0.0, 0.0)]
    assert not (tmp_path / "log.csv").exists()


def test_the_plant_in_real_time_counts_its_deadlines(tmp_path, recording):
    r = example.drive(experiment(tmp_path, 0.1), tmp_path / "log.csv", realtime=True)
    assert r.ticks == 11 and len(r.step_s) == 11 and np.all(r.step_s > 0)
    assert 0 <= r.missed <= 11
    assert "11 ticks (real time, " in r.summary()


def test_the_plant_refuses_a_bad_flag_by_name(tmp_path, capsys):
    exp = experiment(tmp_path)
    for flags, msg in [
        (["--delay-ms", "-3"], "--delay-ms: must be in [0, 10000], got -3"),
        (["--motor", "5,0"], "--motor: the damping must be > 0"),
        (["--pose-rate", "1000"], "--pose-rate: must be in (0, 100] Hz"),
        (["--motor", "5"], "argument --motor: expected two numbers"),
    ]:
        with pytest.raises(SystemExit) as e:
            example.main([str(exp), *flags])
        assert e.value.code == 2
        assert msg in capsys.readouterr().err
    assert not (tmp_path / "round_1_robot.csv").exists()
