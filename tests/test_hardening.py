"""Issue 12's battery: sizes, magnitudes, types, lifecycle, CLI outputs and Ctrl-C.

Every case gives a clear named error (or finite results); none aborts, hangs or returns NaN.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest

import diffsim_env
from diffsim_env import DiffDriveVectorEnv, Problem, Simulator, batch_rollout, load_problem

DIFFSIM = [sys.executable, "-m", "diffsim_env"]
DATA_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data")


def edited(name="empty", **changes):
    """A bundled problem's dict with dotted fields replaced."""
    d = load_problem(name).to_dict()
    for path, v in changes.items():
        *head, last = path.split("__")
        node = d
        for k in head:
            node = node[k]
        node[last] = v
    return d


# ---- 1. sizes ----------------------------------------------------------------------------


def test_a_huge_rollout_is_refused_before_any_allocation():
    gains = np.broadcast_to(np.array(load_problem("empty").gains), (100_000, 7))
    seeds = np.zeros(100_000, np.uint64)
    # 1e10 episodes: refused by the count (an attempt to allocate their results would fail
    # with a MemoryError, and to run them would take days).
    with pytest.raises(ValueError, match=r"knobs: 100000 rows x 100000 seeds .* \(4194304\)"):
        batch_rollout("empty", gains, seeds)
    with pytest.raises(ValueError, match=r"gains: 100000 rows x 100000 seeds .* \(4194304\)"):
        batch_rollout("empty", gains=gains, seeds=seeds)


@pytest.mark.parametrize("threads", [257, 10**9, 2**70])
def test_too_many_threads(threads):
    with pytest.raises(ValueError, match=r"threads: must be in \[1, 256\], got"):
        batch_rollout("empty", load_problem("empty").gains, [0], threads=threads)


@pytest.mark.parametrize("threads", ["4", 1.5, True])
def test_threads_of_the_wrong_type(threads):
    with pytest.raises(TypeError, match="threads: expected an integer"):
        batch_rollout("empty", load_problem("empty").gains, [0], threads=threads)


def test_deeply_nested_yaml_is_refused_fast():
    text = "sim_time: " + "[" * 100_000 + "]" * 100_000  # 200 KB of brackets
    # The parse stops at depth 33 (the message says so), not after 100,000 levels.
    with pytest.raises(ValueError, match=r"\(document\): nested 33 deep, more than a problem"):
        Problem.from_yaml(text)


def test_a_huge_document_is_refused(tmp_path):
    big = tmp_path / "big.yaml"
    big.write_text("# padding\n" * 200_000)
    with pytest.raises(ValueError, match="larger than a problem may be"):
        load_problem(big)
    with pytest.raises(ValueError, match="larger than a problem may be"):
        Problem.from_yaml("#" * (2 << 20))


def test_too_many_obstacles():
    obstacles = [{"center": [3.0, 3.0], "radius": 0.01}] * 1001
    with pytest.raises(
        ValueError, match=r"environment\.obstacles: at most 1000 obstacles, got 1001"
    ):
        load_problem(edited(environment__obstacles=obstacles))


def test_too_many_random_waypoints_is_refused_and_the_limit_is_fast():
    d = load_problem("random_tracks").to_dict()
    d["randomize"]["track"]["waypoints"] = [2, 99]
    with pytest.raises(ValueError, match=r"randomize.track.waypoints: at most 20 waypoints"):
        load_problem(d)
    d["randomize"]["track"]["waypoints"] = [20, 20]
    d["randomize"]["track"]["spread"] = 1.0
    # The work is bounded by the draws per task (randomize.MAX_TRACK_TRIES), not timed.
    try:
        p = load_problem(d)
    except ValueError as e:  # may be infeasible: then it says so at load time
        assert "randomize.track" in str(e)
    else:
        sim = Simulator(p, seed=3, log=False)
        for seed in range(5):
            try:
                sim.reset(seed)
            except ValueError as e:
                assert "randomize.track: no feasible track for seed" in str(e)


def test_a_batch_that_would_run_too_long_per_step_is_refused():
    with pytest.raises(ValueError, match="num_envs: 1000000 environments x 501 ticks per step"):
        DiffDriveVectorEnv("DiffDriveGains-v0", num_envs=10**6, decision_ticks=10**6)


