"""Finding and loading problems: a bundled name, a YAML path, a dict, or a Problem."""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path
from typing import Any

from diffsim_env._core import Problem

ProblemLike = Problem | str | os.PathLike | dict[str, Any]


def _problems_dir() -> Path:
    return Path(str(resources.files("diffsim_env") / "problems"))


def bundled_problems() -> list[str]:
    """Names of the problems shipped with the package (``"empty"`` is the default)."""
    return sorted(p.stem for p in _problems_dir().glob("*.yaml"))


def problem_path(name: str) -> Path:
    """Path of the bundled problem ``name``."""
    path = _problems_dir() / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(
            f"problem: no bundled problem {name!r} (bundled: {', '.join(bundled_problems())})"
        )
    return path


def load_problem(src: ProblemLike = "empty") -> Problem:
    """A validated, planned problem.

    ``src`` is a bundled name such as ``"empty"``, a path to a YAML file, a dict of the same
    shape as the YAML file, or a :class:`Problem` (returned as is). A problem that cannot be
    used raises ``ValueError`` naming the field, e.g. ``robot.time_constant: must be >= 0``.
    """
    if isinstance(src, Problem):
        return src
    if isinstance(src, dict):
        return Problem.from_dict(src)
    if isinstance(src, str | os.PathLike):
        text = os.fspath(src)
        path = Path(text)
        if path.is_file():
            return Problem.from_file(path)
        if path.suffix in (".yaml", ".yml", ".json") or os.sep in text:
            raise ValueError(f"problem: no such file {text!r}")
        return Problem.from_file(problem_path(text))
    raise TypeError(
        f"problem: expected a bundled name, a path, a dict or a Problem, got {type(src).__name__}"
    )
