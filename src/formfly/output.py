"""Files a run leaves behind: summaries as JSON, tables as CSV (docs/guide.md, per command)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from formfly.scenario import ScenarioError


def plain(obj: Any) -> Any:
    """JSON-ready copy: arrays to lists, numpy scalars to Python, non-finite floats to None."""
    if isinstance(obj, dict):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return plain(obj.tolist())
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        value = float(obj)
        return value if math.isfinite(value) else None
    return obj


def dumps(summary: dict[str, Any]) -> str:
    """The summary as strict JSON (no NaN), indented."""
    return json.dumps(plain(summary), indent=2, allow_nan=False)


def prepare_out(path: str | Path) -> Path:
    """Create the output folder; a path that cannot be written is bad input (exit 2)."""
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ScenarioError("--out", str(path), f"cannot create folder ({exc.strerror})") from None
    return out


def remove_outputs(out: Path, patterns: list[str]) -> None:
    """Delete what a command writes (file names or glob patterns) from an earlier run in
    ``out``, before it writes anew: a run that fails half-way leaves no file of another run
    beside its own summary (a stale report saying "inside the box", a stale trajectory)."""
    for pattern in patterns:
        for path in out.glob(pattern):
            if path.is_file():
                path.unlink()


def write_json(path: Path, summary: dict[str, Any]) -> None:
    path.write_text(dumps(summary) + "\n", encoding="utf-8")


def write_named_table(path: Path, header: list[str], names: list[str], rows: np.ndarray) -> None:
    """A CSV whose first column is a name per row (a formation's ``deputy``), then numbers."""
    with path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        for name, row in zip(names, np.asarray(rows, dtype=float), strict=True):
            writer.writerow([name, *(repr(float(v)) for v in row)])


def write_table(path: Path, header: list[str], rows: np.ndarray) -> None:
    """A CSV with a header line and full-precision numbers."""
    with path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        for row in np.asarray(rows, dtype=float):
            writer.writerow([repr(float(v)) for v in row])
