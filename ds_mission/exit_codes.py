"""The exit codes of every entry point (``scripts/run_stack.py``, ``replay.py``, ``plot_bag.py``,
``compare_policy.py``), one table for all (docs/ros-stack.md shows it), and the one-line error
they print for input they refuse.

| code | meaning |
|---|---|
| 0 | done: the mission succeeded; the tool did its work |
| 1 | the flight ended in a crash or timeout; compare_policy: actions beyond the tolerances |
| 2 | cannot run: refused input (argument, policy file, ``--out``, bag), or the stack could not fly
    (a node died, no outcome within ``--flight-timeout``) |
| 3 | the flight reached its outcome but the recorder died (the launcher repaired the bag) |
| 130 | interrupted (Ctrl-C, SIGTERM) |
"""

from __future__ import annotations

import argparse
import sys
from typing import Any, NoReturn

SUCCESS = 0
FLIGHT_FAILED = 1
CANNOT_RUN = 2
RECORDER_DIED = 3
INTERRUPTED = 130


def one_line(text: object) -> str:
    """``text`` with every run of whitespace (newlines included) made one space: nothing cut."""
    return " ".join(str(text).split())


def fail(tool: str, reason: object) -> int:
    """Print ``tool: reason`` as one line on stderr; returns :data:`CANNOT_RUN`."""
    print(f"{tool}: {one_line(reason)}", file=sys.stderr, flush=True)
    return CANNOT_RUN


class ArgumentParser(argparse.ArgumentParser):
    """argparse whose refusals are one line on stderr with :data:`CANNOT_RUN` (no usage block);
    the description (a script's docstring) is shown as written."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(formatter_class=argparse.RawDescriptionHelpFormatter, **kwargs)

    def error(self, message: str) -> NoReturn:
        raise SystemExit(fail(self.prog, message))
