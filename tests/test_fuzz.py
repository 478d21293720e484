"""Property tests (Hypothesis) over the problem schema, actions and constructor arguments.

The promise under test: any input either raises ``ValueError`` or ``TypeError`` whose message
starts with the field or argument it is about, or gives finite outputs; never a crash, a hang
or a NaN. Bounded to about a minute in all (``max_examples`` below); set
``HYPOTHESIS_PROFILE=long`` for a longer hunt.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from diffsim_env import DiffDriveVectorEnv, Problem, Simulator, bundled_problems, load_problem
from diffsim_env.envs.gains import DiffDriveGainsEnv
from diffsim_env.envs.wheels import DiffDriveWheelsEnv

settings.register_profile(
    "ci", max_examples=2000, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile(
    "long", max_examples=20000, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

SECTIONS = (
    "(document)",
    "sim_time",
    "time_step",
    "environment",
    "start",
    "goal",
    "planner",
    "controller",
    "robot",
    "estimator",
    "randomize",
    "gains",
)
#: Signals that are NaN by definition with dead reckoning (no covariance).
NO_COVARIANCE = {"detS", "P00", "P01", "P02", "P10", "P11", "P12", "P20", "P21", "P22"}
BASES = {name: load_problem(name).to_dict() for name in bundled_problems()}

EXTREMES = [0.0, -0.0, 1e308, -1e308, 1e-300, 1e154, 1e-100, 1e4, -1e4, 1e-4, 0.5, 1.0, 100.0]
numbers = st.one_of(
    st.sampled_from(EXTREMES),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-1e5, 1e5),
    st.integers(-(10**20), 10**20),
)
leaf = st.one_of(
    numbers,
    st.booleans(),
    st.none(),
    st.text(max_size=4),
    st.complex_numbers(max_magnitude=10),
    st.lists(numbers, max_size=4),
    st.dictionaries(st.text(max_size=3), numbers, max_size=2),
)


def leaves(d: Any, path: tuple = ()) -> list[tuple]:
    """Paths of every value (inner ones too) of a nested dict/list."""
    out = [path] if path else []
    if isinstance(d, dict):
        for k, v in d.items():
            out += leaves(v, (*path, k))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            out += leaves(v, (*path, i))
    return out


def set_path(d: Any, path: tuple, value: Any) -> None:
    for k in path[:-1]:
        d = d[k]
    if value is _DELETE:
        del d[path[-1]]
    else:
        d[path[-1]] = value


_DELETE = object()


@st.composite
def problems(draw: Any) -> dict[str, Any]:
    """A bundled problem with one to three values replaced (or removed, or a key added)."""
    import copy

    d = copy.deepcopy(BASES[draw(st.sampled_from(sorted(BASES)))])
    for _ in range(draw(st.integers(1, 3))):
        paths = leaves(d)
        path = draw(st.sampled_from(paths))
        how = draw(st.integers(0, 9))
        if how == 0 and isinstance(path[-1], str):
            set_path(d, path, _DELETE)
        elif how == 1 and isinstance(path[-1], str):
            set_path(d, (*path[:-1], draw(st.text(min_size=1, max_size=5))), 1.0)
        else:
            set_path(d, path, draw(leaf))
    return d


def assert_named(e: Exception, names: tuple[str, ...]) -> None:
    msg = str(e)
    head = msg.partition(":")[0]
    # A key that is not in the schema is itself the field named.
    named = any(head.startswith(n) for n in names) or ": unknown key" in msg
    assert named and (head or ": unknown key" in msg), f"{type(e).__name__}: {msg}"
    assert len(msg) < 2000 and "\n" not in msg, msg


def assert_finite_record(rec: dict[str, float], dr: bool) -> None:
    for name, v in rec.items():
        if dr and name in NO_COVARIANCE:
            continue
        assert math.isfinite(v), f"{name} = {v}"


@given(problems())
def test_problem_schema_named_error_or_finite(d):
    try:
        p = load_problem(d)
    except (ValueError, TypeError) as e:
        # An unknown top-level key with a value of the wrong type is named by itself.
        assert_named(e, SECTIONS + tuple(str(k) for k in d))
        return
    dr = p.to_dict()["estimator"]["type"] == "dr"
    try:
        sim = Simulator(p, seed=1, log=False)
    except ValueError as e:
        # A randomization that draws seed 0's task (checked at load) but not seed 1's: a
        # named error at reset, as promised (e.g. a 10 km arena of tracks too long to fit).
        assert p.randomized and str(e).startswith("randomize.track: no feasible track"), e
        return
    umax = p.max_wheel_speed
    for k in range(min(p.n_ticks, 60)):
        cmd = None if k % 2 == 0 else (umax, -umax)
        assert_finite_record(sim.tick(cmd), dr)
    m = sim.metrics()
    assert all(math.isfinite(float(v)) for v in m.values()), m
    if p.controller_type == "mpc":
        # The gain action has no meaning for MPC: refused by name; its residual env runs.
        with pytest.raises(ValueError, match="its controller is MPC"):
            DiffDriveGainsEnv(problem=p)
        env, action = DiffDriveWheelsEnv(problem=p, residual=True), np.ones(2, np.float32)
    else:
        env, action = DiffDriveGainsEnv(problem=p), np.ones(7, np.float32)
    try:
        obs, _ = env.reset(seed=2)
    except ValueError as e:
        assert p.randomized and str(e).startswith("randomize.track: no feasible track"), e
        return
    for _ in range(3):
        obs, r, term, trunc, _ = env.step(action)
        assert np.isfinite(obs).all() and math.isfinite(r)
        if term or trunc:
            break


yaml_text = st.text(
    alphabet=st.sampled_from(list("abcdefgkmnprstuvwxy_:-[]{},.0123456789 \n#!&*'\"eE+")),
    max_size=300,
)


@given(yaml_text)
def test_yaml_text_is_a_named_error_or_a_problem(text):
    try:
        Problem.from_yaml(text)
    except ValueError as e:
        assert_named(e, SECTIONS)


def action_values() -> st.SearchStrategy:
    floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
    elems = st.one_of(floats, st.integers(-(2**70), 2**70), st.booleans(), st.complex_numbers())
    arrays = st.one_of(
        st.lists(st.floats(-2, 2), min_size=2, max_size=2).map(lambda v: np.array(v, np.float32)),
        st.lists(floats, min_size=0, max_size=3).map(lambda v: np.array(v, np.float64)),
        st.lists(st.integers(-3, 3), min_size=2, max_size=2).map(np.array),
        st.lists(st.booleans(), min_size=2, max_size=2).map(np.array),
        st.lists(st.complex_numbers(), min_size=2, max_size=2).map(np.array),
        st.lists(floats, min_size=2, max_size=2).map(lambda v: np.array(v, dtype=object)),
        st.lists(st.floats(-2, 2), min_size=4, max_size=4).map(lambda v: np.array(v).reshape(2, 2)),
    )
    return st.one_of(
        arrays,
        st.lists(elems, max_size=3),
        st.tuples(elems, elems),
        elems,
        st.text(max_size=2),
        st.none(),
        st.lists(st.lists(st.floats(-1, 1), max_size=2), max_size=2),
    )


@given(action_values())
@settings(suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
def test_single_and_vector_env_agree_on_every_action(action):
    single = DiffDriveWheelsEnv(problem="feasible")
    single.reset(seed=0)
    vector = DiffDriveVectorEnv("DiffDriveWheels-v0", num_envs=1, problem="feasible")
    vector.reset(seed=0)
    outcomes = []
    for step in (lambda: single.step(action), lambda: vector.step([action])):
        try:
            out = step()
        except (ValueError, TypeError) as e:
            assert "action" in str(e).split(":", 1)[0], str(e)
            outcomes.append("refused")
        else:
            obs, r = np.asarray(out[0]), np.asarray(out[1])
            assert np.isfinite(obs).all() and np.isfinite(r).all()
            outcomes.append(np.asarray(out[0]).reshape(-1).tolist())
    assert outcomes[0] == outcomes[1], (action, outcomes)


ARG_VALUES = st.one_of(
    numbers,
    st.booleans(),
    st.none(),
    st.text(max_size=3),
    st.lists(numbers, max_size=8),
    st.lists(st.integers(-5, 10**8), max_size=4),
    st.lists(st.floats(0, 1e5), min_size=7, max_size=7),
)
ARGS = [
    "decision_ticks",
    "reward_scale",
    "action_penalty",
    "collision_penalty",
    "lookahead",
    "gain_low",
    "gain_high",
]


@given(
    st.dictionaries(st.sampled_from(ARGS), ARG_VALUES, min_size=1, max_size=3),
    st.sampled_from(["single", "vector"]),
)
def test_constructor_arguments_named_error_or_finite(kwargs, where):
    try:
        if where == "single":
            env = DiffDriveGainsEnv(problem="feasible", **kwargs)
            obs, _ = env.reset(seed=0)
        else:
            env = DiffDriveVectorEnv("DiffDriveGains-v0", num_envs=2, problem="feasible", **kwargs)
            obs, _ = env.reset(seed=0)
    except (ValueError, TypeError) as e:
        assert_named(e, (*kwargs, "gain_bounds"))
        return
    a = np.ones(7, np.float32) if where == "single" else np.ones((2, 7), np.float32)
    for _ in range(3):
        obs, r, term, trunc, _ = env.step(a)
        assert np.isfinite(obs).all() and np.isfinite(r).all()
        if np.any(term) or np.any(trunc):
            break


@pytest.mark.parametrize("n", [1, 3])
def test_every_bundled_problem_runs_finite_through_the_vector_env(n):
    for name in bundled_problems():
        mpc = load_problem(name).controller_type == "mpc"
        env_id, dim = ("DiffDriveWheels-v0", 2) if mpc else ("DiffDriveGains-v0", 7)
        envs = DiffDriveVectorEnv(env_id, num_envs=n, problem=name)
        envs.reset(seed=0)
        for _ in range(60):
            obs, r, *_ = envs.step(np.ones((n, dim), np.float32))
            assert np.isfinite(obs).all() and np.isfinite(r).all(), name
