"""Finding and loading problems: a bundled name, a YAML path, a dict, or a Problem."""

from __future__ import annotations

import copyreg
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


def _short(text: str) -> str:
    """``text`` quoted, its middle cut when it is long (an error line stays one short line)."""
    return repr(text) if len(text) <= 80 else f"{text[:40]!r}...{text[-20:]!r} ({len(text)} chars)"


def _is_file(path: Path, text: str) -> bool:
    """Whether ``path`` is a file; a name the system cannot look up (too long, a NUL) is a
    ``ValueError`` naming the argument (``problem``), not an ``OSError``."""
    if "\0" in text:
        raise ValueError(f"problem: {_short(text)} holds a NUL character: not a file name")
    try:
        return path.is_file()
    except OSError as e:  # ENAMETOOLONG, EACCES on a parent, ...
        raise ValueError(
            f"problem: {_short(text)} is neither a bundled problem nor a readable file "
            f"({e.strerror or e})"
        ) from None


def problem_path(name: str) -> Path:
    """Path of the bundled problem ``name``."""
    path = _problems_dir() / f"{name}.yaml"
    if not _is_file(path, name):
        raise ValueError(
            f"problem: no bundled problem {_short(name)} (bundled: {', '.join(bundled_problems())})"
        )
    return path


def _models_dir() -> Path:
    return Path(str(resources.files("diffsim_env") / "models"))


def bundled_models() -> list[str]:
    """Names of the trained models shipped with the package (``diffsim evaluate --model NAME``)."""
    d = _models_dir()
    return sorted(p.name for p in d.iterdir() if (p / "model.zip").is_file()) if d.is_dir() else []


def model_path(name: str) -> Path:
    """``model.zip`` of the bundled model ``name`` (its ``config.yaml`` and
    ``vecnormalize.pkl`` beside it)."""
    path = _models_dir() / name / "model.zip"
    if not path.is_file():
        raise ValueError(
            f"model: no bundled model {name!r} (bundled: {', '.join(bundled_models())})"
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
        if not isinstance(text, str):
            raise TypeError(f"problem: expected a str path, got {type(text).__name__}")
        path = Path(text)
        if _is_file(path, text):
            return Problem.from_file(path)
        if path.suffix in (".yaml", ".yml", ".json") or os.sep in text:
            raise ValueError(f"problem: no such file {_short(text)}")
        return Problem.from_file(problem_path(text))
    raise TypeError(
        f"problem: expected a bundled name, a path, a dict or a Problem, got {type(src).__name__}"
    )


def with_randomize(problem: Problem, randomize: bool | dict[str, Any] | None) -> Problem:
    """``problem`` with its ``randomize:`` section overridden.

    ``None`` (or ``True``) keeps it as it is, ``False`` removes it (every episode is the
    problem itself), and a dict replaces its top-level parts (``track``, ``start_heading``,
    ``robot``, ``noise``: a part given replaces the whole part, ``None`` removes it). The result is validated like
    a problem file: a bad range raises ``ValueError`` naming it, e.g.
    ``randomize.robot.slip: min must be <= max``.
    """
    if randomize is None or randomize is True:
        return problem
    d = problem.to_dict()
    if randomize is False:
        d.pop("randomize", None)
    elif isinstance(randomize, dict):
        merged = {**(d.get("randomize") or {}), **randomize}
        d["randomize"] = {k: v for k, v in merged.items() if v is not None}
    else:
        raise TypeError(
            f"randomize: expected None, a bool or a dict, got {type(randomize).__name__}"
        )
    return Problem.from_dict(d)


def _problem_from_yaml(text: str) -> Problem:
    return Problem.from_yaml(text)


def _reduce_problem(problem: Problem) -> tuple[Any, tuple[str]]:
    # A problem is its configuration: YAML keeps every float exactly (shortest round-trip
    # form), and planning is deterministic, so the copy equals the original bit for bit,
    # reference included (a randomized episode's problem too: its config describes it).
    return _problem_from_yaml, (problem.to_yaml(),)


# pickle, copy.copy and copy.deepcopy of a Problem (a Rust object) go through its YAML.
copyreg.pickle(Problem, _reduce_problem)
