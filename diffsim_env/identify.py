"""System identification of the true robot from experiment logs (``diffsim identify``).

The estimator (maximum likelihood through an EKF whose process noise is the slip's own
covariance, exact Jacobians, Fisher information) lives in the Rust core (``src/identify.rs``);
this module reads the logs, checks them, and writes the outputs.
"""

from __future__ import annotations

import re
import stat
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

import diffsim_env._core as _core
from diffsim_env.logs import LogError, strict_json
from diffsim_env.problem import ProblemLike, load_problem
from diffsim_env.resample import STEP_RTOL, Stream, check_increasing, resample, step_summary

#: What a real robot records: the only columns identification reads.
EXPERIMENT_COLUMNS = ("t", "ur_cmd", "ul_cmd", "ur_hat", "ul_hat", "meas_x", "meas_y", "meas_theta")
#: Parameters that can be identified (``robot.slip`` is one half-width for both wheels; the
#: ``sensors.*`` noise levels are the sensors' true standard deviations) and the default set
#: (the robot's four); defined in the core.
_ALL, _DEFAULT = _core.identify_parameters()
_RANGES = dict(_core.identify_parameter_ranges())
PARAMETERS: tuple[str, ...] = tuple(_ALL)
DEFAULT_PARAMETERS: tuple[str, ...] = tuple(_DEFAULT)
#: The actuation delay in whole ticks: an integer, identified by profiling the likelihood over
#: ``0..max_delay`` (the other parameters fitted at each candidate), with no Fisher std.
DELAY_PARAMETER = "robot.delay_ticks"
#: The largest delay the profile tries by default, in ticks (60 ms at 100 Hz).
DEFAULT_MAX_DELAY = 6
#: The sensors' three noise levels, identified from the encoder residuals and the innovations.
NOISE_PARAMETERS: tuple[str, ...] = tuple(n for n in PARAMETERS if n.startswith("sensors."))


#: Largest log file identification reads, in bytes (512 MiB: about 600,000 rows of a
#: ``diffsim simulate`` log, 100 minutes of a robot logging at 100 Hz).
MAX_LOG_BYTES = 1 << 29


def _log_text(path: Path) -> str:
    """A log file's text: a regular file, within :data:`MAX_LOG_BYTES`, UTF-8 text."""
    try:
        st = path.stat()
    except FileNotFoundError:
        raise LogError(f"{path}: does not exist") from None
    except OSError as e:
        raise LogError(f"{path}: cannot read: {e.strerror or e}") from None
    if stat.S_ISDIR(st.st_mode):
        raise LogError(f"{path}: is a directory, not a log file")
    if not stat.S_ISREG(st.st_mode):
        raise LogError(f"{path}: is not a regular file (a FIFO, a device or a socket?)")
    if st.st_size > MAX_LOG_BYTES:
        raise LogError(
            f"{path}: {st.st_size} bytes is larger than a log may be ({MAX_LOG_BYTES} bytes)"
        )
    try:
        with path.open("rb") as f:
            # Sized by the file (a read of the limit would allocate the limit at once).
            data = f.read(st.st_size + 1)
            if len(data) > st.st_size:  # it grew since stat
                data += f.read(MAX_LOG_BYTES + 1 - len(data))
    except OSError as e:
        raise LogError(f"{path}: cannot read: {e.strerror or e}") from None
    if len(data) > MAX_LOG_BYTES:  # it grew since stat
        raise LogError(f"{path}: is larger than a log may be ({MAX_LOG_BYTES} bytes)")
    try:
        if b"\0" in data:
            raise UnicodeDecodeError("utf-8", data, data.index(b"\0"), data.index(b"\0") + 1, "")
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise LogError(
            f"{path}: is not a text file (byte {e.start} is not UTF-8 text: a binary file?)"
        ) from None


#: Most columns a log may have (checked on its header, before any row is parsed: a row is
#: parsed into memory proportional to its width). A ``diffsim simulate`` log has 56.
MAX_LOG_COLUMNS = 512


