"""Logs a robot records (issue 33, item 3): CSV logs whose time column jitters or has another
step, and ROS 2 bags (MCAP, sqlite3) written here with ``rosbags``, resampled onto the
problem's time step and said; bad or ambiguous input is one error naming it."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import one_line_error
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

import diffsim_env as de
from diffsim_env.cli import main
from diffsim_env.identify import EXPERIMENT_COLUMNS, LogError, experiment, identify
from diffsim_env.logs import write_log_csv
from diffsim_env.resample import MAX_GAP_TICKS

PROBLEM = "peer_default"
DT = 0.01
TICK_NS = 10_000_000
EPOCH_NS = 1_700_000_000_123_456_789  # a wall-clock start, as a robot's stamps have
TS = get_typestore(Stores.ROS2_HUMBLE)
M = TS.types
#: Stamps jitter by up to this many ticks either way (a fifth: 2 ms at 100 Hz) ...
JITTER = 0.2
#: ... and identification of such a log recovers the exact log's estimates within this many of
#: their Fisher standard deviations (the resampling measured 0.6 at most on such logs).
JITTER_TOLERANCE_STD = 1.0


@pytest.fixture(scope="module")
def sim_log() -> dict[str, np.ndarray]:
    sim = de.Simulator(PROBLEM, seed=21)
    sim.run()
    return {c: sim.log()[c] for c in EXPERIMENT_COLUMNS}


@pytest.fixture(scope="module")
def exact(sim_log) -> dict:
    return identify(PROBLEM, [sim_log])


def write_csv(path: Path, log: dict[str, np.ndarray]) -> Path:
    np.savetxt(
        path,
        np.column_stack([log[c] for c in log]),
        delimiter=",",
        header=",".join(log),
        comments="",
        fmt="%.17g",
    )
    return path


def close_to(res: dict, exact: dict, tolerance: float) -> None:
    for name, e in exact["estimates"].items():
        got = res["estimates"][name]["value"]
        assert abs(got - e["value"]) <= tolerance * e["std"], (name, got, e)


def _header(ns: int):
    return M["std_msgs/msg/Header"](
        stamp=M["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9), frame_id="map"
    )


def sampled_at(log: dict[str, np.ndarray], t: np.ndarray) -> dict[str, np.ndarray]:
    """The readings (encoder speeds, poses) of ``log`` as taken at the times ``t`` (linear
    between its ticks, the heading unwrapped): what a robot whose clock jitters records."""
    out = dict(log, t=t)
    for c in ("ur_hat", "ul_hat", "meas_x", "meas_y", "meas_theta"):
        v = np.unwrap(log[c]) if c == "meas_theta" else log[c]
        out[c] = np.interp(t, log["t"], v)
    return out


def jittered(log: dict[str, np.ndarray], jitter: float, seed: int) -> dict[str, np.ndarray]:
    """``log`` with its rows stamped ``tick + U(-jitter, jitter)`` ticks (the first on its
    tick) and its readings taken at those stamps; the commands are the ticks' own."""
    t = log["t"] + np.random.default_rng(seed).uniform(-jitter, jitter, len(log["t"])) * DT
    t[0] = 0.0
    return sampled_at(log, t)


