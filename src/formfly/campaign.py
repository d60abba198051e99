"""Campaigns: many independent points (a study's grid, Monte Carlo runs) run anywhere, lost never.

* **Where**: in this process (``workers = 1``), a local process pool (``workers > 1``), or a Dask
  cluster (``scheduler = "tcp://host:8786"``, through :mod:`dask.distributed`). A point is
  evaluated by a top-level function from picklable inputs, and everything random in it is seeded
  from (campaign seed, point index), so the results do not depend on the executor or on the
  number of workers.
* **Nothing lost**: every finished point is appended to ``results.csv`` (and flushed) before the
  next one is reported; re-running the same command with the same ``--out`` reads the file,
  drops a torn last line, and skips the points already there. A campaign killed mid-way loses
  only the points in flight. ``campaign.json`` records what the folder holds, so a different
  campaign cannot be appended to it by mistake. When all points are done the file is rewritten
  in point order.
* **Progress**: a bar with rate and ETA on stderr (tqdm).
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import sys
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

from tqdm import tqdm

from formfly.scenario import ScenarioError

RESULTS = "results.csv"
META = "campaign.json"


def flatten(row: dict[str, Any]) -> dict[str, Any]:
    """Vectors as ``key_0, key_1, …`` (the CSV files of docs/guide.md); nested dicts dropped."""
    out: dict[str, Any] = {}
    for key, value in row.items():
        if isinstance(value, list | tuple):
            for i, v in enumerate(value):
                out[f"{key}_{i}"] = v
        elif not isinstance(value, dict):
            out[key] = value
    return out


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ""
    return str(value)


def parse_cell(text: str) -> Any:
    """A CSV cell back to bool, int, float or str."""
    if text == "":
        return None
    if text in ("True", "False"):
        return text == "True"
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def _ignore_interrupts() -> None:
    """Process-pool initializer: Ctrl-C is the parent's to handle (one line, exit 130)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class _LineProgress:
    """Progress for a log, not a terminal: one line on stderr per tenth of the total."""

    def __init__(
        self, total: int, desc: str, unit: str, initial: int = 0, delay: float = 0.0
    ) -> None:
        self.total, self.desc, self.unit, self.n, self.delay = total, desc, unit, initial, delay
        self.start = time.perf_counter()
        self._tenth = self._tenths()

    def _tenths(self) -> int:
        return (10 * self.n) // self.total if self.total else 10

    def update(self, k: int = 1) -> None:
        self.n += k
        tenth = self._tenths()
        elapsed = time.perf_counter() - self.start
        if tenth > self._tenth and elapsed >= self.delay:
            self._tenth = tenth
            print(
                f"{self.desc}: {10 * tenth} % ({self.n} of {self.total} {self.unit}s), "
                f"{elapsed:.0f} s",
                file=sys.stderr,
                flush=True,
            )

    def close(self) -> None:
        pass

    def __enter__(self) -> _LineProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def progress_bar(
    total: int,
    desc: str,
    unit: str,
    *,
    initial: int = 0,
    enabled: bool = True,
    delay: float = 0.0,
    leave: bool = True,
) -> Any:
    """A tqdm bar on stderr when it is a terminal; otherwise one line per 10 % (a log would
    otherwise fill with carriage-return updates); nothing when not ``enabled``. Nothing is
    shown before ``delay`` seconds."""
    if enabled and sys.stderr.isatty():
        return tqdm(
            total=total, initial=initial, desc=desc, unit=unit, file=sys.stderr,
            dynamic_ncols=True, delay=delay, leave=leave,
        )  # fmt: skip
    if enabled:
        return _LineProgress(total, desc, unit, initial, delay)
    return tqdm(total=total, disable=True)