# ---- 2. magnitudes: named range errors instead of NaN -------------------------------------


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"controller__gains": [1e308] * 7}, r"controller.gains.kx: must be in \[0, 10000\]"),
        ({"estimator__noise_pos": 1e308}, r"estimator.noise_pos: must be in \[0, 100\] m"),
        ({"estimator__proc_theta_std": 1e200}, r"estimator.proc_theta_std: must be in \[0, 100\]"),
        ({"robot__wheel_radius": 1e200}, r"robot.wheel_radius: must be in \[0.001, 10\] m"),
        ({"start": [1e154, 0.0, 0.0]}, r"start\[0\]: must be in \[-10000, 10000\] m, got 1e154"),
        ({"robot__max_wheel_speed": 1e-100}, r"robot.max_wheel_speed: must be in \[0.01, 10000\]"),
        ({"time_step": 1e-5, "sim_time": 1.0}, r"time_step: must be in \[1e-4, 1\] s, got 1e-5"),
        ({"goal": [0.0, 0.0, 1e9]}, r"goal\[2\]: must be in \[-100, 100\] rad"),
        ({"environment__max": [1e6, 5.0]}, r"environment.max \(x\): must be in"),
        ({"robot__time_constant": 1e9}, r"robot.time_constant: must be in \[0, 1000\] s"),
    ],
)
def test_magnitudes_out_of_their_physical_range(changes, match):
    with pytest.raises(ValueError, match=match):
        load_problem(edited(**changes))


def test_gain_high_out_of_range_and_reward_weights():
    with pytest.raises(ValueError, match=r"gain_high: kx: must be <= 10000"):
        gym.make("diffsim_env:DiffDriveGains-v0", gain_high=[1e308] * 7)
    with pytest.raises(ValueError, match=r"reward_scale: must be <= 1e6"):
        gym.make("diffsim_env:DiffDriveWheels-v0", reward_scale=1e300)


def test_the_largest_accepted_values_stay_finite():
    d = edited(
        "empty",
        controller__gains=[1e4] * 7,
        robot__wheel_radius=10.0,
        robot__max_wheel_speed=1e4,
        estimator__wheel_radius=1e-3,
        estimator__noise_pos=100.0,
        estimator__noise_angle=100.0,
        estimator__enc_angle_noise=100.0,
        estimator__proc_pos_std=100.0,
        estimator__proc_theta_std=100.0,
        start=[1e4, -1e4, 100.0],
        environment__min=[-1e4, -1e4],
        environment__max=[1e4, 1e4],
        time_step=1.0,
        sim_time=5000.0,
        planner__time=10.0,
    )
    for estimator in ("kf", "dr"):
        d["estimator"]["type"] = estimator
        m = Simulator(d, seed=1, log=False).run()
        assert all(math.isfinite(float(v)) for v in m.values()), m
        env = gym.make("diffsim_env:DiffDriveGains-v0", problem=d, reward_scale=1e6).unwrapped
        obs, _ = env.reset(seed=0)
        for _ in range(20):
            obs, r, term, trunc, _ = env.step(np.ones(7, np.float32))
            assert np.isfinite(obs).all() and math.isfinite(r)
            if term or trunc:
                break


# ---- 5. types and lifecycle --------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"lookahead": "abc"}, TypeError, "lookahead: expected a list of numbers, got 'abc'"),
        ({"lookahead": [1.5]}, TypeError, r"lookahead\[0\]: expected an integer, got 1.5"),
        ({"decision_ticks": 1.5}, TypeError, "decision_ticks: expected an integer, got 1.5"),
        ({"decision_ticks": True}, TypeError, "decision_ticks: expected an integer, got True"),
        ({"reward_scale": "1"}, TypeError, "reward_scale: expected a number, got '1'"),
        ({"action_penalty": 1j}, TypeError, "action_penalty: expected a number, got 1j"),
        ({"gain_low": "abc"}, TypeError, "gain_low: expected a list of numbers, got 'abc'"),
        ({"gain_low": [1.0] * 6}, ValueError, "gain_low: expected 7 numbers, got 6"),
        ({"gain_high": ["x"] * 7}, TypeError, r"gain_high\[0\]: expected a number, got 'x'"),
    ],
)
def test_constructor_arguments_of_the_wrong_type_name_themselves(kwargs, error, match):
    with pytest.raises(error, match=match):
        gym.make("diffsim_env:DiffDriveGains-v0", **kwargs)
    with pytest.raises(error, match=match):
        DiffDriveVectorEnv("DiffDriveGains-v0", num_envs=2, **kwargs)


