"""`imulab serve`."""

from __future__ import annotations

import argparse
import logging
import os
from pathlib import Path

from imulab import __version__
from imulab.devices.registry import UnknownRigError, rig_kinds

log = logging.getLogger("imulab")


def cmd_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from imulab.server.app import create_app
    from imulab.server.settings import ServerSettings

    settings = ServerSettings(
        host=args.host,
        port=args.port,
        database=args.db,
        rig_config=Path(args.rig_config) if args.rig_config else None,
        frontend_dir=Path(args.frontend),
        viser_port=None if args.no_3d else args.viser_port,
        token=args.token or os.environ.get("IMULAB_TOKEN") or None,
        connect_rig=args.rig or None,
        sim_seed=args.seed,
        sim_speed=args.sim_speed,
    )
    if args.rig and args.rig not in rig_kinds():
        raise UnknownRigError(f"unknown rig {args.rig!r}; available: {', '.join(rig_kinds())}")
    app = create_app(settings)
    log.info("imulab %s at http://%s:%d", __version__, args.host, args.port)
    uvicorn.run(app, host=args.host, port=args.port, log_level="info")
    return 0
