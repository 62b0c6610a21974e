"""The `imulab` command: sweep, fit and serve."""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from imulab import __version__
from imulab.acquisition.documents import Document, Fault, PoseDone, RemountNeeded
from imulab.acquisition.executor import SweepExecutor
from imulab.acquisition.plans import PlanError, resolve_plan
from imulab.acquisition.sweep_csv import (
    COLUMNS,
    SweepCsvError,
    concat,
    read_sweep_csv,
    write_rows,
    write_sweep_csv,
)
from imulab.calibration.contract import (
    Calibration,
    CalibrationError,
    load_calibration,
    parse_calibration,
)
from imulab.calibration.fit import DEFAULT_METHOD, METHODS, fit, source_entry
from imulab.calibration.plan_check import check_plan
from imulab.calibration.poses import FitError
from imulab.devices.interfaces import DeviceError
from imulab.devices.registry import UnknownRigError, open_rig, rig_kinds
from imulab.interop.exports import c_header, imucal_json
from imulab.interop.imu_tk import CountsToUnits, import_imu_tk
from imulab.interop.imucal import import_imucal
from imulab.learning.export import c_header as net_c_header
from imulab.learning.export import weights_json
from imulab.learning.geometric import geometric_angles
from imulab.learning.metrics import angle_metrics
from imulab.learning.model_file import ModelError, NetworkModel, parse_model
from imulab.learning.train import predict_angles
from imulab.rig.config import RigConfigError, load_rig_config
from imulab.server.settings import UnsafeBindError

log = logging.getLogger("imulab")
USER_ERRORS = (
    PlanError,
    SweepCsvError,
    FitError,
    CalibrationError,
    RigConfigError,
    UnknownRigError,
    DeviceError,
    UnsafeBindError,
    ModelError,
)


