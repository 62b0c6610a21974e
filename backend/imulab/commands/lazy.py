"""Commands resolved when they run: `imulab --version` and `--help` import no numpy, scipy,
pydantic or SQLAlchemy (the command modules do, and only the one that runs is imported)."""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Callable

Command = Callable[[argparse.Namespace], int]


def lazy(module: str, name: str) -> Command:
    """`imulab.commands.<module>.<name>`, imported on its first call."""

    def run(args: argparse.Namespace) -> int:
        command: Command = getattr(importlib.import_module(f"imulab.commands.{module}"), name)
        return command(args)

    run.__name__ = name
    return run