def write_bag(
    path: Path,
    log: dict[str, np.ndarray],
    *,
    storage: StoragePlugin = StoragePlugin.MCAP,
    jitter: float = 0.0,
    commands: str = "std_msgs/msg/Float64MultiArray",
    pose: str | None = "geometry_msgs/msg/PoseStamped",
    joints: tuple[str, ...] = ("left_wheel_joint", "right_wheel_joint"),
    stamp=lambda role, k, ns: ns,
    skip=lambda role, k: False,
) -> Path:
    """``log`` as a ROS 2 bag: per tick a JointState (encoder speeds), a pose (when measured)
    and a command, each topic's messages stamped ``tick + U(-jitter, jitter)`` ticks (the first
    command on its tick), the readings taken at their stamps. ``stamp`` rewrites a header
    stamp, ``skip`` drops a message."""
    est = de.load_problem(PROBLEM).to_dict()["estimator"]
    r, b = est["wheel_radius"], est["base_diameter"]
    v3, quat, point = (M[f"geometry_msgs/msg/{n}"] for n in ("Vector3", "Quaternion", "Point"))
    read = {
        role: jittered(log, jitter, seed)
        for seed, role in enumerate(("commands", "wheels", "pose"))
    }
    with Writer(path, version=9, storage_plugin=storage) as w:
        conn = {
            "commands": w.add_connection("/cmd", commands, typestore=TS),
            "wheels": w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=TS),
        }
        if pose is not None:
            conn["pose"] = w.add_connection("/mocap/pose", pose, typestore=TS)

        def put(role: str, k: int, msg) -> None:
            ns = EPOCH_NS + round(read[role]["t"][k] / DT * TICK_NS)
            if not skip(role, k):
                c = conn[role]
                w.write(c, ns, TS.serialize_cdr(msg(stamp(role, k, ns)), c.msgtype))

        for k in range(len(log["t"])):
            got = read["wheels"]
            side = {"right": got["ur_hat"][k], "left": got["ul_hat"][k]}
            vel = [next((v for n, v in side.items() if n in j), 0.0) for j in joints]
            put(
                "wheels",
                k,
                lambda ns, vel=vel: M["sensor_msgs/msg/JointState"](
                    header=_header(ns),
                    name=list(joints),
                    position=np.zeros(len(joints)),
                    velocity=np.array(vel),
                    effort=np.zeros(0),
                ),
            )
            got = read["pose"]
            if pose is not None and np.isfinite(log["meas_x"][k]):
                th = got["meas_theta"][k]
                p = M["geometry_msgs/msg/Pose"](
                    position=point(x=got["meas_x"][k], y=got["meas_y"][k], z=0.0),
                    orientation=quat(x=0.0, y=0.0, z=np.sin(th / 2), w=np.cos(th / 2)),
                )
                put("pose", k, lambda ns, p=p: pose_message(pose, ns, p))
            ur, ul = log["ur_cmd"][k], log["ul_cmd"][k]
            if commands == "std_msgs/msg/Float64MultiArray":
                data = np.array([ur, ul])
                put("commands", k, lambda ns, data=data: M[commands](layout=LAYOUT, data=data))
            else:  # the body twist a driver converts back with the nominal r and L
                tw = M["geometry_msgs/msg/Twist"](
                    linear=v3(x=r * (ur + ul) / 2, y=0.0, z=0.0),
                    angular=v3(x=0.0, y=0.0, z=r * (ur - ul) / b),
                )
                put(
                    "commands",
                    k,
                    lambda ns, tw=tw: (
                        M[commands](header=_header(ns), twist=tw)
                        if commands.endswith("Stamped")
                        else tw
                    ),
                )
    return path