def test_residual_must_be_a_bool():
    with pytest.raises(TypeError, match="residual: expected True or False, got 'yes'"):
        gym.make("diffsim_env:DiffDriveWheels-v0", residual="yes")
    with pytest.raises(TypeError, match="residual: expected True or False"):
        DiffDriveVectorEnv("DiffDriveWheels-v0", residual="yes")


def test_vector_env_lifecycle_errors():
    with pytest.raises(ValueError, match="autoreset_mode: expected an AutoresetMode or one of"):
        DiffDriveVectorEnv("DiffDriveWheels-v0", num_envs=2, autoreset_mode="foo")
    envs = DiffDriveVectorEnv("DiffDriveWheels-v0", num_envs=2)
    with pytest.raises(RuntimeError, match=r"step: call reset\(\) first"):
        envs.step(np.zeros((2, 2), np.float32))
    with pytest.raises(TypeError, match="options: expected a dict or None, got 'x'"):
        envs.reset(options="x")
    with pytest.raises(ValueError, match="options: unknown key 'mask'"):
        envs.reset(options={"mask": None})
    envs.reset(seed=0)
    envs.step(np.zeros((2, 2), np.float32))
    envs.close()
    with pytest.raises(RuntimeError, match=r"used after close\(\)"):
        envs.step(np.zeros((2, 2), np.float32))
    with pytest.raises(RuntimeError, match=r"used after close\(\)"):
        envs.reset()
    assert "closed" in repr(envs)


def test_render_after_close_is_refused():
    # It rebuilt the renderer (in human mode, a new window) after close() had let it go.
    env = gym.make("diffsim_env:DiffDriveWheels-v0", render_mode="rgb_array").unwrapped
    env.reset(seed=0)
    assert env.render().shape[2] == 3
    env.close()
    with pytest.raises(RuntimeError, match=r"used after close\(\)"):
        env.render()


def test_the_vector_envs_take_the_settings_the_single_env_takes():
    # The wheel env has no gain bounds: the vector envs took them and ignored them.
    with pytest.raises(TypeError, match="unexpected keyword argument 'gain_low'"):
        DiffDriveVectorEnv("DiffDriveWheels-v0", num_envs=2, gain_low=[0.0] * 7)
    with pytest.raises(TypeError, match="unexpected keyword argument 'residual_scale'"):
        DiffDriveVectorEnv("DiffDriveGains-v0", num_envs=2, residual_scale=0.1)
    pytest.importorskip("stable_baselines3")
    from diffsim_env.sb3 import DiffDriveVecEnv

    with pytest.raises(TypeError, match="unexpected keyword argument 'gain_high'"):
        DiffDriveVecEnv("DiffDriveWheels-v0", num_envs=2, gain_high=[1.0] * 7)


@pytest.mark.parametrize(("n", "error"), [(1.0, TypeError), ("4", TypeError), (True, TypeError), (None, TypeError), (0, ValueError), (-1, ValueError)])  # fmt: skip
def test_num_envs_of_the_wrong_type_or_value(n, error):
    with pytest.raises(error, match=r"^num_envs: (expected an integer|must be in \[1, 1048576\])"):
        DiffDriveVectorEnv("DiffDriveWheels-v0", num_envs=n)


def test_sb3_adapter_after_close():
    pytest.importorskip("stable_baselines3")
    from diffsim_env.sb3 import DiffDriveVecEnv

    venv = DiffDriveVecEnv("DiffDriveWheels-v0", num_envs=2)
    venv.reset()
    venv.close()
    with pytest.raises(RuntimeError, match=r"used after close\(\)"):
        venv.reset()