def _bad_cell(path: Path, rows: list[str], idx: list[int], names: list[str]) -> LogError:
    """The first cell of the read columns that is not a number, as a :class:`LogError`
    naming the file, the row (from 1, the header not counted) and the column."""
    for r, line in enumerate(rows, start=1):
        cells = line.split(",")
        for i in idx:
            cell = cells[i].strip()
            if not cell:
                return LogError(
                    f"{path}: row {r}, column {names[i]}: an empty cell (a missing value: "
                    "write nan, and a tick without a pose measurement has all three meas_* nan)"
                )
            try:
                float(cell)
            except ValueError:
                text = cell if len(cell) <= 40 else cell[:37] + "..."
                return LogError(f"{path}: row {r}, column {names[i]}: {text!r} is not a number")
    return LogError(f"{path}: not a numeric CSV")


def read_log(path: str | Path, columns: Sequence[str] | None = None) -> dict[str, np.ndarray]:
    """The columns of a CSV log written by ``diffsim simulate`` (or any CSV with a header): a
    regular UTF-8 text file of at most :data:`MAX_LOG_BYTES` bytes, :data:`MAX_LOG_COLUMNS`
    columns and ``MAX_EXPERIMENT_TICKS`` (1,000,000) rows.

    With ``columns``, only those of them the header names are parsed (the others may hold
    anything: they are never read); without, every column must be numeric. The handling
    (``docs/plant.md``, "The log file"): a UTF-8 byte-order mark is skipped; lines end in
    LF, CRLF or CR; empty or blank lines at the end are ignored, anywhere else they are an
    error; every row has as many cells as the header has names; a read cell is a number
    (``nan``, ``inf`` included), never empty, and ``#`` is no comment. Errors name the file
    and the row (from 1, the header not counted)."""
    path = Path(path)
    text = _log_text(path).removeprefix("\ufeff")
    # Counted before anything is split or parsed, which takes several times the text's memory.
    ends = text.count("\n") + text.count("\r") - text.count("\r\n")
    rows_n = max(ends - 1, 0) + (not text.endswith(("\n", "\r")) and ends > 0)
    if rows_n > _core.MAX_EXPERIMENT_TICKS:
        raise LogError(
            f"{path}: {rows_n} rows is more than an experiment may have "
            f"({_core.MAX_EXPERIMENT_TICKS} ticks)"
        )
    if "\r" in text:
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    header, _, body = text.partition("\n")
    width = header.count(",") + 1
    if width > MAX_LOG_COLUMNS:
        raise LogError(
            f"{path}: the header has {width} columns, more than a log may have ({MAX_LOG_COLUMNS})"
        )
    names = [h.strip() for h in header.split(",")]
    if not header.strip() or len(set(names)) != len(names):
        raise LogError(f"{path}: the first line must be a header of distinct column names")
    rows = body.split("\n")
    while rows and not rows[-1].strip():
        rows.pop()
    if not rows:
        raise LogError(f"{path}: has a header but no rows of data")
    for r, line in enumerate(rows, start=1):
        if line.count(",") != width - 1:
            if not line.strip():
                raise LogError(f"{path}: row {r} is empty (a blank line among the rows)")
            raise LogError(
                f"{path}: row {r} has {line.count(',') + 1} cells under {width} column names"
            )
    wanted = names if columns is None else [c for c in columns if c in names]
    idx = [names.index(c) for c in wanted]
    if not idx:
        return {}
    try:
        data = np.loadtxt(rows, delimiter=",", comments=None, usecols=idx, ndmin=2, dtype=float)
    except ValueError:
        raise _bad_cell(path, rows, idx, names) from None
    return {n: data[:, j] for j, n in enumerate(wanted)}


