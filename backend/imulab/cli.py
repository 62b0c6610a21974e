"""The `imulab` command: sweep, plan check, fit, noise, import, apply, export, train,
predict, orientation, fuse, ports and serve (each one's work is in `imulab.commands`)."""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Sequence
from typing import TypeAlias

from imulab import __version__
from imulab.calibration.method_names import DEFAULT_METHOD, METHOD_NAMES
from imulab.commands.lazy import lazy
from imulab.commands.ros_arguments import add_mcap_parser, add_rosbag_options
from imulab.devices.faults import FAULTS
from imulab.devices.registry import rig_kinds
from imulab.interop.unit_choices import UNIT_CHOICES, CountsToUnits

# numpy's OpenBLAS runs a thread per core in every matrix product. imulab's matrices are
# small (a fit's Jacobian is ~2000 × 45): one thread is faster even on an idle machine, and
# on a busy one the threads spin against every other process (a fit: 0.9 s with one thread,
# 11.7 s with two on a loaded 2-core machine). Set before numpy loads; the user's wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

log = logging.getLogger("imulab")
Subparsers: TypeAlias = "argparse._SubParsersAction[argparse.ArgumentParser]"


def user_errors() -> tuple[type[Exception], ...]:
    """The errors that are the user's to mend: one line, exit status 2 (imported once a
    command runs, which has imported their modules already)."""
    from imulab.calibration.contract import CalibrationError
    from imulab.calibration.poses import FitError
    from imulab.data.plans import PlanError
    from imulab.data.sweep_csv import SweepCsvError
    from imulab.devices.faults import NotInjectable, UnknownFault
    from imulab.devices.interfaces import DeviceError
    from imulab.devices.registry import RigSettingsError, UnknownRigError
    from imulab.fusion.track import FusionInputError
    from imulab.learning.model_file import ModelError
    from imulab.noise.capture import NoiseError
    from imulab.rig.config import RigConfigError
    from imulab.server.settings import SettingsError
    from imulab.storage import StorageError

    return (
        FusionInputError,
        PlanError,
        SweepCsvError,
        FitError,
        CalibrationError,
        RigConfigError,
        UnknownRigError,
        RigSettingsError,
        DeviceError,
        SettingsError,
        ModelError,
        StorageError,
        UnknownFault,
        NotInjectable,
        NoiseError,
    )