def test_single_env_step_before_reset_and_bad_options():
    env = gym.make("diffsim_env:DiffDriveWheels-v0").unwrapped
    with pytest.raises(RuntimeError, match=r"step: call reset\(\) first"):
        env.step(np.zeros(2, np.float32))
    with pytest.raises(TypeError, match="options: expected a dict or None"):
        env.reset(options="x")
    env.reset(seed=0)
    env.close()
    env.close()
    with pytest.raises(RuntimeError, match=r"DiffDriveWheelsEnv: used after close\(\)"):
        env.step(np.zeros(2, np.float32))
    with pytest.raises(RuntimeError, match=r"used after close\(\)"):
        env.reset()


BAD_ACTIONS = [
    np.array([True, False]),
    np.array([1 + 1j, 0j]),
    np.array([0.0, 0.0], dtype=object),
    [True, False],
    [1j, 0.0],
    ["0", "0"],
    np.array(["a", "b"]),
    [[0.0, 0.0]],
    0.5,
]


@pytest.mark.parametrize("action", BAD_ACTIONS, ids=[repr(a)[:30] for a in BAD_ACTIONS])
def test_single_and_vector_env_refuse_the_same_actions(action):
    env = gym.make("diffsim_env:DiffDriveWheels-v0").unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(action)
    envs = DiffDriveVectorEnv("DiffDriveWheels-v0", num_envs=1)
    envs.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        envs.step([action])  # the batch of that one action


@pytest.mark.parametrize("action", [[0.5, -0.5], (1, 0), np.array([0.5, -0.5]), np.int64([1, 0])])
def test_single_env_accepts_real_sequences(action):
    env = gym.make("diffsim_env:DiffDriveWheels-v0").unwrapped
    env.reset(seed=0)
    obs, r, *_ = env.step(action)
    assert np.isfinite(obs).all() and math.isfinite(r)


@pytest.mark.parametrize(
    ("value", "match"),
    [
        (True, r"sim_time: expected a number, got a bool \(True\)"),
        (1j, "sim_time: expected a number, a string, a list or a dict, got complex"),
        (object(), "sim_time: expected a number, a string, a list or a dict, got object"),
    ],
)
def test_problem_dicts_refuse_bools_and_objects(value, match):
    with pytest.raises(TypeError, match=match):
        load_problem(edited(sim_time=value))


def test_problem_dict_bool_inside_a_list_names_its_place():
    with pytest.raises(TypeError, match=r"controller.gains\[2\]: expected a number, got a bool"):
        load_problem(edited(controller__gains=[5.0, 5.0, True, 0.4, 0.4, 0.2, 0.2]))


def test_an_unknown_key_wins_over_the_type_of_its_value():
    d = edited()
    d["colour"] = True
    with pytest.raises(ValueError, match="colour: unknown key"):
        load_problem(d)


def test_problem_dicts_accept_numpy_numbers():
    d = edited(
        sim_time=np.float64(2.0), controller__gains=list(np.array([5, 5, 3, 0.4, 0.4, 0.2, 0.2]))
    )
    assert load_problem(d).sim_time == 2.0


@pytest.mark.parametrize("tag", ["!!float 5", "!foo 5", "!!str 5"])
def test_yaml_tags_are_refused(tag):
    text = load_problem("empty").to_yaml().replace("sim_time: 5.0", f"sim_time: {tag}")
    assert tag in text
    with pytest.raises(ValueError, match=r"\(document\): YAML tags .* \(line \d+\)"):
        Problem.from_yaml(text)


# ---- 4. CLI --------------------------------------------------------------------------------


def run_cli(*args, cwd=None):
    return subprocess.run([*DIFFSIM, *args], capture_output=True, text=True, cwd=cwd, timeout=300)


def one_line(r):
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert len(lines) == 1, r.stderr
    return lines[0]


def test_simulate_leaves_nothing_when_a_later_output_is_blocked(tmp_path):
    (tmp_path / "results").write_text("a file where the directory should be")
    r = run_cli("simulate", "--problem", "ideal", "--out-dir", str(tmp_path), "--quiet")
    assert r.returncode == 2
    assert "results" in one_line(r) and "not a directory" in one_line(r)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results"]