def _check_values(cols: np.ndarray, name: str) -> None:
    """The experiment columns' values (``(T, 8)``, as :data:`EXPERIMENT_COLUMNS`): finite
    commands and encoder readings, measurements all NaN or all finite, at least
    ``MIN_MEASURED_TICKS`` measured rows; else a LogError naming the row (from 1)."""
    meas = cols[:, 5:8]
    unmeasured = np.isnan(meas).all(axis=1)
    bad = ~np.isfinite(cols)
    bad[unmeasured, 5:8] = False
    if bad.any():
        row = int(np.argmax(bad.any(axis=1)))
        i = int(np.argmax(bad[row]))
        why = (
            " (a tick without a pose measurement has all three of meas_x, meas_y, meas_theta NaN)"
            if i >= 5
            else ""
        )
        raise LogError(
            f"{name}: row {row + 1} has a non-finite {EXPERIMENT_COLUMNS[i]} ({cols[row, i]}){why}"
        )
    measured = len(cols) - int(unmeasured.sum())
    if measured < _core.MIN_MEASURED_TICKS:
        which = "none" if measured == 0 else f"only {measured}"
        raise LogError(
            f"{name}: {which} of its {len(cols)} rows have a pose measurement (meas_x, meas_y, "
            f"meas_theta not NaN); identification needs at least {_core.MIN_MEASURED_TICKS}"
        )


def experiment_array(log: dict[str, np.ndarray], dt: float, name: str = "log") -> np.ndarray:
    """The ``(T, 7)`` array the core fits (commands, encoders, measurements), after checks.

    A tick without a pose measurement (a pose sensor slower than the control loop, a dropped
    frame) has all three of ``meas_x, meas_y, meas_theta`` NaN: identification predicts it
    only. Raises :class:`LogError` naming the log and the problem: missing columns, fewer than
    3 rows, a time column whose step is not the problem's, NaN or inf in any other needed
    column or in only part of a measurement, fewer than ``MIN_MEASURED_TICKS`` (3) measured
    ticks.
    """
    t = _time_column(log, name)
    cols = np.column_stack([np.asarray(log[c], dtype=float) for c in EXPERIMENT_COLUMNS])
    _check_values(cols, name)
    steps = np.diff(t)
    if not _exact_steps(steps, dt):
        i = int(np.argmax(np.abs(steps - dt)))
        raise LogError(
            f"{name}: time step {steps[i]:.6g} s at row {i + 2} does not match the problem's "
            f"time_step {dt:.6g} s"
        )
    return np.ascontiguousarray(cols[:, 1:])


def _time_column(log: dict[str, np.ndarray], name: str) -> np.ndarray:
    """The log's time column, once every column identification reads is there and it has at
    least 3 rows; a :class:`LogError` naming the log otherwise."""
    missing = [c for c in EXPERIMENT_COLUMNS if c not in log]
    if missing:
        raise LogError(f"{name}: missing column(s) {', '.join(missing)}")
    t = np.asarray(log["t"], dtype=float)
    if len(t) < 3:
        raise LogError(f"{name}: needs at least 3 rows, got {len(t)}")
    return t


def _exact_steps(steps: np.ndarray, dt: float) -> bool:
    return bool(np.allclose(steps, dt, rtol=STEP_RTOL, atol=1e-9))


def experiment(
    log: dict[str, np.ndarray], dt: float, name: str = "log"
) -> tuple[np.ndarray, str | None]:
    """The ``(T, 7)`` array the core fits from a log's columns, resampled onto the problem's
    time step when its time column is another's or jitters; and the line that says so
    (``None`` for a log at the problem's step, used as it is: :func:`experiment_array`).

    Resampled (:func:`diffsim_env.resample.resample`): the grid starts at the first row;
    commands held, encoder speeds and poses interpolated, a tick without a pose row within
    half a tick predicted only. Raises :class:`LogError` naming the log and the row (from 1):
    time that does not increase, a gap of more than ``MAX_GAP_TICKS`` (5) ticks, and the
    checks of :func:`experiment_array`."""
    t = _time_column(log, name)

    def row(i: int) -> str:
        return f"row {i + 1}"

    check_increasing(Stream(t, np.empty((len(t), 0)), "rows", row), name)
    if _exact_steps(np.diff(t), dt):
        return experiment_array(log, dt, name), None
    cols = np.column_stack([np.asarray(log[c], dtype=float) for c in EXPERIMENT_COLUMNS])
    _check_values(cols, name)
    posed = ~np.isnan(cols[:, 5])
    grid, what = resample(
        Stream(t - t[0], cols[:, 1:3], "commands", row),
        Stream(t - t[0], cols[:, 3:5], "encoder speeds", row),
        Stream(
            t[posed] - t[0], cols[posed, 5:8], "poses", lambda i: row(int(np.flatnonzero(posed)[i]))
        ),
        dt,
        name,
    )
    note = (
        f"{name}: its time column is not at the problem's time_step {dt:.6g} s "
        f"(steps {step_summary(t)}): resampled from its {len(t)} rows onto {what}"
    )
    return experiment_array(grid, dt, name), note