def build_parser() -> argparse.ArgumentParser:
    """Every command's parser; each command's options are built by a function of its own."""
    parser = argparse.ArgumentParser(prog="imulab", description=__doc__)
    parser.add_argument("--version", action="version", version=f"imulab {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_sweep(sub)
    _add_fit(sub)
    _add_import_command(sub)
    _add_apply(sub)
    _add_export(sub)
    _add_noise(sub)
    _add_train(sub)
    _add_predict(sub)
    _add_orientation(sub)
    _add_fuse(sub)
    _add_plan(sub)
    add_mcap_parser(sub)
    _add_ports(sub)
    _add_serve(sub)
    return parser


def _add_sweep(sub: Subparsers) -> None:
    sweep = sub.add_parser("sweep", help="run a sweep and write the sweep CSV")
    sweep.add_argument("--rig", default="sim", help=f"rig back-end: {', '.join(rig_kinds())}")
    sweep.add_argument("--rig-config", help="rig config TOML (default: the seed rig)")
    sweep.add_argument(
        "--plan",
        default="quick",
        help="preset (quick, seed, warmup: cycled while the IMU warms, for --duration a mount), "
        "PLAN.toml, or static: one pose held for --duration (noise)",
    )
    sweep.add_argument(
        "--duration",
        help="static: how long to hold, e.g. 3h, 90m, 600s; warmup: how long to cycle a mount",
    )
    sweep.add_argument(
        "--pose", help="static: the pose to hold, Q1,Q2 in degrees (default: mid-range)"
    )
    sweep.add_argument(
        "--adaptive",
        action="store_true",
        help="refit as poses arrive, re-plan the rest, stop at --target-deg or --budget-s",
    )
    sweep.add_argument("--budget-s", help="--adaptive: the rig time it may spend (150, 5m)")
    sweep.add_argument(
        "--target-deg", type=float, help="--adaptive: stop at this predicted orientation error"
    )
    sweep.add_argument("--mounts", type=int, help="number of mounts (overrides the plan)")
    sweep.add_argument("--seed", type=int, default=0, help="simulator seed: which IMU part")
    sweep.add_argument(
        "--run-seed",
        type=int,
        help="noise of this sweep (default: --seed); another value sweeps the same part again",
    )
    sweep.add_argument(
        "--speed",
        type=float,
        default=0.0,
        help="simulated clock speed (× real time); 0 = as fast as possible",
    )
    sweep.add_argument(
        "--installed-mount",
        type=int,
        default=0,
        help="the mount the IMU is on now (a plan starting on another asks for the remount)",
    )
    sweep.add_argument(
        "--mounting",
        help="name the IMU's present mounting (the CSV's mounting column): a later sweep given "
        "the same name, untouched in between, is fitted with this one as one mounting "
        "(default: a name of this sweep's own)",
    )
    sweep.add_argument(
        "--fault",
        metavar="NAME[@POSE]",
        action="append",
        help="rehearse a device fault on a sim or emulated rig from pose POSE on "
        f"({', '.join(FAULTS)}; repeat for several); a lasting one ends the run, as a fault "
        "ends a CLI sweep, a transient one (servo-late, imu-corrupt-line) is ridden out",
    )
    sweep.add_argument("--out", required=True, help="sweep CSV to write")
    sweep.set_defaults(func=lazy("acquisition", "cmd_sweep"))


def _add_fit(sub: Subparsers) -> None:
    fitp = sub.add_parser("fit", help="fit a calibration from sweep CSVs")
    fitp.add_argument("sweeps", nargs="+", help="sweep CSV file(s), fitted jointly")
    fitp.add_argument("--method", default=DEFAULT_METHOD, choices=sorted(METHOD_NAMES))
    fitp.add_argument("--rig-config", help="rig config TOML the sweeps ran on (default: seed)")
    fitp.add_argument("--out", required=True, help="calibration JSON to write")
    fitp.add_argument("--device", help="the IMU's name, kept in the calibration (its history)")
    fitp.add_argument(
        "--rig-prior",
        help="the rig's last calibration JSON (from --rig-out): the prior for its parameters",
    )
    fitp.add_argument("--rig-out", help="write the rig's own calibration (full method) here")
    fitp.add_argument(
        "--noise",
        help="the IMU's noise model (imulab noise --json): the fit's weights, kept in the "
        "calibration for the planner and the Kalman filter",
    )
    fitp.add_argument(
        "--thermal-order",
        choices=["auto", "0", "1", "2", "3"],
        help="the biases' polynomial order in temperature (default: the rig config's, auto: "
        "from the sweep's span; 0 ignores the temp column)",
    )
    joining = fitp.add_mutually_exclusive_group()
    joining.add_argument(
        "--same-mounts",
        dest="mounts",
        action="store_const",
        const="same",
        help="several sweeps: each mount is one mounting in all of them (never remounted)",
    )
    joining.add_argument(
        "--new-mounts",
        dest="mounts",
        action="store_const",
        const="new",
        help="several sweeps: every file's mounts are mountings of their own (remounted)",
    )
    fitp.set_defaults(func=lazy("calibration", "cmd_fit"), mounts="auto")


def _add_import_command(sub: Subparsers) -> None:
    imp = sub.add_parser("import", help="convert another tool's capture to the sweep CSV")
    imp.add_argument("format", choices=["imu-tk", "imucal", "rosbag"])
    imp.add_argument(
        "inputs",
        nargs="+",
        help="imu-tk: ACC.mat GYRO.mat; imucal: SESSION.csv SECTIONS.json; rosbag: BAG",
    )
    imp.add_argument("--acc-counts-per-g", type=float, default=CountsToUnits.acc_counts_per_g)
    imp.add_argument("--gyro-counts-per-dps", type=float, default=CountsToUnits.gyro_counts_per_dps)
    imp.add_argument(
        "--units",
        default="auto",
        choices=UNIT_CHOICES,
        help="imu-tk: the capture's units (default: found from gravity at rest and the turns)",
    )
    imp.add_argument("--sampling-hz", type=float, default=102.4, help="imucal session rate")
    add_rosbag_options(imp)
    imp.add_argument("--out", required=True, help="sweep CSV to write")
    imp.set_defaults(func=lazy("ros", "cmd_import_any"))


def _add_apply(sub: Subparsers) -> None:
    app = sub.add_parser("apply", help="calibrate a sweep CSV's sensor columns")
    app.add_argument("calibration", help="calibration JSON")
    app.add_argument("sweep", help="sweep CSV with raw readings")
    app.add_argument("--out", required=True, help="calibrated CSV (same columns) to write")
    app.set_defaults(func=lazy("calibration", "cmd_apply"))


def _add_export(sub: Subparsers) -> None:
    exp = sub.add_parser("export", help="a calibration or network for firmware or another tool")
    exp.add_argument("calibration", help="calibration JSON or trained model")
    exp.add_argument(
        "--format", required=True, choices=["c-header", "imucal", "px4-params", "weights-json"]
    )
    exp.add_argument("--px4-accel-id", type=int, default=0, help="px4-params: TC_A0_ID")
    exp.add_argument("--px4-gyro-id", type=int, default=0, help="px4-params: TC_G0_ID")
    exp.add_argument("--rig-config", help="rig config TOML (a network header wraps angles)")
    exp.add_argument("--out", required=True)
    exp.set_defaults(func=lazy("calibration", "cmd_export"))


def _add_noise(sub: Subparsers) -> None:
    noise = sub.add_parser("noise", help="the IMU's noise from a static capture (Allan)")
    noise.add_argument("capture", help="a static capture (imulab sweep --plan static)")
    noise.add_argument("--out", help="write Kalibr's imu.yaml here")
    noise.add_argument(
        "--json", help="write the whole report (per axis, the curves) here; - prints it"
    )
    noise.add_argument("--rostopic", default="/imu0", help="the imu.yaml's rostopic")
    noise.set_defaults(func=lazy("noise", "cmd_noise"))


def _add_train(sub: Subparsers) -> None:
    tr = sub.add_parser("train", help="train a network from sweeps to joint angles")
    tr.add_argument("sweeps", nargs="+", help="sweep CSV file(s)")
    tr.add_argument("--arch", default="hybrid", choices=["seed", "sincos", "hybrid", "sklearn"])
    tr.add_argument("--inputs", default="calibrated", choices=["raw", "calibrated"])
    tr.add_argument("--calibration", help="calibration JSON (calibrated inputs, hybrid)")
    tr.add_argument("--eval", help="a separately recorded sweep to score the model on")
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--max-epochs", type=int, default=2000)
    tr.add_argument("--device", help="torch device (default: cuda when present, else cpu)")
    tr.add_argument("--rig-config", help="rig config TOML (default: the seed rig)")
    tr.add_argument("--out", required=True, help="model file (JSON) to write")
    tr.set_defaults(func=lazy("learning", "cmd_train"))


def _add_predict(sub: Subparsers) -> None:
    pr = sub.add_parser("predict", help="joint angles from a model or a calibration")
    pr.add_argument("model", help="trained model, or a full-method calibration JSON")
    pr.add_argument("sweep", help="sweep CSV (its joint columns are ignored)")
    pr.add_argument("--rig-config", help="rig config TOML (default: the seed rig)")
    pr.add_argument("--out", required=True, help="CSV with q1, q2 per input row")
    pr.set_defaults(func=lazy("learning", "cmd_predict"))


def _add_orientation(sub: Subparsers) -> None:
    ori = sub.add_parser("orientation", help="score fused orientation against the rig's")
    ori.add_argument("sweep", help="sweep CSV with joint angles (moving rows included)")
    ori.add_argument("--calibration", required=True, help="full-method calibration JSON")
    ori.add_argument("--compare", nargs="*", help="other calibrations to score beside it")
    ori.add_argument("--rig-config", help="rig config TOML (default: the seed rig)")
    ori.add_argument("--json", action="store_true")
    ori.add_argument(
        "--filter",
        default="all",
        choices=["all", "both", "robust", "eskf", "mahony"],
        help="which filter to score (default all: the robust filter, the Kalman filter, "
        "Mahony's; both: the last two)",
    )
    ori.add_argument(
        "--out", help="write every sample's fused orientation (robust filter) and its 1σ as CSV"
    )
    ori.set_defaults(func=lazy("fusion", "cmd_orientation"))


def _add_fuse(sub: Subparsers) -> None:
    fuse = sub.add_parser("fuse", help="any recording's fused orientation, its 1σ and flags")
    fuse.add_argument("recording", help="sweep CSV (rig columns may be empty: hand-held data)")
    fuse.add_argument("--calibration", help="calibration JSON (else: taken as calibrated)")
    fuse.add_argument("--frame", default="enu", help="world frame: enu (default), ned or rig")
    fuse.add_argument("--filter", default="robust", choices=["robust"], help="the filter")
    fuse.add_argument("--out", help="fused CSV (Contract 3); else the CSV goes to stdout")
    fuse.add_argument("--json", action="store_true", help="a summary as JSON on stdout")
    fuse.set_defaults(func=lazy("fusion", "cmd_fuse"))


def _add_plan(sub: Subparsers) -> None:
    plan = sub.add_parser("plan", help="plans: check one before anything moves")
    plan_sub = plan.add_subparsers(dest="plan_command", required=True)
    check = plan_sub.add_parser("check", help="predicted uncertainty, warnings and duration")
    check.add_argument("plan", help="preset (quick, seed) or PLAN.toml")
    check.add_argument("--mounts", type=int, help="number of mounts (overrides the plan)")
    check.add_argument("--rig-config", help="rig config TOML (default: the seed rig)")
    check.add_argument("--json", action="store_true", help="print the whole report as JSON")
    check.add_argument(
        "--noise", help="the IMU's measured noise model (imulab noise --json), else the datasheet"
    )
    check.add_argument(
        "--warmup",
        type=float,
        help="°C the IMU is expected to warm over the sweep: the biases' temperature "
        "coefficients join the prediction",
    )
    check.add_argument(
        "--warmup-tau", type=float, default=300.0, help="the warm-up's time constant, s"
    )
    check.set_defaults(func=lazy("acquisition", "cmd_plan_check"))

    opt = plan_sub.add_parser(
        "optimize", help="the best plan for a rig time, or the shortest for an accuracy"
    )
    opt.add_argument("--budget-s", help="rig time to spend: 150, 150s, 5m")
    opt.add_argument(
        "--target-deg", type=float, help="the predicted held-out orientation error to reach"
    )
    opt.add_argument("--mounts", type=int, default=2, help="mounts to plan for (default 2)")
    opt.add_argument("--rig-config", help="rig config TOML (default: the seed rig)")
    opt.add_argument("--noise", help="the IMU's measured noise model, else the datasheet's")
    opt.add_argument("--out", help="write the plan as TOML here")
    opt.add_argument("--json", action="store_true", help="print plan and checks as JSON")
    opt.set_defaults(func=lazy("acquisition", "cmd_plan_optimize"))


def _add_ports(sub: Subparsers) -> None:
    ports = sub.add_parser("ports", help="list serial ports and their stable names")
    ports.add_argument("--json", action="store_true")
    ports.set_defaults(func=lazy("acquisition", "cmd_ports"))


def _add_serve(sub: Subparsers) -> None:
    serve = sub.add_parser("serve", help="start the web server")
    serve.add_argument("--host", default="127.0.0.1")
    serve.add_argument("--port", type=int, default=8000)
    serve.add_argument("--rig", default="sim", help="connect this rig at start ('' for none)")
    serve.add_argument("--rig-config", help="rig config TOML (default: the seed rig)")
    serve.add_argument("--seed", type=int, default=0, help="simulator seed")
    serve.add_argument("--sim-speed", type=float, default=1.0, help="simulated clock speed")
    serve.add_argument(
        "--db",
        help="SQLite file, or a database URL (postgresql+psycopg://user@host/db); default: "
        "IMULAB_DB, else var/imulab.sqlite in the checkout, else the user's data folder",
    )
    serve.add_argument(
        "--frontend", help="built frontend folder (default: the checkout's frontend/dist)"
    )
    serve.add_argument("--viser-port", type=int, default=8081, help="port of the 3D view")
    serve.add_argument("--no-3d", action="store_true", help="do not start the 3D view")
    serve.add_argument(
        "--foxglove-port", type=int, help="stream the live data to Foxglove on this port (loopback)"
    )
    serve.add_argument(
        "--token-file",
        help="file holding the access token (required off 127.0.0.1; or set IMULAB_TOKEN)",
    )
    serve.add_argument(
        "--token", help="access token on the command line (visible in `ps`: prefer --token-file)"
    )
    serve.add_argument(
        "--allowed-host",
        action="append",
        default=[],
        metavar="NAME",
        help="a host name the server answers to besides loopback ones (repeat; or "
        "IMULAB_ALLOWED_HOSTS, comma-separated), e.g. its name on the lab network",
    )
    serve.add_argument(
        "--max-upload-mb", type=float, default=64.0, help="largest sweep CSV an upload may be"
    )
    serve.add_argument(
        "--max-bag-mb",
        type=float,
        default=8192.0,
        help="largest ROS bag an upload may be (streamed to a temporary file, imported as a job)",
    )
    serve.add_argument(
        "--rig-name",
        help="this rig's name on a database several servers share (default: the host's "
        "name and the rig config's; or IMULAB_RIG_NAME)",
    )
    serve.add_argument(
        "--servo-port", help="the real rig's servo bus (else IMULAB_SERVO_PORT, else the config)"
    )
    serve.add_argument("--imu-port", help="the real rig's IMU (else IMULAB_IMU_PORT, or config)")
    serve.set_defaults(func=lazy("serve", "cmd_serve"))


def main(argv: Sequence[str] | None = None) -> int:
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("imulab: %(message)s"))
    log.handlers = [handler]
    log.setLevel(logging.INFO)
    log.propagate = False
    args = build_parser().parse_args(argv)
    try:
        code: int = args.func(args)
    except user_errors() as exc:
        log.error("error: %s", exc)
        return 2
    except KeyboardInterrupt:
        log.error("interrupted")
        return 130
    return code


if __name__ == "__main__":
    sys.exit(main())
