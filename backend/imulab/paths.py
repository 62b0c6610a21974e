"""Where imulab finds its built frontend and keeps its database, wherever it is started from.

In a source checkout (`make install` installs the package in place) both live in the
checkout: `frontend/dist` and `var/`. An installed package without a checkout keeps its
database in the user's data folder (XDG_DATA_HOME, else ~/.local/share/imulab).
"""

from __future__ import annotations

import os
from pathlib import Path

import imulab

PACKAGE = Path(imulab.__file__).resolve().parent


def checkout() -> Path | None:
    """The source checkout the package runs from, if it runs from one."""
    root = PACKAGE.parents[1]  # backend/imulab → the repository
    return root if (root / "pyproject.toml").is_file() and (root / "frontend").is_dir() else None


def default_frontend() -> Path | None:
    """The built console: IMULAB_FRONTEND, else the checkout's frontend/dist, else none."""
    if os.environ.get("IMULAB_FRONTEND"):
        return Path(os.environ["IMULAB_FRONTEND"])
    root = checkout()
    return root / "frontend" / "dist" if root is not None else None


def default_database() -> Path:
    """IMULAB_DB, else the checkout's var/imulab.sqlite, else the user's data folder."""
    if os.environ.get("IMULAB_DB"):
        return Path(os.environ["IMULAB_DB"])
    root = checkout()
    if root is not None:
        return root / "var" / "imulab.sqlite"
    data = Path(os.environ.get("XDG_DATA_HOME") or Path.home() / ".local" / "share")
    return data / "imulab" / "imulab.sqlite"