def load_experiment(
    item: dict[str, np.ndarray] | str | Path,
    problem: Any,
    name: str,
    topics: Any = None,
) -> tuple[np.ndarray, str | None]:
    """One log (a dict of columns, a CSV path or a ROS 2 bag: a ``.mcap`` or ``.db3`` file or
    a bag directory) as the ``(T, 7)`` array the core fits, and the line saying how it was
    resampled (``None``: used as it is)."""
    if isinstance(item, str | Path):
        from diffsim_env import bags

        if bags.is_bag(Path(item)):
            streams, how = bags.read_bag(Path(item), topics, problem)
            grid, what = resample(*streams, problem.dt, name)
            note = (
                f"{name}: a ROS 2 bag, {how}; resampled onto the problem's time_step "
                f"{problem.dt:.6g} s from the first command (t = 0): {what}"
            )
            return experiment_array(grid, problem.dt, name), note
        item = read_log(item, EXPERIMENT_COLUMNS)
    return experiment(item, problem.dt, name)


def identify(
    problem: ProblemLike,
    logs: Sequence[dict[str, np.ndarray] | str | Path],
    params: Sequence[str] | None = None,
    validate: Sequence[dict[str, np.ndarray] | str | Path] = (),
    max_delay: int = DEFAULT_MAX_DELAY,
    experiments: Sequence[ProblemLike] | None = None,
    topics: str | dict[str, str] | None = None,
) -> dict[str, Any]:
    """Identify the true robot from experiment logs.

    Args:
        problem: the problem the experiments ran: its time step and wheel limit are taken as
            known, its estimator's noise levels too unless ``sensors.*`` are fitted (where they
            are the start), and robot parameters that are not fitted are held at its
            robot section's values. Fitted ones start from the data (least squares) or generic
            values, never from the robot section, which in a simulated experiment is the
            hidden truth; the estimator's model is the fallback start of r and L.
        logs: experiment logs (dicts of columns, CSV paths, or ROS 2 bags: a ``.mcap`` or
            ``.db3`` file or a bag directory); of a CSV log only :data:`EXPERIMENT_COLUMNS`
            are read. A tick without a pose measurement has all three ``meas_*`` NaN and is
            predicted only (its innovation NaN in ``traces``). A log whose time column jitters
            or has another step than the problem's, and every bag, is resampled onto the
            problem's time step (``resampled``, and a warning, say how).
        params: names from :data:`PARAMETERS` (default: radius, base, time constant, slip).
            With ``robot.delay_ticks`` (and at least one other), the actuation delay is
            profiled: the others are fitted for each delay ``0..max_delay`` ticks and the
            fit of the highest likelihood is kept. Without it, the delay is the problem's
            ``robot.delay_ticks`` (known, like the time step). With ``robot.motor_damping``
            the model's motor is second order (natural frequency ``1 / time_constant``) and
            its damping ratio is fitted; without it, the motor is the problem's: second order
            with its ``robot.motor_damping`` when it has one, else the first-order lag.
        validate: logs to score the identified model on (not fitted).
        max_delay: the largest delay the profile tries, in ticks (``[0, 10]``).
        experiments: per log, the problem it ran (default: ``problem`` for every log): the
            model check's bootstrap simulates each log's own experiment on the fitted robot.
        topics: for bags, the topic map: ``{"commands": TOPIC, "wheels": TOPIC, "pose":
            TOPIC, "right_joint": NAME, "left_joint": NAME}`` or the same as
            ``"commands=/cmd,wheels=/joint_states"``; a role not given is the bag's one topic
            of its types (:mod:`diffsim_env.bags`).

    Returns:
        ``estimates`` (``{name: {value, std, ci95, robust_std}}``: the Fisher (Cramér-Rao)
        standard deviation and its 95 % interval, within the schema's range (``near_bound``
        names the identifiable ones whose interval reached past a bound no robot can have,
        with a warning), and the sandwich standard deviation that does not rely on the
        Gaussian model of the slip; ``None`` where the data carries no
        information), ``fim``, ``loss`` and ``validation_loss`` (negative
        log-likelihood per measurement), ``warnings``, ``residual_rms``, ``model`` (the full
        robot), ``noise`` (encoder angle, position and heading noise: fitted or known),
        ``traces`` (per log: predicted poses, innovations and their std, motor
        outputs), ``converged``, ``iterations``; ``motor_damping`` (the model's damping
        ratio: fitted or the problem's; ``None`` for a first-order motor); ``delay_ticks`` (the model's delay: fitted or
        known) and, when it is fitted, ``estimates["robot.delay_ticks"]`` (its value; ``std``
        and ``ci95`` ``None``: an integer has no Fisher information) and ``delay_profile``
        (per candidate: ``ticks`` and the ``log_likelihood`` of its best fit, constant terms
        dropped; ``None`` where that fit failed).
        ``params``, ``values``, ``std``, ``fim`` are the continuous parameters'.
        ``model_check``: the residual tests of the fit (``tests``: per test its
        ``statistic``, ``threshold`` (and ``lower`` for a band), ``pass``, and on a failure
        its ``suggestion``), ``model_fits``, the false-alarm ``level`` and the bootstrap's
        ``replicates`` the thresholds come from, ``correlations`` for plots, and
        ``warning``: the one line of a failed check (also in ``warnings``). ``resampled``:
        one line per log that was resampled (first in ``warnings`` too). See
        ``docs/identification.md``.
    """
    p = load_problem(problem)
    if isinstance(params, str):
        raise TypeError("params: expected a list of parameter names, got a str")
    if isinstance(max_delay, bool) or not isinstance(max_delay, int | np.integer):
        raise TypeError(f"max_delay: expected an int, got {type(max_delay).__name__}")
    if max_delay < 0:
        raise ValueError(f"max_delay: must be in [0, 10] ticks, got {max_delay}")
    for arg, v in (("logs", logs), ("validate", validate)):
        if isinstance(v, str | Path | dict):
            raise TypeError(f"{arg}: expected a list of logs (paths or dicts of columns), got one")

    from diffsim_env import bags

    topic_map = bags.topic_map(topics)
    if topics is not None and not any(
        isinstance(x, str | Path) and bags.is_bag(Path(x)) for x in (*logs, *validate)
    ):
        raise ValueError("topics: given, but no log is a ROS 2 bag (.mcap, .db3, a bag directory)")
    notes: list[str] = []

    def arrays(items: Sequence[Any], what: str) -> list[np.ndarray]:
        out = []
        for i, item in enumerate(items):
            name = str(item) if isinstance(item, str | Path) else f"{what}[{i}]"
            a, note = load_experiment(item, p, name, topic_map)
            out.append(a)
            if note is not None:
                notes.append(note)
        return out

    exps = arrays(logs, "logs")
    if not exps:
        raise LogError("logs: at least one experiment log is needed")
    vals = arrays(validate, "validate")
    _refuse_repeats(logs, exps, validate, vals)
    names = {
        f"{what}[{i}]": str(x) if isinstance(x, str | Path) else f"{what}[{i}]"
        for what, items in (("logs", logs), ("validate", validate))
        for i, x in enumerate(items)
    }
    if experiments is not None:
        if isinstance(experiments, str | Path) or len(experiments) != len(exps):
            raise ValueError(
                f"experiments: expected one problem per log ({len(exps)}), got "
                f"{1 if isinstance(experiments, str | Path) else len(experiments)}"
            )
        runs = [load_problem(e) for e in experiments]
    else:
        runs = None
    try:
        res = _core.identify(
            p,
            exps,
            None if params is None else list(params),
            vals or None,
            int(max_delay),
            runs,
        )
    except ValueError as e:
        # The core names a log by its place (logs[0]); the user's name is its file.
        text = re.sub(r"^(logs|validate)\[\d+\]", lambda m: names.get(m[0], m[0]), str(e))
        raise LogError(text) from None

    def finite(x: float) -> float | None:
        return float(x) if np.isfinite(x) else None

    res["std"] = [finite(x) for x in res["std"]]
    res["covariance"] = [[finite(x) for x in row] for row in res["covariance"]]
    res["robust_std"] = [finite(x) for x in res["robust_std"]]
    est = {}
    res["near_bound"] = []
    for name, v, s, rs in zip(
        res["params"], res["values"], res["std"], res["robust_std"], strict=True
    ):
        est[name] = {"value": v, "std": s, "ci95": None, "robust_std": rs}
        if s is None:
            continue
        # The interval within the schema's range: no valid robot lies outside it. One that
        # reaches past a bound no robot can have (the upper one; a lower one above 0) is
        # said, so that the clipped interval is not read as the data's own.
        lo, hi = _RANGES[name]
        a, b = v - 1.96 * s, v + 1.96 * s
        if (
            name not in res["at_bound"]
            and not _not_identifiable(res, name)
            and (b > hi or (lo > 0 and a < lo))
        ):
            res["near_bound"].append(name)
            res["warnings"].append(
                f"{name}: its 95 % interval [{a:.6g}, {b:.6g}] reaches past the bound "
                f"{hi if b > hi else lo} of its range [{lo}, {hi}] (the data hardly tells it "
                "from a value no valid robot has)"
            )
        est[name]["ci95"] = [max(a, lo), min(b, hi)]
    profile = res.pop("delay_profile")
    if res["delay_fitted"]:
        res["delay_profile"] = [
            {"ticks": d, "log_likelihood": finite(-nll)} for d, nll in enumerate(profile)
        ]
        est[DELAY_PARAMETER] = {
            "value": res["delay_ticks"],
            "std": None,
            "ci95": None,
            "robust_std": None,
            "note": f"an integer: the best of the likelihood profile over 0..{max_delay} ticks "
            "(delay_profile), no Fisher standard deviation",
        }
    if res["model_check"]["warning"] is not None:
        res["warnings"].append(res["model_check"]["warning"])
    res["estimates"] = est
    res["fim"] = [[float(x) for x in row] for row in res["fim"]]
    res["logs"] = [
        str(x) if isinstance(x, str | Path) else f"logs[{i}]" for i, x in enumerate(logs)
    ]
    res["validation_logs"] = [
        str(x) if isinstance(x, str | Path) else f"validate[{i}]" for i, x in enumerate(validate)
    ]
    res["experiments"] = exps
    # How logs not at the problem's step (jittered CSV logs, bags) were put onto it: said.
    res["resampled"] = notes
    res["warnings"][:0] = notes
    # Each log against the experiment it ran (in the active loop, its round's: not the belief's).
    res["warnings"].extend(partial_logs(runs or [p] * len(exps), res))
    return res


