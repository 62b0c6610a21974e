"""`imulab serve`."""

from __future__ import annotations

import argparse
import logging
import os
import sys
from pathlib import Path

from imulab import __version__
from imulab.devices.registry import UnknownRigError, rig_kinds
from imulab.paths import default_database, default_frontend
from imulab.rig.config import load_rig_config
from imulab.server.settings import SettingsError
from imulab.storage import Owner, Storage, hide_password

log = logging.getLogger("imulab")


def read_token(args: argparse.Namespace) -> str | None:
    """The access token: --token-file, else IMULAB_TOKEN, else --token (which `ps` shows)."""
    if args.token_file:
        try:
            token = Path(args.token_file).read_text().strip()
        except OSError as exc:
            raise SettingsError(
                f"cannot read the token file {args.token_file}: {exc.strerror}"
            ) from None
        if not token:
            raise SettingsError(f"the token file {args.token_file} is empty")
        return token
    if args.token:
        log.warning("--token is visible to every user in `ps`: use --token-file or IMULAB_TOKEN")
        return str(args.token)
    return os.environ.get("IMULAB_TOKEN") or None


def cmd_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from imulab.server.app import create_app
    from imulab.server.settings import ServerSettings
    from imulab.server.state import default_rig_name

    allowed = [*args.allowed_host, *os.environ.get("IMULAB_ALLOWED_HOSTS", "").split(",")]
    if not args.max_upload_mb > 0:
        raise SettingsError(f"--max-upload-mb must be positive, got {args.max_upload_mb}")
    if not args.max_bag_mb > 0:
        raise SettingsError(f"--max-bag-mb must be positive, got {args.max_bag_mb}")
    settings = ServerSettings(
        host=args.host,
        port=args.port,
        database=args.db or default_database(),
        rig_config=Path(args.rig_config) if args.rig_config else None,
        frontend_dir=Path(args.frontend) if args.frontend else default_frontend(),
        viser_port=None if args.no_3d else args.viser_port,
        foxglove_port=args.foxglove_port,
        token=read_token(args),
        allowed_hosts=tuple(h.strip() for h in allowed if h.strip()),
        max_upload_bytes=int(args.max_upload_mb * 1024 * 1024),
        max_bag_bytes=int(args.max_bag_mb * 1024 * 1024),
        rig_name=args.rig_name or os.environ.get("IMULAB_RIG_NAME") or None,
        connect_rig=args.rig or None,
        sim_seed=args.seed,
        sim_speed=args.sim_speed,
        servo_port=args.servo_port or os.environ.get("IMULAB_SERVO_PORT") or None,
        imu_port=args.imu_port or os.environ.get("IMULAB_IMU_PORT") or None,
    )
    if args.rig and args.rig not in rig_kinds():
        raise UnknownRigError(f"unknown rig {args.rig!r}; available: {', '.join(rig_kinds())}")
    # A database it cannot open, or a rig another live server already serves: one line now,
    # not a traceback from inside the web server's start.
    rig_name = settings.rig_name or default_rig_name(load_rig_config(settings.rig_config))
    Storage(settings.database, Owner(rig=rig_name)).close()
    app = create_app(settings)
    log.info("imulab %s at http://%s:%d", __version__, args.host, args.port)
    log.info("database: %s", hide_password(str(settings.database)))
    frontend = settings.frontend_dir
    if frontend is None or not (frontend / "index.html").is_file():
        log.warning("the console is not built (%s): run `make install`", frontend or "no checkout")
    # The device thread wakes for every IMU line (~1 ms at a fast simulated clock); with
    # Python's default 5 ms switch interval it can wait that long for the event loop to let
    # go of the interpreter, and the stream slows down.
    sys.setswitchinterval(0.0005)
    # No per-message compression: the live stream's floats barely compress, and deflating
    # every batch for every client costs more interpreter time than the rest of the fan-out.
    uvicorn.run(app, host=args.host, port=args.port, log_level="info", ws_per_message_deflate=False)
    return 0
