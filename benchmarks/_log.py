"""The benchmarks' run logs: one JSON object per line, appended as each run ends, so that an
interrupted benchmark resumes by skipping the runs its log already holds."""

from __future__ import annotations

import json
import pathlib
from collections.abc import Callable, Hashable, Iterable


def read_rows(paths: str | pathlib.Path | Iterable[str | pathlib.Path]) -> list[dict]:
    """Every row of the logs at ``paths`` (one path or several), in file order; a missing log has none."""
    if isinstance(paths, (str, pathlib.Path)):
        paths = [paths]
    return [json.loads(line) for p in map(pathlib.Path, paths) if p.exists()
            for line in p.read_text().splitlines() if line.strip()]


def done_keys(path: str | pathlib.Path, key: Callable[[dict], Hashable]) -> set:
    """``key(row)`` of every row already in the log at ``path``: the runs a resumed benchmark skips."""
    return {key(row) for row in read_rows(path)}


def append_row(path: str | pathlib.Path, row: dict) -> None:
    """Append ``row`` to the log at ``path`` as one line; earlier lines are never rewritten."""
    with open(path, "a") as f:
        f.write(json.dumps(row) + "\n")
