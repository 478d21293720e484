"""Shared pytest fixtures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).parent / "data"


def read_golden(name: str) -> dict[str, np.ndarray]:
    """A golden CSV of tests/data as a dict of columns."""
    arr = np.genfromtxt(DATA / name, delimiter=",", names=True)
    return {n: np.asarray(arr[n], dtype=float) for n in arr.dtype.names}


@pytest.fixture
def data_dir() -> Path:
    return DATA