def _label(item: Any, what: str, i: int) -> str:
    return str(item) if isinstance(item, str | Path) else f"{what}[{i}]"


def _refuse_repeats(
    logs: Sequence[Any], exps: list[np.ndarray], validate: Sequence[Any], vals: list[np.ndarray]
) -> None:
    """A log given twice (or a held-out log that is a fitted one) is a :class:`LogError`
    naming both: its information would count twice (every interval too narrow by sqrt 2)."""
    seen: list[tuple[str, np.ndarray]] = []
    for what, items, arrays in (("logs", logs, exps), ("validate", validate, vals)):
        for i, (item, a) in enumerate(zip(items, arrays, strict=True)):
            name = _label(item, what, i)
            for other, b in seen:
                if a.shape == b.shape and np.array_equal(a, b, equal_nan=True):
                    raise LogError(
                        f"{what}: {name} is the same log as {other} (one experiment given "
                        "twice: its information would count twice)"
                    )
            seen.append((name, a))


def partial_logs(ran: Sequence[Any], result: dict[str, Any]) -> list[str]:
    """Warnings for logs shorter than the experiment each ran (``ran[i]``, a problem: a
    driver that stopped early, or logged at another rate): each names the log, its rows and
    the experiment's ticks."""
    out = []
    for name, e, run in zip(result["logs"], result["experiments"], ran, strict=True):
        n = load_problem(run).n_ticks
        if len(e) < n:
            out.append(
                f"{name}: {len(e)} rows, {100 * len(e) / n:.0f} % of the experiment's {n} "
                "ticks (a partial log: a driver that stopped early, or logged at another rate?)"
            )
    return out


