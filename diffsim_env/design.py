"""Experiment design (``diffsim design``): rank candidate experiments by the Fisher
information they carry about the robot's parameters (computed in ``src/design.rs``)."""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

import diffsim_env._core as _core
from diffsim_env._args import is_int
from diffsim_env.logs import strict_json
from diffsim_env.problem import ProblemLike, load_problem


def rank(
    problem: ProblemLike,
    candidates: int | Sequence[ProblemLike] = 50,
    params: Sequence[str] | None = None,
    criterion: str = "D",
    seed: int = 0,
    realizations: int = 4,
    prior: Sequence[Sequence[float]] | np.ndarray | None = None,
    cost_gradient: Sequence[float] | np.ndarray | None = None,
) -> dict[str, Any]:
    """Score candidate experiments, best first.

    Args:
        problem: the problem whose robot is the current belief (after ``diffsim identify``, the
            identified one) and, for ``candidates=N``, whose ``randomize:`` section draws N
            tracks (seeds ``seed .. seed + N - 1``; the robot and sensors stay the problem's).
        candidates: a number of random tracks, or a list of problems.
        params: identified parameters (default: radius, base, time constant, slip).
        criterion: ``D`` (log det), ``A`` (-trace of the inverse), ``E`` (smallest
            eigenvalue), on the information in relative units, or ``C``: minus the log of
            the predicted variance ``g^T F^-1 g`` of a quantity with gradient
            ``cost_gradient`` (the tuned controller's cost, in the active loop).
        realizations: noise realizations averaged per candidate.
        prior: the Fisher information of the experiments already run (``P x P``, in the
            parameters' units, as ``identify`` returns it): each candidate is scored by the
            information after it, ``prior + F``.
        cost_gradient: ``d cost / d parameter`` (``P``), for ``criterion="C"``.

    Returns:
        ``order`` (candidate indices, best first), ``scores``, ``rel_std`` (Cramér-Rao
        standard deviations relative to the values), ``warnings`` (per candidate: the
        parameters it carries no or little information about), ``candidates`` (problems),
        ``labels``.
    """
    p = load_problem(problem)
    if not is_int(realizations) or not 1 <= int(realizations) <= 64:
        raise ValueError(f"realizations: must be an integer in [1, 64], got {realizations!r}")
    realizations = int(realizations)
    if not is_int(seed) or not 0 <= int(seed) < 2**64:
        raise ValueError(f"seed: must be an integer in [0, 2**64), got {seed!r}")
    seed = int(seed)
    if not isinstance(criterion, str):
        raise TypeError(f"criterion: expected 'D', 'A' or 'E', got {criterion!r}")
    pri = None if prior is None else np.asarray(prior, dtype=float).tolist()
    grad = None if cost_gradient is None else [float(v) for v in np.ravel(cost_gradient)]
    if isinstance(candidates, bool | np.bool_):
        raise TypeError("candidates: expected a number or a list of problems")
    if is_int(candidates):
        candidates = int(candidates)
        if not 2 <= candidates <= 10_000:
            raise ValueError(f"candidates: must be in [2, 10000], got {candidates}")
        if seed + candidates > 2**64:  # the candidates' seeds seed .. seed + N - 1
            raise ValueError(f"seed: must be at most 2**64 - candidates ({candidates}), got {seed}")
        seeds = np.arange(seed, seed + candidates, dtype=np.uint64)
        res = _core.design_rank(
            p, params and list(params), seeds, None, criterion, realizations, pri, grad
        )
        res["labels"] = [f"track seed {s}" for s in seeds.tolist()]
    else:
        probs = [load_problem(c) for c in candidates]
        res = _core.design_rank(
            p, params and list(params), None, probs, criterion, realizations, pri, grad
        )
        res["labels"] = [
            str(c) if isinstance(c, str | Path) else f"candidate {i}"
            for i, c in enumerate(candidates)
        ]
    res["order"] = [int(i) for i in np.argsort(-np.asarray(res["scores"]), kind="stable")]
    res["criterion"] = criterion.upper()
    return res


def write_outputs(out: Path, res: dict[str, Any], command: str) -> dict[str, Path]:
    """``best.yaml`` (the most informative candidate), ``ranking.csv`` and ``summary.json``."""
    files = {"yaml": out / "best.yaml", "csv": out / "ranking.csv", "json": out / "summary.json"}
    best = res["order"][0]
    files["yaml"].write_text(
        f"# Most informative experiment ({res['criterion']}-optimal, {res['labels'][best]}) by: "
        f"{command}\n" + res["candidates"][best].to_yaml()
    )
    with files["csv"].open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(
            ["rank", "candidate", "score", *[f"rel_std {n}" for n in res["params"]], "warnings"]
        )
        for r, i in enumerate(res["order"]):
            w.writerow(
                [
                    r + 1,
                    res["labels"][i],
                    f"{res['scores'][i]:.6g}",
                    *[f"{v:.4g}" for v in res["rel_std"][i]],
                    " | ".join(res["warnings"][i]),
                ]
            )
    summary = {
        "criterion": res["criterion"],
        "params": res["params"],
        "best": res["labels"][best],
        "ranking": [
            {
                "candidate": res["labels"][i],
                "score": res["scores"][i],
                "rel_std": dict(zip(res["params"], res["rel_std"][i], strict=True)),
                "warnings": res["warnings"][i],
            }
            for i in res["order"]
        ],
    }
    files["json"].write_text(strict_json(summary))
    return files
