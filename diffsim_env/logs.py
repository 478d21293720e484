"""Writing what a run produced: simulator logs as CSV, strict JSON, files replaced whole.

A floor below the commands (``cli.py``) and the loops (``active.py``, ``identify.py``,
``design.py``): it imports nothing of the package but the core's signal names, so every module
above can use it without importing another module above.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from diffsim_env._core import signals

#: Signals that are NaN by definition with dead reckoning (it keeps no covariance).
NO_COVARIANCE = ("detS", "P00", "P01", "P02", "P10", "P11", "P12", "P20", "P21", "P22")


class LogError(ValueError):
    """An experiment log that cannot be used (names the file and the problem). Defined here,
    beside the log's writers, so that every reader (``identify``, ``resample``, ``bags``)
    takes it from one place; ``diffsim_env.identify.LogError`` is the same class."""


def write_log_csv(path: Path, log: dict[str, np.ndarray]) -> None:
    """Every logged signal as a CSV column, one row per tick (full float64 precision)."""
    names = signals()
    table = np.column_stack([log[n] for n in names])
    np.savetxt(path, table, delimiter=",", header=",".join(names), comments="", fmt="%.17g")


def check_finite_log(log: dict[str, np.ndarray], problem: Any) -> None:
    """A ``RuntimeError`` naming the first tick and signal that is not finite."""
    dr = problem.to_dict()["estimator"]["type"] == "dr"
    first: tuple[int, str] | None = None
    for name, col in log.items():
        if dr and name in NO_COVARIANCE:
            continue
        bad = np.flatnonzero(~np.isfinite(col))
        if bad.size and (first is None or bad[0] < first[0]):
            first = (int(bad[0]), name)
    if first is not None:
        k, name = first
        raise RuntimeError(
            f"the simulation diverged: {name} is {log[name][k]} at tick {k} "
            "(lower the gains or the noise?)"
        )


def finite_or_none(obj: Any) -> Any:
    """``obj`` with every non-finite float (NaN, inf; numpy's too) replaced by ``None``, numpy
    scalars and arrays as Python numbers and lists, tuples as lists."""
    if isinstance(obj, dict):
        return {k: finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite_or_none(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return finite_or_none(obj.tolist())
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return float(obj) if math.isfinite(obj) else None
    return obj


def strict_json(obj: Any) -> str:
    """``obj`` as strict JSON (RFC 8259: no NaN or Infinity): a non-finite number is ``null``."""
    return json.dumps(finite_or_none(obj), indent=2, allow_nan=False)


def _umask() -> int:
    """The process's umask: read from ``/proc`` (setting it to read it would change it for a
    moment for every thread), or by setting it back at once where there is none."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def replaced_whole(path: Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` to write; on success it replaces ``path`` in one
    rename, on any failure (an interrupt included) it is removed: never a partial file."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        # mkstemp's file is private (0600); the output gets the mode any new file gets (0644
        # under the usual umask), so that a robot's driver running as another user reads it.
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_text_whole(path: Path, text: str) -> None:
    """``text`` into ``path``, replaced whole (see :func:`replaced_whole`)."""
    with replaced_whole(path) as tmp:
        tmp.write_text(text)