LAYOUT = M["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)


def pose_message(kind: str, ns: int, p):
    if kind == "geometry_msgs/msg/PoseStamped":
        return M[kind](header=_header(ns), pose=p)
    zero = M["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    twist = M["geometry_msgs/msg/Twist"](linear=zero, angular=zero)
    return M["nav_msgs/msg/Odometry"](
        header=_header(ns),
        child_frame_id="base_link",
        pose=M["geometry_msgs/msg/PoseWithCovariance"](pose=p, covariance=np.zeros(36)),
        twist=M["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)),
    )


# --- CSV logs -----------------------------------------------------------------------------


def test_an_exact_step_csv_is_used_as_it_is_bit_for_bit(sim_log, exact, tmp_path):
    csv = tmp_path / "exact.csv"
    full = de.Simulator(PROBLEM, seed=21)
    full.run()
    write_log_csv(csv, full.log())
    res = identify(PROBLEM, [csv])
    assert res["resampled"] == []
    assert not any("resampled" in w for w in res["warnings"])
    assert res["values"] == exact["values"] and res["loss"] == exact["loss"]
    # Steps off by less than STEP_RTOL are the problem's: no resampling either.
    nudged = dict(sim_log, t=sim_log["t"] * (1 + 1e-8))
    a, note = experiment(nudged, DT, "nudged")
    assert note is None
    assert np.array_equal(a, res["experiments"][0], equal_nan=True)


def test_a_jittered_csv_is_resampled_said_and_identifies(sim_log, exact, tmp_path):
    path = write_csv(tmp_path / "jitter.csv", jittered(sim_log, JITTER, seed=3))
    res = identify(PROBLEM, [path])
    assert res["resampled"] == [res["warnings"][0]]
    note = res["warnings"][0]
    assert note.startswith(f"{path}: its time column is not at the problem's time_step 0.01 s ")
    assert re.search(r"\(steps 0\.0\d+ s median, 0\.00[67]\d* to 0\.01[34]\d* s\)", note), note
    assert note.endswith(
        "resampled from its 501 rows onto 501 ticks (commands held, wheel "
        "speeds and poses interpolated)"
    )
    close_to(res, exact, JITTER_TOLERANCE_STD)


def test_a_csv_at_twice_the_rate_is_resampled_onto_the_problems_step(sim_log, exact):
    # 200 Hz rows: every tick's row, and one between (the command held, the rest halfway).
    n = len(sim_log["t"])
    fine = {}
    for c, v in sim_log.items():
        mid = v[:-1] if c in ("ur_cmd", "ul_cmd") else (v[:-1] + v[1:]) / 2
        fine[c] = np.insert(v, np.arange(1, n), mid)
    assert len(fine["t"]) == 2 * n - 1
    res = identify(PROBLEM, [fine])
    assert "resampled from its 1001 rows onto 501 ticks" in res["resampled"][0]
    assert "0.005 s median" in res["resampled"][0]
    assert np.allclose(res["values"], exact["values"], rtol=1e-9, atol=0)


def test_a_slow_pose_sensor_leaves_ticks_predicted_only(sim_log):
    log = jittered(sim_log, JITTER, seed=4)
    for c in ("meas_x", "meas_y", "meas_theta"):
        log[c] = np.where(np.arange(len(log["t"])) % 3 == 0, log[c], np.nan)
    a, note = experiment(log, DT, "slow")
    measured = ~np.isnan(a[:, 4])
    assert measured.sum() == 167 and np.array_equal(np.flatnonzero(measured) % 3, [0] * 167)
    assert "334 ticks without a pose within half a tick predicted only" in note


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (
            lambda t: np.r_[t[:7], t[8], t[7], t[9:]],
            r"^bad: row 9 goes back in time from row 8 \(t = 0\.07 s after 0\.08 s\)",
        ),
        (lambda t: np.r_[t[:7], t[6], t[8:]] + 1e-4, r"^bad: row 8 repeats the time of row 7 "),
        (
            lambda t: np.where(np.arange(len(t)) > 20, t + MAX_GAP_TICKS * DT, t),
            r"^bad: a gap of 0\.06 s \(6 ticks\) in the commands between row 21 and row 22 .*"
            r"at most 5 ticks",
        ),
        (lambda t: t * 10, r"^bad: the commands come every 0\.1 s \(median\), more than 5 ticks"),
        (lambda t: np.r_[t[:4], np.nan, t[5:]], r"^bad: row 5: the time nan is not a finite"),
    ],
    ids=["backwards", "repeated", "gap", "coarse", "nan"],
)
def test_bad_csv_time_is_one_error_naming_the_row(sim_log, edit, match):
    with pytest.raises(LogError, match=match):
        experiment(dict(sim_log, t=edit(sim_log["t"])), DT, "bad")


def test_too_short_after_resampling_is_refused(sim_log):
    short = {c: v[:3] for c, v in sim_log.items()}
    short["t"] = np.array([0.0, 0.004, 0.008])
    with pytest.raises(LogError, match=r"^short: 2 tick\(s\) of the problem's time_step 0\.01 s"):
        experiment(short, DT, "short")


# --- ROS 2 bags ---------------------------------------------------------------------------


def test_an_mcap_bag_with_jittered_stamps_identifies_as_its_csv(sim_log, exact, tmp_path):
    bag = write_bag(tmp_path / "run", sim_log, jitter=JITTER)  # a bag directory
    res = identify(PROBLEM, [bag])
    note = res["resampled"][0]
    assert note.startswith(f"{bag}: a ROS 2 bag, commands /cmd (std_msgs/msg/Float64MultiArray, ")
    assert "receive times" in note and "/joint_states (sensor_msgs/msg/JointState, header" in note
    assert "joints right_wheel_joint and left_wheel_joint" in note and "501 ticks" in note
    close_to(res, exact, JITTER_TOLERANCE_STD)
    # The storage file alone is the same bag.
    again = identify(PROBLEM, [next(bag.glob("*.mcap"))])
    assert again["values"] == res["values"]


def test_a_sqlite3_bag_of_twists_and_odometry_on_the_ticks_is_the_csv(
    sim_log, exact, tmp_path, capsys
):
    bag = write_bag(
        tmp_path / "run",
        sim_log,
        storage=StoragePlugin.SQLITE3,
        commands="geometry_msgs/msg/TwistStamped",
        pose="nav_msgs/msg/Odometry",
        joints=("wheel_right", "caster", "wheel_left"),
    )
    db3 = next(bag.glob("*.db3"))
    out = tmp_path / "id"
    rc = main(["identify", str(db3), "--problem", PROBLEM, "--output", str(out), "--quiet"])
    assert rc == 0
    assert (
        f"warning: {db3}: a ROS 2 bag, commands /cmd (geometry_msgs/msg/TwistStamped, header"
        in (capsys.readouterr().err)
    )
    res = identify(PROBLEM, [db3])
    assert np.allclose(res["values"], exact["values"], rtol=1e-9, atol=0)


@pytest.fixture(scope="module")
def short_log(sim_log) -> dict[str, np.ndarray]:
    return {c: v[:40] for c, v in sim_log.items()}


@pytest.mark.parametrize(
    ("bag_kwargs", "topics", "match"),
    [
        (
            {},
            "pose=/vicon/robot",
            r"the pose topic /vicon/robot is not in the bag; its topics: /cmd "
            r"\(std_msgs/msg/Float64MultiArray\), /joint_states \(sensor_msgs/msg/JointState\), "
            r"/mocap/pose",
        ),
        (
            {},
            "commands=/joint_states,wheels=/cmd",
            r"the commands topic /joint_states is a sensor_msgs/msg/JointState, expected "
            r"std_msgs/msg/Float64MultiArray or geometry_msgs/msg/Twist",
        ),
        (
            {"stamp": lambda role, k, ns: ns - 3 * TICK_NS * (role == "wheels" and k == 12)},
            None,
            r"message 13 of /joint_states goes back in time from message 12 of /joint_states",
        ),
        (
            {"skip": lambda role, k: role == "wheels" and 10 <= k < 17},
            None,
            r"a gap of 0\.08 s \(8 ticks\) in the wheel speeds between message 10 of "
            r"/joint_states and message 11 of /joint_states .*at most 5 ticks",
        ),
        (
            {"joints": ("right_front", "right_rear", "left")},
            None,
            r"/joint_states: which joint is the right wheel is ambiguous \(2 of its joints "
            r"right_front, right_rear, left hold 'right'\): name it with topics right_joint=NAME",
        ),
        (
            {"joints": ("a", "b")},
            "right_joint=a,left_joint=c",
            r"/joint_states: no joint 'c' \(left_joint\); its joints: a, b",
        ),
    ],
    ids=["missing-topic", "wrong-type", "non-monotonic", "gap", "ambiguous-joints", "no-joint"],
)
def test_a_bad_bag_is_one_error_naming_it(short_log, tmp_path, bag_kwargs, topics, match):
    bag = write_bag(tmp_path / "bad", short_log, **bag_kwargs)
    with pytest.raises(LogError, match=rf"^{bag}: {match}"):
        identify(PROBLEM, [bag], topics=topics)


def test_the_cli_names_a_bad_topic_map_and_a_bag_without_its_topic(short_log, tmp_path, capsys):
    bag = write_bag(tmp_path / "b.mcap.d", short_log)
    argv = ["identify", str(bag), "--problem", PROBLEM, "--output", str(tmp_path / "o")]
    one_line_error(capsys, [*argv, "--topics", "odom=/odom"], "--topics: unknown role 'odom'")
    one_line_error(capsys, [*argv, "--topics", "pose"], "--topics: 'pose' is not ROLE=TOPIC")
    one_line_error(
        capsys,
        [*argv, "--topics", "commands=/wheel_cmd"],
        f"{bag}: the commands topic /wheel_cmd is not in the bag; its topics: /cmd",
    )
    shutil.rmtree(bag)
    write_bag(bag, short_log, pose=None)
    one_line_error(capsys, argv, f"{bag}: no topic of a pose type (geometry_msgs/msg/PoseStamped")
    csv = write_csv(tmp_path / "a.csv", short_log)
    one_line_error(
        capsys,
        [
            "identify",
            str(csv),
            "--problem",
            PROBLEM,
            "--topics",
            "pose=/p",
            "--output",
            str(tmp_path / "o"),
        ],
        "--topics: given, but no log is a ROS 2 bag",
    )
    assert not (tmp_path / "o").exists()