def unidentified(result: dict[str, Any]) -> list[str]:
    """The parameters of an :func:`identify` result that the logs do not pin down: a "not
    identifiable" warning (no information, or a standard deviation above the parameter's
    threshold) or an estimate held at a bound of its schema range (``at_bound``)."""
    return [n for n in result["params"] if n in result["at_bound"] or _not_identifiable(result, n)]


def _not_identifiable(result: dict[str, Any], name: str) -> bool:
    """Whether the core warned that the experiments carry (almost) no information on ``name``."""
    return any(w.startswith(f"{name}: not identifiable") for w in result["warnings"])


def identified_problem(problem: ProblemLike, result: dict[str, Any]) -> Any:
    """The problem with the identified robot, and the estimator's model set to it: its wheel
    radius and base, and its noise levels to the identified (or known) ones, so that the filter
    assumes the noise the sensors have (no ``sensors:`` section: they are one). A second-order
    motor's damping ratio (fitted or known) is written as ``robot.motor_damping``."""
    p = load_problem(problem)
    d = p.to_dict()
    r, base, tau, slip_r, slip_l = result["model"]
    enc, pos, angle = result["noise"]
    d["robot"].update(
        wheel_radius=r, base_diameter=base, time_constant=tau, slip_r=slip_r, slip_l=slip_l
    )
    d["robot"]["delay_ticks"] = int(result.get("delay_ticks", 0))
    if result.get("motor_damping") is not None:
        d["robot"]["motor_damping"] = float(result["motor_damping"])
    d["estimator"].update(
        wheel_radius=r, base_diameter=base, enc_angle_noise=enc, noise_pos=pos, noise_angle=angle
    )
    d.pop("sensors", None)
    return _core.Problem.from_dict(d)


