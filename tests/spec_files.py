"""Shared by the sweep tests: writing a spec file and reading results.csv back."""

from __future__ import annotations

import csv
from pathlib import Path


def write_spec(tmp: Path, text: str, name: str = "spec.toml") -> Path:
    """``text`` written to ``tmp / name`` (UTF-8); its path."""
    path = tmp / name
    path.write_text(text, encoding="utf-8")
    return path


def read_rows(path: Path) -> list[dict[str, str]]:
    """The rows of a results.csv, as dicts by column."""
    with path.open(encoding="utf-8", newline="") as f:
        return list(csv.DictReader(f))