class _CsvWriter:
    """Document subscriber that appends each pose's rows to `OUT.partial` as it completes,
    and renames it to OUT when the run ends (so a crash keeps every finished pose)."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.partial = out.with_name(out.name + ".partial")
        self.file = self.partial.open("w", newline="")
        self.file.write(",".join(COLUMNS) + "\n")

    def __call__(self, doc: Document) -> None:
        if isinstance(doc, PoseDone):
            write_rows(self.file, doc.rows, header=False)
            self.file.flush()
            if doc.poses_done % max(1, doc.poses_total // 20) == 0 or (
                doc.poses_done == doc.poses_total
            ):
                log.info("pose %d/%d", doc.poses_done, doc.poses_total)
        elif isinstance(doc, RemountNeeded):
            log.info("remount: %s", doc.instruction)
        elif isinstance(doc, Fault):
            log.error("fault: %s", doc.message)

    def finish(self) -> None:
        self.file.close()
        self.partial.replace(self.out)


def cmd_sweep(args: argparse.Namespace) -> int:
    config = load_rig_config(args.rig_config)
    plan = resolve_plan(args.plan, args.mounts)
    plan.check_against(config)
    speed = math.inf if args.speed == 0 else args.speed
    rig = open_rig(args.rig, config, seed=args.seed, speed=speed, run_seed=args.run_seed)
    truth_of = getattr(rig, "truth", None)
    truth = truth_of() if callable(truth_of) else None
    out = Path(args.out)
    writer = _CsvWriter(out)
    log.info(
        "sweep %r on rig %s: %d poses × %d mount(s)",
        plan.name,
        args.rig,
        plan.poses_per_mount(),
        plan.mounts,
    )
    # A simulated rig remounts itself; a real one would wait for the operator.
    stop = SweepExecutor(
        rig, config, plan, out.stem, writer, auto_remount=args.rig == "sim", truth=truth
    ).run()
    writer.finish()
    rig.close()
    if truth is not None:
        truth_path = out.with_suffix(".truth.json")
        truth_path.write_text(json.dumps(truth, indent=2) + "\n")
        log.info("ground truth of the simulated IMU: %s", truth_path)
    log.info("%s: %d poses written to %s", stop.exit_status, stop.poses_done, out)
    return 0 if stop.exit_status == "success" else 1


def cmd_fit(args: argparse.Namespace) -> int:
    sweeps, sources = [], []
    for path in args.sweeps:
        sweeps.append(read_sweep_csv(path))
        sources.append(source_entry(Path(path).name, Path(path).read_bytes()))
    cal = fit(sweeps, args.method, sources, rig=load_rig_config(args.rig_config))
    out = Path(args.out)
    _write_atomically(out, cal.to_json())
    report = cal.model_dump().get("report", {})
    log.info(
        "%s fit of %d pose(s): accelerometer norm residual %.2f mg RMS, magnetometer %.3f µT RMS",
        args.method,
        report.get("poses", 0),
        report.get("accelerometer_norm_residual_mg_rms", math.nan),
        report.get("magnetometer_norm_residual_uT_rms", math.nan),
    )
    for note in report.get("notes", []):
        log.warning("%s", note)
    log.info("calibration written to %s", out)
    return 0


def _write_atomically(path: str | Path, text: str) -> None:
    out = Path(path)
    tmp = out.with_name(out.name + ".partial")
    tmp.write_text(text)
    tmp.replace(out)


def cmd_import(args: argparse.Namespace) -> int:
    if args.format == "imu-tk":
        if len(args.inputs) != 2:
            raise SweepCsvError("imu-tk import takes two files: ACC.mat GYRO.mat")
        units = CountsToUnits(
            acc_counts_per_g=args.acc_counts_per_g, gyro_counts_per_dps=args.gyro_counts_per_dps
        )
        rows = import_imu_tk(args.inputs[0], args.inputs[1], units)
    else:
        if len(args.inputs) != 2:
            raise SweepCsvError("imucal import takes two files: SESSION.csv SECTIONS.json")
        rows = import_imucal(args.inputs[0], args.inputs[1], args.sampling_hz)
    n = write_sweep_csv(args.out, rows)
    poses = len({r[2] for r in rows if r[2] is not None and r[2] >= 0})
    log.info("%d rows, %d still intervals written to %s", n, poses, args.out)
    return 0


def cmd_apply(args: argparse.Namespace) -> int:
    cal = load_calibration(args.calibration)
    data = read_sweep_csv(args.sweep)
    acc, gyro, mag = cal.apply(data.acc_g, data.gyro_dps, data.mag_uT)
    rows = replace(data, acc_g=acc, gyro_dps=gyro, mag_uT=mag).rows()
    n = write_sweep_csv(args.out, rows)
    log.info("%d calibrated rows written to %s", n, args.out)
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    source = _load_model_or_calibration(args.calibration)
    if isinstance(source, NetworkModel):
        if args.format == "imucal":
            raise ModelError("imucal's format holds calibrations, not networks")
        rig = load_rig_config(args.rig_config)
        text = net_c_header(source, rig) if args.format == "c-header" else weights_json(source)
    elif args.format == "weights-json":
        raise CalibrationError("weights-json is for trained networks; this is a calibration")
    else:
        text = c_header(source) if args.format == "c-header" else imucal_json(source)
    _write_atomically(args.out, text)
    log.info("%s written to %s", args.format, args.out)
    return 0


def cmd_plan_check(args: argparse.Namespace) -> int:
    config = load_rig_config(args.rig_config)
    report = check_plan(resolve_plan(args.plan, args.mounts), config)
    if args.json:
        sys.stdout.write(json.dumps(report, indent=2) + "\n")
        return 0
    minutes = report["duration_s"] / 60
    lines = [
        f"plan {report['plan']}: {report['poses']} poses, {minutes:.1f} min at least "
        "(moves + settling + samples at the line rate; remounts not counted)",
        "predicted 1σ (Cramér–Rao bound of the full method):",
    ]
    lines += [
        f"  {name:24s} {std:.3g}"
        for name, std in report["std"].items()
        if not name.startswith(("mount", "field"))
    ]
    lines += [f"  gyro bias                {report['gyroscope']['bias_std_dps']:.3g}"]
    lines += [f"note: {n}" for n in report["notes"]]
    sys.stdout.write("\n".join(lines) + "\n")
    return 0


def _load_model_or_calibration(path: str) -> NetworkModel | Calibration:
    text = Path(path).read_text() if Path(path).is_file() else ""
    if not text:
        raise ModelError(f"cannot read {path}")
    if '"imulab-model"' in text:
        return parse_model(text, path)
    return parse_calibration(text, path)


def cmd_train(args: argparse.Namespace) -> int:
    from imulab.learning.train import TrainOptions, train

    rig = load_rig_config(args.rig_config)
    data = concat([read_sweep_csv(p) for p in args.sweeps])
    cal = load_calibration(args.calibration) if args.calibration else None
    opts = TrainOptions(
        arch=args.arch,
        inputs=args.inputs,
        seed=args.seed,
        max_epochs=args.max_epochs,
        device=args.device,
    )

    def progress(epoch: int, train_loss: float, val_loss: float) -> bool:
        if epoch % 50 == 0:
            log.info("epoch %d: train loss %.3g, validation loss %.3g", epoch, train_loss, val_loss)
        return True

    model = train(data, rig, opts, cal, progress)
    report = model.model_dump()
    if args.eval:
        other = read_sweep_csv(args.eval)
        keep = other.pose >= 0
        q = predict_angles(model, other, rig)[keep]
        report["metrics"]["separate_sweep"] = angle_metrics(q, other.q_deg[keep], rig)
    _write_atomically(args.out, json.dumps(report) + "\n")
    if cal is not None and cal.model_dump().get("mounts") and args.eval:
        # the other route, on the same separate sweep, for the table
        other = read_sweep_csv(args.eval)
        keep = other.pose >= 0
        q = geometric_angles(cal, other, rig)[keep]
        report["metrics"]["separate_sweep_geometric_route"] = angle_metrics(
            q, other.q_deg[keep], rig
        )
    for part, m in report["metrics"].items():
        log.info(
            "%-15s q1 RMSE %.3f°, max %.2f° | q2 RMSE %.3f°, max %.2f°  (%d samples)",
            part,
            m["q1"]["rmse_deg"],
            m["q1"]["max_error_deg"],
            m["q2"]["rmse_deg"],
            m["q2"]["max_error_deg"],
            m["samples"],
        )
    log.info("model written to %s", args.out)
    return 0


def cmd_predict(args: argparse.Namespace) -> int:
    rig = load_rig_config(args.rig_config)
    source = _load_model_or_calibration(args.model)
    data = read_sweep_csv(args.sweep)
    if isinstance(source, NetworkModel):
        q = predict_angles(source, data, rig)
    else:
        q = geometric_angles(source, data, rig)
    out = Path(args.out)
    tmp = out.with_name(out.name + ".partial")
    with tmp.open("w", newline="") as f:
        f.write("q1,q2\n")
        f.writelines(f"{a:.6f},{b:.6f}\n" for a, b in q)
    tmp.replace(out)
    log.info("%d rows of joint angles written to %s", len(q), out)
    return 0


def cmd_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from imulab.server.app import create_app
    from imulab.server.settings import ServerSettings

    settings = ServerSettings(
        host=args.host,
        port=args.port,
        db_path=Path(args.db),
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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="imulab", description=__doc__)
    parser.add_argument("--version", action="version", version=f"imulab {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    sweep = sub.add_parser("sweep", help="run a sweep and write the sweep CSV")
    sweep.add_argument("--rig", default="sim", help=f"rig back-end: {', '.join(rig_kinds())}")
    sweep.add_argument("--rig-config", help="rig config TOML (default: the seed rig)")
    sweep.add_argument("--plan", default="quick", help="preset (quick, seed) or PLAN.toml")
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
    sweep.add_argument("--out", required=True, help="sweep CSV to write")
    sweep.set_defaults(func=cmd_sweep)

    fitp = sub.add_parser("fit", help="fit a calibration from sweep CSVs")
    fitp.add_argument("sweeps", nargs="+", help="sweep CSV file(s), fitted jointly")
    fitp.add_argument("--method", default=DEFAULT_METHOD, choices=sorted(METHODS))
    fitp.add_argument("--rig-config", help="rig config TOML the sweeps ran on (default: seed)")
    fitp.add_argument("--out", required=True, help="calibration JSON to write")
    fitp.set_defaults(func=cmd_fit)

    imp = sub.add_parser("import", help="convert another tool's capture to the sweep CSV")
    imp.add_argument("format", choices=["imu-tk", "imucal"])
    imp.add_argument(
        "inputs", nargs="+", help="imu-tk: ACC.mat GYRO.mat; imucal: SESSION.csv SECTIONS.json"
    )
    imp.add_argument("--acc-counts-per-g", type=float, default=CountsToUnits.acc_counts_per_g)
    imp.add_argument("--gyro-counts-per-dps", type=float, default=CountsToUnits.gyro_counts_per_dps)
    imp.add_argument("--sampling-hz", type=float, default=102.4, help="imucal session rate")
    imp.add_argument("--out", required=True, help="sweep CSV to write")
    imp.set_defaults(func=cmd_import)

    app = sub.add_parser("apply", help="calibrate a sweep CSV's sensor columns")
    app.add_argument("calibration", help="calibration JSON")
    app.add_argument("sweep", help="sweep CSV with raw readings")
    app.add_argument("--out", required=True, help="calibrated CSV (same columns) to write")
    app.set_defaults(func=cmd_apply)

    exp = sub.add_parser("export", help="a calibration or network for firmware or another tool")
    exp.add_argument("calibration", help="calibration JSON or trained model")
    exp.add_argument("--format", required=True, choices=["c-header", "imucal", "weights-json"])
    exp.add_argument("--rig-config", help="rig config TOML (a network header wraps angles)")
    exp.add_argument("--out", required=True)
    exp.set_defaults(func=cmd_export)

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
    tr.set_defaults(func=cmd_train)

    pr = sub.add_parser("predict", help="joint angles from a model or a calibration")
    pr.add_argument("model", help="trained model, or a full-method calibration JSON")
    pr.add_argument("sweep", help="sweep CSV (its joint columns are ignored)")
    pr.add_argument("--rig-config", help="rig config TOML (default: the seed rig)")
    pr.add_argument("--out", required=True, help="CSV with q1, q2 per input row")
    pr.set_defaults(func=cmd_predict)

    plan = sub.add_parser("plan", help="plans: check one before anything moves")
    plan_sub = plan.add_subparsers(dest="plan_command", required=True)
    check = plan_sub.add_parser("check", help="predicted uncertainty, warnings and duration")
    check.add_argument("plan", help="preset (quick, seed) or PLAN.toml")
    check.add_argument("--mounts", type=int, help="number of mounts (overrides the plan)")
    check.add_argument("--rig-config", help="rig config TOML (default: the seed rig)")
    check.add_argument("--json", action="store_true", help="print the whole report as JSON")
    check.set_defaults(func=cmd_plan_check)

    serve = sub.add_parser("serve", help="start the web server")
    serve.add_argument("--host", default="127.0.0.1")
    serve.add_argument("--port", type=int, default=8000)
    serve.add_argument("--rig", default="sim", help="connect this rig at start ('' for none)")
    serve.add_argument("--rig-config", help="rig config TOML (default: the seed rig)")
    serve.add_argument("--seed", type=int, default=0, help="simulator seed")
    serve.add_argument("--sim-speed", type=float, default=1.0, help="simulated clock speed")
    serve.add_argument("--db", default="var/imulab.sqlite", help="SQLite database file")
    serve.add_argument("--frontend", default="frontend/dist", help="built frontend folder")
    serve.add_argument("--viser-port", type=int, default=8081, help="port of the 3D view")
    serve.add_argument("--no-3d", action="store_true", help="do not start the 3D view")
    serve.add_argument("--token", help="access token (required off 127.0.0.1)")
    serve.set_defaults(func=cmd_serve)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("imulab: %(message)s"))
    log.handlers = [handler]
    log.setLevel(logging.INFO)
    log.propagate = False
    args = build_parser().parse_args(argv)
    try:
        code: int = args.func(args)
    except USER_ERRORS as exc:
        log.error("error: %s", exc)
        return 2
    except KeyboardInterrupt:
        log.error("interrupted")
        return 130
    return code


if __name__ == "__main__":
    sys.exit(main())