def write_outputs(
    out: Path, problem: ProblemLike, result: dict[str, Any], command: str, t0: float
) -> dict[str, Path]:
    """``identified.yaml``, ``identify.pdf`` and ``summary.json`` (last, with the wall time
    since ``t0``) into the directory ``out``."""
    from diffsim_env.viz.identify import write_identify_pdf

    files = {
        "yaml": out / "identified.yaml",
        "pdf": out / "identify.pdf",
        "json": out / "summary.json",
    }
    ident = identified_problem(problem, result)
    notes = "".join(
        f"#   {n} = {e['value']} (profiled: an integer, no std)\n"
        if n == DELAY_PARAMETER
        else f"#   {n} = {e['value']:.6g} "
        f"(std {e['std'] if e['std'] is not None else 'unbounded'})\n"
        for n, e in result["estimates"].items()
    )
    files["yaml"].write_text(f"# Identified by: {command}\n{notes}" + ident.to_yaml())
    write_identify_pdf(files["pdf"], result, load_problem(problem).dt)
    summary = {k: v for k, v in result.items() if k not in ("traces", "experiments")}
    summary["wall_seconds"] = time.perf_counter() - t0
    files["json"].write_text(strict_json(summary))
    result["wall_seconds"] = summary["wall_seconds"]
    return files