def test_simulate_into_a_new_directory_leaves_no_directory_on_failure(tmp_path):
    out = tmp_path / "new" / "deeper"
    r = run_cli("simulate", "--problem", str(tmp_path / "missing.yaml"), "--out-dir", str(out))
    assert r.returncode == 2 and "no such file" in one_line(r)
    assert not (tmp_path / "new").exists()


def test_a_start_far_out_of_range_is_one_line(tmp_path):
    bad = tmp_path / "far.yaml"
    bad.write_text(load_problem("empty").to_yaml().replace("start:\n- 0.0", "start:\n- 1.0e154"))
    assert "1.0e154" in bad.read_text()
    r = run_cli("simulate", "--problem", str(bad), "--out-dir", str(tmp_path), "--quiet")
    assert r.returncode == 2
    assert one_line(r) == (
        "diffsim simulate: error: start[0]: must be in [-10000, 10000] m, got 1e154"
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["far.yaml"]


@pytest.mark.parametrize(
    "args",
    [
        ["simulate", "--seed", "x"],
        ["nope"],
        [],
        ["simulate", "--bogus"],
        ["bench", "--repeats", "0"],
    ],
)
def test_argparse_errors_are_one_line(args):
    r = run_cli(*args)
    assert r.returncode == 2
    assert one_line(r).startswith("diffsim")


def test_staging_rolls_back_a_failed_move(tmp_path):
    from diffsim_env._staging import staged_outputs

    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "x.txt").write_text("old")
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "y.txt").mkdir()  # a directory where a file goes
    with (
        pytest.raises(IsADirectoryError),
        staged_outputs(tmp_path, ["a/x.txt", "c/z.txt", "b/y.txt"]) as paths,
    ):
        for p in paths.values():
            p.write_text("new")
    assert (tmp_path / "a" / "x.txt").read_text() == "old"
    assert not (tmp_path / "c").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "b"]
    with staged_outputs(tmp_path, ["a/x.txt", "c/z.txt"]) as paths:
        for p in paths.values():
            p.write_text("new")
    assert (tmp_path / "a" / "x.txt").read_text() == "new"
    assert (tmp_path / "c" / "z.txt").read_text() == "new"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".diffsim-")]


def test_a_diverged_log_is_named_by_tick_and_signal():
    from diffsim_env.cli import check_finite_log

    sim = Simulator("ideal", seed=0)
    sim.run()
    log = sim.log()
    check_finite_log(log, load_problem("ideal"))
    log["v"][7] = np.inf
    with pytest.raises(RuntimeError, match="the simulation diverged: v is inf at tick 7"):
        check_finite_log(log, load_problem("ideal"))
    # Dead reckoning has no covariance: its NaN columns are not a divergence.
    sim = Simulator("dead_reckoning", seed=0)
    sim.run()
    check_finite_log(sim.log(), load_problem("dead_reckoning"))


# ---- 3. Ctrl-C ----------------------------------------------------------------------------
#
# Why these tests once failed under load with the child printing nothing at all: a child
# inherits its signal dispositions, and a test run started in the background by a
# non-interactive shell (``pytest ... &``, as a loaded CI machine or a harness does) has SIGINT
# ignored; Python then installs no KeyboardInterrupt handler, so the child ran its minutes of
# work to the end and printed nothing (the tune test: the tuner's 6 s time-out, then exit 0).
# Rerun in a foreground shell, they passed. And the signal was sent a fixed delay after a
# READY printed *before* the call, so on a loaded machine it could land before the call (or
# before the ``try``). Now every child starts with SIGINT at its default (Python's handler
# installed), and the signal is sent once the child is inside the call: a watcher thread
# prints READY once the main thread has set the flag just before calling the core function
# (see ``INSIDE`` below), and the profiler's event for the call tells whether the call itself
# answered the interrupt.


