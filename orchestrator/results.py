"""Reading results.csv back into the structured array a run returns."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def load_results(path: str | Path) -> np.ndarray:
    """results.csv as a structured array (fields ``time`` and ``component.variable``)."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no results file")
    with path.open() as f:
        names = f.readline().strip().split(",")
        rows = bool(f.readline().strip())  # none: a run stopped before its first rows were written
    data = (np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2) if rows
            else np.empty((0, len(names))))
    out = np.empty(len(data), dtype=[(n, "f8") for n in names])
    for i, n in enumerate(names):
        out[n] = data[:, i]
    return out
