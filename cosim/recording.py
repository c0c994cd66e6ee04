"""Recording of co-simulation results: rows kept in memory and written to CSV as they come.

Each row is flushed to disk as it is recorded, so a run that fails, even one whose host
process dies, leaves every row computed so far in its CSV file.
"""

from __future__ import annotations

import csv
from pathlib import Path


class Recorder:
    """Collects rows (time first) and writes them to a CSV file as it goes."""

    def __init__(self, columns: list[str], path: str | Path | None = None) -> None:
        self.columns = ["time", *columns]
        self.rows: list[tuple[float, ...]] = []
        self.path = Path(path) if path is not None else None
        self._file = None
        self._writer = None
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = self.path.open("w", newline="")
            self._writer = csv.writer(self._file)
            self._writer.writerow(self.columns)

    def record(self, time: float, values: list[float]) -> None:
        """Append one row (and write it through to the CSV file)."""
        row = (time, *values)
        self.rows.append(row)
        if self._writer is not None:
            self._writer.writerow([repr(v) for v in row])
            self._file.flush()

    def column(self, name: str) -> list[float]:
        """All recorded values of one column."""
        i = self.columns.index(name)
        return [r[i] for r in self.rows]

    def close(self) -> None:
        """Flush and close the CSV file."""
        if self._file is not None:
            self._file.flush()
            self._file.close()
            self._file = None