def _sigint_default() -> None:
    """In the child, before exec: SIGINT at its default, whatever the test run inherited."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def spawn(argv: list[str], **kw) -> subprocess.Popen:
    """A child process with SIGINT at its default disposition."""
    return subprocess.Popen(
        argv,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_sigint_default,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
        **kw,
    )


#: Child-side helper: run ``call(*args)`` (a core function that releases the GIL, called with
#: no Python frame in between) and print READY from a watcher thread once the main thread is
#: inside it: the flag is set by the instruction just before the call, and no thread switch
#: can happen between the two (the interpreter only switches at its periodic checks, the next
#: of which is after the call). Whether the call itself raised the interrupt (it answered
#: Ctrl-C) or returned and the interpreter raised it after (it did not) is told by the
#: profiler's event for it (``c_exception`` or ``c_return``), recorded by C code only
#: (``print`` into a ``StringIO``), so no wall time enters the verdict. Each script calls its
#: function once with tiny arguments first, so that nothing lazy (Python code) runs inside
#: the call: under load a watcher once ran inside rust-numpy's first import of NumPy's C API,
#: and the interrupt there was a panic (the module now makes that import when it loads).
INSIDE = """
import functools, io, sys, threading, time

_entering = False

def _watch():
    while not _entering:
        time.sleep(0.001)
    print("READY", flush=True)

def interrupt_inside(call, *args):
    global _entering
    threading.Thread(target=_watch, daemon=True).start()
    events = io.StringIO()
    try:
        sys.setprofile(functools.partial(print, file=events))
        _entering = True
        return call(*args)
    except KeyboardInterrupt:
        sys.setprofile(None)
        mine = [e.split() for e in events.getvalue().splitlines() if e.endswith(repr(call))]
        raised = any("c_exception" in e for e in mine)
        print("INTERRUPTED" if raised else "RETURNED, then interrupted", flush=True)
    finally:
        sys.setprofile(None)
"""


def interrupt_inside(script: str) -> tuple[str, int]:
    """Run ``script`` (which calls ``interrupt_inside``), send SIGINT at its READY; return its
    output and exit code. No time is asserted: the call's work (minutes of episodes,
    millions of ticks) is what shows it stopped early, whatever the machine."""
    # The scripts name test data relative to the repository; the child may run anywhere.
    script = textwrap.dedent(script).replace('"tests/data/', f'"{DATA_DIR}/')
    p = spawn([sys.executable, "-c", INSIDE + script])
    out = []
    for line in p.stdout:
        out.append(line)
        if line.strip() == "READY":
            p.send_signal(signal.SIGINT)
            break
    rest, err = p.communicate(timeout=600)
    return "".join(out) + rest + err, p.returncode


def test_ctrl_c_stops_a_long_batch_rollout():
    out, rc = interrupt_inside(
        """
        import numpy as np, diffsim_env
        from diffsim_env import _core
        p = diffsim_env.load_problem("tune_benchmark")
        gains = np.ascontiguousarray(np.tile(p.gains, (64, 1)))
        seeds = np.arange(60000, dtype=np.uint64)   # 3.8M episodes, minutes of work
        _core.batch_rollout(p, gains[:1], seeds[:1], None)  # warm-up (see INSIDE)
        interrupt_inside(_core.batch_rollout, p, gains, seeds, None)
        print("returned")
        """
    )
    assert "INTERRUPTED" in out and rc == 0, out


def test_ctrl_c_stops_a_long_run():
    out, rc = interrupt_inside(
        """
        import diffsim_env
        d = diffsim_env.load_problem("empty").to_dict()
        d["time_step"], d["sim_time"] = 1e-4, 999.0      # 1e7 ticks, seconds of work
        sim = diffsim_env.Simulator(d, seed=0, log=False)
        interrupt_inside(sim._sim.run)
        print("at tick", sim.k, "of", sim.n_ticks)
        """
    )
    assert "INTERRUPTED" in out and rc == 0, out
    k, n = (int(x) for x in out.split("at tick")[1].split("of"))
    assert 0 < k < n


def test_ctrl_c_stops_a_long_identification():
    # 50 logs of 20,000 ticks (1e6 ticks, the most of one log): about 10 likelihood
    # evaluations of 1e6 ticks uninterrupted. The verdict is whether the call raised.
    out, rc = interrupt_inside(
        """
        import numpy as np, diffsim_env
        from diffsim_env import _core
        from diffsim_env.identify import experiment_array
        d = diffsim_env.load_problem("tests/data/active_model.yaml").to_dict()
        d["sim_time"] = 200.0
        p = diffsim_env.load_problem(d)
        sim = diffsim_env.Simulator(p, seed=1)
        sim.run()
        a = experiment_array(sim.log(), p.dt)
        _core.identify(p, [a[:300]], None, None)  # warm-up (see INSIDE)
        interrupt_inside(_core.identify, p, [a] * 50, None, None)
        """
    )
    assert "INTERRUPTED" in out and rc == 0, out


def test_ctrl_c_stops_a_long_design():
    # 2000 candidate tracks x 16 noise realizations.
    out, rc = interrupt_inside(
        """
        import numpy as np, diffsim_env
        from diffsim_env import _core
        p = diffsim_env.load_problem("random_tracks").to_dict()
        p["randomize"] = {"track": p["randomize"]["track"]}
        p = diffsim_env.load_problem(p)
        seeds = np.arange(2000, dtype=np.uint64)
        _core.design_rank(p, None, seeds[:2], None, "D", 1, None, None)  # warm-up (see INSIDE)
        interrupt_inside(_core.design_rank, p, None, seeds, None, "D", 16, None, None)
        """
    )
    assert "INTERRUPTED" in out and rc == 0, out


def test_ctrl_c_stops_long_sensitivities():
    # 4000 seeds of the loop's model over dual numbers (in units of 32 seeds).
    out, rc = interrupt_inside(
        """
        import numpy as np, diffsim_env
        from diffsim_env import _core
        p = diffsim_env.load_problem("tests/data/active_model.yaml")
        seeds = np.arange(4000, dtype=np.uint64)
        _core.sensitivities(p, ["robot.wheel_radius"], seeds[:1], None, False)  # warm-up
        interrupt_inside(_core.sensitivities, p, ["robot.wheel_radius"], seeds, None, False)
        """
    )
    assert "INTERRUPTED" in out and rc == 0, out


def test_sensitivities_in_units_are_the_whole_call_bit_for_bit():
    p = load_problem("random_tracks")
    seeds = np.arange(70, dtype=np.uint64)  # three units of 32 seeds
    whole = [diffsim_env.sensitivities(p, ["robot.slip_r"], [s]) for s in seeds[[0, 33, 69]]]
    units = diffsim_env.sensitivities(p, ["robot.slip_r"], seeds)
    for row, one in zip((0, 33, 69), whole, strict=True):
        assert np.array_equal(units["metrics"][row], one["metrics"][0])
        assert np.array_equal(units["metrics_jac"][row], one["metrics_jac"][0])


#: Child-side: ``diffsim`` with every named core function printing READY (once) on stdout when
#: it is entered, so a test sends its signal once the command is inside its long work.
CLI_MARKED = """
import sys
from diffsim_env import _core
from diffsim_env.cli import main

