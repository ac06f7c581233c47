"""Observers: see every communication point of a run (libcosim's observers).

* :class:`CsvWriter` streams results to disk in blocks while the run goes, so an interrupted or
  failed run leaves a readable file.
* :class:`Recorder` keeps every point in memory as a numpy structured array.
* :class:`Progress` draws a progress bar on a terminal and stays quiet otherwise.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from typing import TextIO


class Observer:
    """Interface: :meth:`start` once, :meth:`update` per point, :meth:`finish` once."""

    def start(self, columns: list[str], t0: float, t1: float) -> None:
        """Before the first point."""

    def update(self, t: float, values: np.ndarray) -> None:
        """At every communication point (values in the order of ``columns``)."""

    def finish(self) -> None:
        """After the last point, whatever the outcome."""


class CsvWriter(Observer):
    """results.csv: a ``time`` column and one column per ``component.variable``."""

    def __init__(self, path: Path, block: int = 250) -> None:
        self.path = Path(path)
        self.block = block
        self._rows: list[np.ndarray] = []
        self._file = None

    def start(self, columns: list[str], t0: float, t1: float) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = self.path.open("w")
        self._file.write(",".join(["time", *columns]) + "\n")
        self._file.flush()

    def update(self, t: float, values: np.ndarray) -> None:
        row = np.empty(len(values) + 1)
        row[0] = t
        row[1:] = values
        self._rows.append(row)
        if len(self._rows) >= self.block:
            self._flush()

    def _flush(self) -> None:
        if self._rows and self._file:
            np.savetxt(self._file, np.vstack(self._rows), fmt="%.10g", delimiter=",")
            self._file.flush()
            self._rows.clear()

    def finish(self) -> None:
        self._flush()
        if self._file:
            self._file.close()
            self._file = None


class Recorder(Observer):
    """Keeps every point in memory; :meth:`result` gives a structured array."""

    def __init__(self) -> None:
        self.columns: list[str] = []
        self._rows: list[np.ndarray] = []

    def start(self, columns: list[str], t0: float, t1: float) -> None:
        self.columns = list(columns)
        self._rows = []

    def update(self, t: float, values: np.ndarray) -> None:
        row = np.empty(len(values) + 1)
        row[0] = t
        row[1:] = values
        self._rows.append(row)

    def extend(self, other: Recorder, n: int) -> None:
        """Take the first ``n`` points of another record as this one's (a branched run's
        shared past; the rows are never written to, so they are shared, not copied)."""
        self._rows.extend(other._rows[:n])

    def result(self) -> np.ndarray:
        """Structured array with fields ``time`` and every column."""
        names = ["time", *self.columns]
        data = np.vstack(self._rows) if self._rows else np.empty((0, len(names)))
        out = np.empty(len(data), dtype=[(n, "f8") for n in names])
        for i, n in enumerate(names):
            out[n] = data[:, i]
        return out


class Progress(Observer):
    """A one-line progress bar on stderr when it is a terminal."""

    def __init__(self, stream: TextIO | None = None, width: int = 30) -> None:
        self.stream = stream or sys.stderr
        self.enabled = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.width = width
        self._last = 0.0

    def start(self, columns: list[str], t0: float, t1: float) -> None:
        self.t0, self.t1 = t0, t1
        self.wall0 = time.perf_counter()

    def update(self, t: float, values: np.ndarray) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if now - self._last < 0.2 and t < self.t1:
            return
        self._last = now
        frac = min(1.0, (t - self.t0) / max(self.t1 - self.t0, 1e-12))
        n = int(frac * self.width)
        rtf = (t - self.t0) / max(now - self.wall0, 1e-9)
        self.stream.write(f"\r[{'#' * n}{'.' * (self.width - n)}] {t:7.2f} / {self.t1:.2f} s "
                          f"({rtf:5.1f}x real time stepping)")
        self.stream.flush()

    def finish(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()
