"""Processes from /proc for the tests (Linux): each one's parent, state and command line."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class ProcessInfo:
    pid: int
    ppid: int
    state: str  # "R", "S", "Z" (zombie), ...
    cmdline: str  # the arguments joined by spaces


def process(pid: int) -> ProcessInfo | None:
    """The process ``pid``, or None when it is gone."""
    try:
        state, ppid = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[:2]
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return None
    return ProcessInfo(pid, int(ppid), state, cmd.strip())


def processes() -> Iterator[ProcessInfo]:
    """Every process there is now."""
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            info = process(int(entry.name))
            if info is not None:
                yield info


def alive(pid: int) -> bool:
    """The process exists and is not a zombie."""
    info = process(pid)
    return info is not None and info.state != "Z"


def descendants(pid: int) -> list[int]:
    """Every descendant of ``pid``: children, their children, ..."""
    parent_of = {p.pid: p.ppid for p in processes()}
    out, frontier = [], [pid]
    while frontier:
        p = frontier.pop()
        kids = [c for c, pp in parent_of.items() if pp == p]
        out += kids
        frontier += kids
    return out