def marked(f):
    def call(*a, **k):
        print("READY", flush=True)
        return f(*a, **k)
    return call

for name in sys.argv[1].split(","):
    setattr(_core, name, marked(getattr(_core, name)))
raise SystemExit(main(sys.argv[2:]))
"""


def run_marked_cli(functions: str, *args: str, sig=signal.SIGINT) -> tuple[str, str, int]:
    """``diffsim ARGS`` with ``functions`` marked; ``sig`` sent at the first READY."""
    p = spawn([sys.executable, "-c", CLI_MARKED, functions, *args])
    for line in p.stdout:
        if line.strip() == "READY":
            p.send_signal(sig)
            break
    out, err = p.communicate(timeout=600)
    return out, err, p.returncode


def test_ctrl_c_stops_tune_with_one_line(tmp_path):
    pytest.importorskip("optuna")
    # 1000 trials of 100,000 episodes would take hours; --timeout 0: no time limit.
    _, err, rc = run_marked_cli(
        "batch_rollout,sensitivities",
        "tune",
        "--trials",
        "1000",
        "--realizations",
        "100000",
        "--timeout",
        "0",
        "--output",
        str(tmp_path / "tune"),
        "--quiet",
    )
    lines = [x for x in err.splitlines() if x.strip()]
    assert rc == 130 and lines == ["diffsim tune: interrupted"], err
    assert not (tmp_path / "tune").exists()


def test_signals_of_the_module_still_work_after_interrupts():
    # A rollout after an interrupted one in the same process runs normally (no stuck flag).
    out = batch_rollout("ideal", load_problem("ideal").gains, [0, 1])
    assert np.isfinite(out["tracking_cost"]).all()
    assert diffsim_env.bundled_problems()


@pytest.mark.parametrize("bad", [[True] * 7, np.ones(7, bool), [1j] * 7, np.ones(7, complex)])
def test_gains_refuse_bools_and_complex(bad):
    sim = Simulator("ideal", seed=0)
    with pytest.raises(TypeError, match="gains: expected real numbers"):
        sim.set_gains(bad)
    with pytest.raises(TypeError, match="gains: expected real numbers"):
        load_problem("ideal").with_gains(bad)


@pytest.mark.parametrize("bad", [(True, False), (1j, 0.0), np.array([1, 0], bool)])
def test_wheel_commands_refuse_bools_and_complex(bad):
    with pytest.raises(TypeError, match="wheel_cmd: expected real numbers"):
        Simulator("ideal", seed=0).tick(bad)


def test_a_seed_whose_task_cannot_be_drawn_raises_at_reset():
    # Found by the fuzz target: seed 0 draws (checked at load time), seed 1 cannot.
    p = load_problem(os.path.join(os.path.dirname(__file__), "data", "undrawable_seeds.yaml"))
    p.episode(0)
    with pytest.raises(ValueError, match=r"randomize\.track: no feasible track for seed 1 "):
        p.episode(1)
    sim = Simulator(p, seed=0, log=False)
    with pytest.raises(ValueError, match=r"randomize\.track: no feasible track for seed 1 "):
        sim.reset(1)
    with pytest.raises(RuntimeError, match="the last reset failed"):
        sim.run()
    sim.reset(2)
    assert math.isfinite(sim.run()["tracking_cost"])
    env = gym.make("diffsim_env:DiffDriveWheels-v0", problem=p).unwrapped
    with pytest.raises(ValueError, match="for seed 1 "):
        env.reset(seed=1)
    with pytest.raises(RuntimeError, match=r"call reset\(\) first"):
        env.step(np.zeros(2, np.float32))
    envs = DiffDriveVectorEnv("DiffDriveWheels-v0", num_envs=3, problem=p)
    with pytest.raises(ValueError, match=r"for seed 1 .*\(sub-environment 1\)"):
        envs.reset(seed=0)  # sub-environment i gets seed i
    with pytest.raises(RuntimeError, match=r"call reset\(\) first"):
        envs.step(np.zeros((3, 2), np.float32))
    with pytest.raises(ValueError, match=r"for seed 8 .*seeds\[1\] = 8"):
        batch_rollout(p, p.gains, [0, 8, 2])


def test_an_endless_file_is_an_error_not_a_hang():
    # An endless file would never end: the read stops at the size limit and says so.
    with pytest.raises(ValueError, match="larger than a problem may be"):
        Problem.from_file("/dev/zero")


def test_ctrl_c_during_diffsim_identify_is_one_line_and_leaves_no_output(tmp_path):
    from diffsim_env.logs import write_log_csv

    model = os.path.join(DATA_DIR, "active_model.yaml")
    # Forty distinct logs (the same log twice is refused: its information would count twice).
    logs = []
    for seed in range(1, 41):
        sim = Simulator(model, seed=seed)
        sim.run()
        logs.append(tmp_path / f"log{seed}.csv")
        write_log_csv(logs[-1], sim.log())
    out = tmp_path / "identified"
    args = ["identify", *map(str, logs), "--problem", model]
    _, err, rc = run_marked_cli("identify", *args, "--output", str(out))
    lines = [x for x in err.splitlines() if x.strip()]
    assert rc == 130 and lines == ["diffsim identify: interrupted"], err
    assert not out.exists()


@pytest.mark.parametrize("text", ["x" * 300, "x" * 100_000, "y" * 300 + ".yaml", "a\0b"])
def test_a_problem_name_the_system_cannot_look_up_is_a_value_error_naming_it(text):
    # Issue 33, point 2: a very long string was an OSError (ENAMETOOLONG) from the lookup.
    from diffsim_env.problem import load_problem

    with pytest.raises(ValueError, match=r"^problem: ") as e:
        load_problem(text)
    assert len(str(e.value)) < 300 and "\n" not in str(e.value)