class Campaign:
    """A resumable campaign in folder ``out``.

    Parameters
    ----------
    out : Path
        Folder for ``results.csv`` and ``campaign.json``.
    identity : dict
        What the campaign is (kind, scenario, grid, seed): a folder holding another is refused.
    points : list of dict
        Each with an ``index`` (int, unique) and whatever the evaluator needs.
    header : list of str
        Columns of ``results.csv``; a row's missing keys are left empty.
    evaluate : callable
        Top-level ``evaluate(context, point) -> dict`` (flattened by the campaign).
    context : dict
        Picklable, shared by all points (the scenario as a dict, options).
    """

    def __init__(
        self,
        out: Path,
        identity: dict,
        points: list[dict],
        header: list[str],
        evaluate: Callable[[dict, dict], dict],
        context: dict,
    ) -> None:
        self.out, self.identity, self.points = out, identity, points
        self.header, self.evaluate, self.context = header, evaluate, context
        self.path = out / RESULTS
        self.resumed = 0

    # -- the file -------------------------------------------------------------------------------
    def _check_identity(self) -> None:
        meta = self.out / META
        if meta.exists():
            try:
                held = json.loads(meta.read_text())
            except (OSError, ValueError):
                held = None
            if held != self.identity:
                raise ScenarioError(
                    "--out",
                    str(self.out),
                    "holds a different campaign "
                    f"({META} differs); choose another --out or remove it",
                )
        else:
            meta.write_text(json.dumps(self.identity, indent=1, sort_keys=True))

    def done_rows(self) -> list[dict[str, Any]]:
        """Rows already in ``results.csv`` (a torn last line is dropped and the file repaired)."""
        if not self.path.exists():
            return []
        with self.path.open(newline="", encoding="utf-8") as fh:
            lines = fh.read().splitlines()
        if not lines or next(csv.reader([lines[0]])) != self.header:
            return []
        rows, good = [], [lines[0]]
        for line in lines[1:]:
            cells = next(csv.reader([line]), [])
            if len(cells) != len(self.header):
                continue  # torn by a kill
            try:
                row = {k: parse_cell(v) for k, v in zip(self.header, cells, strict=True)}
                int(row["point"])
            except (TypeError, ValueError, KeyError):
                continue
            rows.append(row)
            good.append(line)
        if len(good) != len(lines):
            self.path.write_text("\n".join(good) + "\n", encoding="utf-8")
        return rows

    def _append(self, row: dict[str, Any]) -> None:
        new = not self.path.exists() or self.path.stat().st_size == 0
        with self.path.open("a", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh)
            if new:
                writer.writerow(self.header)
            writer.writerow([_cell(row.get(k)) for k in self.header])
            fh.flush()
            os.fsync(fh.fileno())

    # -- running ----------------------------------------------------------------------------------
    def run(
        self,
        workers: int = 1,
        scheduler: str | None = None,
        progress: bool = True,
        desc: str = "campaign",
    ) -> list[dict[str, Any]]:
        """Evaluate every point not yet in the file; return all rows in point order."""
        self.out.mkdir(parents=True, exist_ok=True)
        self._check_identity()
        done = {int(r["point"]): r for r in self.done_rows()}
        self.resumed = len(done)
        todo = [p for p in self.points if p["index"] not in done]
        if self.resumed:
            print(
                f"formfly: resuming {self.out}: {self.resumed} of {len(self.points)} points "
                "already done",
                file=sys.stderr,
            )
        bar = progress_bar(len(self.points), desc, "pt", initial=len(done), enabled=progress)
        try:
            for point, row in self._results(todo, workers, scheduler):
                row = {**flatten(row), "point": point["index"]}
                self._append(row)
                done[point["index"]] = {k: row.get(k) for k in self.header}
                bar.update(1)
        finally:
            bar.close()
        rows = [done[i] for i in sorted(done)]
        self._rewrite(rows)
        return rows

    def _rewrite(self, rows: list[dict[str, Any]]) -> None:
        tmp = self.path.with_suffix(".csv.tmp")
        with tmp.open("w", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh)
            writer.writerow(self.header)
            for row in rows:
                writer.writerow([_cell(row.get(k)) for k in self.header])
        tmp.replace(self.path)

    def _results(
        self, todo: list[dict], workers: int, scheduler: str | None
    ) -> Iterator[tuple[dict, dict]]:
        if scheduler:
            yield from self._dask(todo, scheduler)
        elif workers <= 1:
            for point in todo:
                yield point, self.evaluate(self.context, point)
        else:
            # the workers leave Ctrl-C to this process, which stops them: the points they
            # were flying are lost, every finished one is already in the file
            pool = ProcessPoolExecutor(max_workers=workers, initializer=_ignore_interrupts)
            try:
                pending = {pool.submit(self.evaluate, self.context, p): p for p in todo}
                while pending:
                    finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in finished:
                        yield pending.pop(fut), fut.result()
            except BaseException:
                for process in list(getattr(pool, "_processes", {}).values()):
                    process.terminate()
                pool.shutdown(wait=False, cancel_futures=True)
                raise
            pool.shutdown()

    def _dask(self, todo: list[dict], scheduler: str) -> Iterator[tuple[dict, dict]]:
        from dask.distributed import Client, as_completed

        try:
            client = Client(scheduler, timeout=10)
        except (OSError, TimeoutError) as exc:
            raise ScenarioError("--scheduler", scheduler, f"cannot connect ({exc})") from None
        try:
            futures = {client.submit(self.evaluate, self.context, p, pure=False): p for p in todo}
            for fut in as_completed(futures):
                yield futures[fut], fut.result()
        finally:
            client.close()
