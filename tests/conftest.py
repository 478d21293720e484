"""Shared pytest fixtures."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).parent / "data"

# The six default training runs: train/configs/*.yaml, and the models bundled from them.
DEFAULT_RUNS = [
    "ppo_gains",
    "ppo_residual",
    "ppo_residual_mpc",
    "ppo_wheels",
    "sac_residual",
    "sac_wheels",
]

# tests/rllib needs Ray RLlib, which pins an older gymnasium and lives in a virtualenv of its
# own (scripts/setup_rllib.sh); scripts/test.sh runs it there with DIFFSIM_RLLIB=1.
collect_ignore = [] if os.environ.get("DIFFSIM_RLLIB") else ["rllib"]


def read_golden(name: str) -> dict[str, np.ndarray]:
    """A golden CSV of tests/data as a dict of columns."""
    arr = np.genfromtxt(DATA / name, delimiter=",", names=True)
    return {n: np.asarray(arr[n], dtype=float) for n in arr.dtype.names}


def one_line_error(capsys, argv: list[str], *needles: str) -> str:
    """``diffsim ARGV`` in this process: exit status 2 and one stderr line holding every
    needle; returns the line."""
    from diffsim_env.cli import main

    rc = main(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert len(err.splitlines()) == 1, err
    for n in needles:
        assert n in err, err
    return err


def run_cli(*args: str) -> subprocess.CompletedProcess:
    """``python -m diffsim_env ARGS`` in a subprocess, its output captured as text."""
    return subprocess.run(
        [sys.executable, "-m", "diffsim_env", *args], capture_output=True, text=True, timeout=300
    )


@pytest.fixture
def data_dir() -> Path:
    return DATA
