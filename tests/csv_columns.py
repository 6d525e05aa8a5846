"""The tests' CSV traces (tests/data: a header line, then numbers or text; .gz read as gzip) as numpy columns.

A column of integers only is int64, one of numbers (an empty cell: NaN) float64, any other text.
"""

from __future__ import annotations

import csv
import gzip
from pathlib import Path

import numpy as np

Columns = dict[str, np.ndarray]


def read_csv(path: Path) -> Columns:
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt", newline="") as f:
        reader = csv.reader(f)
        header = next(reader)
        rows = list(reader)
    cells = list(zip(*rows)) if rows else [() for _ in header]
    return {name: _column(values) for name, values in zip(header, cells)}


def _column(values: tuple[str, ...]) -> np.ndarray:
    try:
        return np.array([int(v) for v in values], dtype=np.int64)
    except ValueError:
        pass
    try:
        return np.array([float(v) if v else np.nan for v in values], dtype=np.float64)
    except ValueError:
        return np.array(values, dtype=str)


def where(table: Columns, rows: np.ndarray) -> Columns:
    """The rows (a mask or indices) of every column."""
    return {name: column[rows] for name, column in table.items()}


def stack(table: Columns, *names: str) -> np.ndarray:
    """The named columns side by side: (rows, len(names))."""
    return np.column_stack([table[name] for name in names])
