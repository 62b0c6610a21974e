"""`imulab sweep` and `imulab plan check`."""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from imulab import __version__
from imulab.acquisition.executor import SweepControl, SweepExecutor
from imulab.calibration.adaptive import adaptive_plan
from imulab.calibration.contract import load_noise_model
from imulab.calibration.plan_check import assess_plan, plan_duration_s
from imulab.calibration.plan_optimizer import optimize, seed_grid_check
from imulab.calibration.plan_words import plan_lines, plan_words
from imulab.data.documents import (
    Document,
    Fault,
    PoseDone,
    Remounted,
    RemountNeeded,
    Replan,
)
from imulab.data.plans import (
    GridAxis,
    PlanError,
    SweepPlan,
    parse_duration,
    plan_toml,
    resolve_plan,
)
from imulab.data.sweep_csv import COLUMNS, sweep_meta_path, write_rows
from imulab.devices.faults import FAULTS, FaultInjector, NotInjectable, UnknownFault
from imulab.devices.interfaces import RigBackend, Simulated
from imulab.devices.registry import open_rig
from imulab.rig.config import RigConfig, load_rig_config

log = logging.getLogger("imulab")


class _CsvWriter:
    """Document subscriber that appends each pose's rows to `OUT.partial` as it completes,
    and renames it to OUT when the run ends (so a crash keeps every finished pose)."""

    def __init__(
        self,
        out: Path,
        control: SweepControl | None = None,
        faults_at: list[tuple[int, Callable[[], None]]] | None = None,
        hold_s: float | None = None,
        mounting: tuple[int, str] | None = None,
    ) -> None:
        """`mounting`: (the installed mount, the name of that mounting of the IMU); each
        remount in the sweep starts a mounting named OUT-STEM/mount N (the `mounting`
        column, which tells `imulab fit` which sweeps' mounts are one mounting)."""
        self.out = out
        self.mountings = dict([mounting]) if mounting is not None else {}
        self.control = control  # set: remounts are confirmed by the operator at the terminal
        self.faults_at = faults_at or []  # (pose, inject): rehearsed faults from that pose on
        self.hold_s = hold_s  # a static hold: progress in minutes, not poses
        self.partial = out.with_name(out.name + ".partial")
        self.file = self.partial.open("w", newline="")
        self.file.write(",".join((*COLUMNS, "mounting")) + "\n")

    def __call__(self, doc: Document) -> None:
        if isinstance(doc, Remounted):
            self.mountings[doc.mount] = f"{self.out.stem}/mount {doc.mount}"
        if isinstance(doc, PoseDone):
            write_rows(self.file, doc.rows, header=False, mountings=self.mountings)
            self.file.flush()
            for pose, inject in self.faults_at:
                if doc.poses_done == pose:
                    inject()
            if doc.poses_done % max(1, doc.poses_total // 20, 6 if self.hold_s else 1) == 0 or (
                doc.poses_done == doc.poses_total
            ):
                if self.hold_s is not None:
                    recorded = float(doc.rows[-1][0] or 0.0)
                    log.info("static: %.1f of %.0f min", recorded / 60, self.hold_s / 60)
                else:
                    log.info("pose %d/%d", doc.poses_done, doc.poses_total)
        elif isinstance(doc, Replan):
            log.info(
                "after %d poses (%.0f s): predicted %.4f°; %s",
                doc.poses_done,
                doc.spent_s,
                doc.predicted_deg,
                doc.reason,
            )
        elif isinstance(doc, RemountNeeded):
            log.info("remount: %s", doc.instruction)
            if self.control is not None:
                input("Press Enter once the IMU is remounted (Ctrl-C aborts)… ")
                self.control.confirm_remount(doc.mount)
        elif isinstance(doc, Fault):
            log.error("fault: %s", doc.message)

    def finish(self) -> None:
        self.file.close()
        self.partial.replace(self.out)


def cmd_sweep(args: argparse.Namespace) -> int:
    config = load_rig_config(args.rig_config)
    if args.adaptive:
        if args.budget_s is None:
            raise PlanError("--adaptive needs --budget-s (the rig time it may spend)")
        plan = adaptive_plan(
            config, parse_duration(args.budget_s), args.target_deg, args.mounts or 2
        )
    elif args.budget_s or args.target_deg:
        raise PlanError("--budget-s and --target-deg are for --adaptive (or plan optimize)")
    else:
        plan = resolve_plan(args.plan, args.mounts)
    if plan.hold_s is not None:
        plan = _held(plan, args, config)
    elif plan.cycles > 1 and args.duration and not args.pose:
        plan = _warm_for(plan, parse_duration(args.duration), config)
    elif args.duration or args.pose:
        raise PlanError(
            "--duration is for a static hold (--plan static) or a warm-up (--plan warmup); "
            "--pose for a static hold"
        )
    plan.check_against(config)
    speed = math.inf if args.speed == 0 else args.speed
    if not 0 <= args.installed_mount < len(config.mounts):
        raise PlanError(
            f"--installed-mount {args.installed_mount}: rig {config.name!r} defines mounts "
            f"0–{len(config.mounts) - 1}"
        )
    rig = open_rig(args.rig, config, seed=args.seed, speed=speed, run_seed=args.run_seed)
    rig.remounted(args.installed_mount)  # where the IMU is (a simulated one is put there)
    truth = rig.truth() if isinstance(rig, Simulated) else None
    out = Path(args.out)
    # Simulated and emulated rigs remount themselves; a real one waits for the operator.
    self_remounting = args.rig in ("sim", "emulated")
    control = SweepControl()
    faults_at = [_fault(spec, rig) for spec in args.fault or []]
    for pose, inject in faults_at:
        if pose == 0:
            inject()
    mounting = args.mounting or f"{out.stem}/mount {args.installed_mount}"
    writer = _CsvWriter(
        out,
        None if self_remounting else control,
        faults_at,
        plan.hold_s,
        (args.installed_mount, mounting),
    )
    if plan.hold_s is not None:
        q1, q2 = plan.grid()[0]
        log.info(
            "static hold on rig %s at q1 = %g°, q2 = %g° for %.0f min, stored every %d samples",
            args.rig,
            q1,
            q2,
            plan.hold_s / 60,
            plan.samples_per_pose,
        )
    else:
        log.info(
            "sweep %r on rig %s: %d poses on %d mount(s)",
            plan.name,
            args.rig,
            plan.total_poses(),
            plan.mounts,
        )
    executor = SweepExecutor(
        rig,
        config,
        plan,
        out.stem,
        writer,
        control,
        auto_remount=self_remounting,
        truth=truth,
        installed_mount=args.installed_mount,
    )
    try:
        stop = executor.run()
    except KeyboardInterrupt:  # Ctrl-C: what is recorded is kept, under its own name
        writer.finish()
        rig.close()
        log.warning("interrupted: every finished pose (or hold chunk) is in %s", out)
        return 130
    writer.finish()
    rig.close()
    meta = {
        "format": "imulab-sweep-meta",
        "rig": rig.describe().as_json(),
        "plan": plan.model_dump(),
        "installed_mount_at_start": args.installed_mount,
        "mountings": {str(m): name for m, name in writer.mountings.items()},
        "exit_status": stop.exit_status,
        "poses_done": stop.poses_done,
        "link": {
            "servo_retries": stop.servo_retries,
            "imu_corrupt_lines": stop.imu_corrupt_lines,
            "imu_dropped_lines": stop.imu_dropped_lines,
        },
        "software": f"imulab {__version__}",
    }
    sweep_meta_path(out).write_text(json.dumps(meta, indent=2) + "\n")
    if truth is not None:
        truth_path = out.with_suffix(".truth.json")
        truth_path.write_text(json.dumps(truth.as_json(), indent=2) + "\n")
        log.info("ground truth of the simulated IMU: %s", truth_path)
    log.info("%s: %d poses written to %s", stop.exit_status, stop.poses_done, out)
    if stop.servo_retries or stop.imu_corrupt_lines or stop.imu_dropped_lines:
        log.info(
            "the link rode out %d servo status packets asked for again, %d corrupt IMU lines "
            "(skipped) and %d lost",
            stop.servo_retries,
            stop.imu_corrupt_lines,
            stop.imu_dropped_lines,
        )
    return 0 if stop.exit_status == "success" else 1


def _fault(spec: str, rig: RigBackend) -> tuple[int, Callable[[], None]]:
    """`NAME[@POSE]` → (the pose it starts at, a call that injects it)."""
    name, _, at = spec.partition("@")
    if name not in FAULTS:
        raise UnknownFault(f"no fault {name!r}; faults: {', '.join(FAULTS)}")
    if not isinstance(rig, FaultInjector):
        raise NotInjectable(f"the {rig.name} rig's faults are real ones: use --rig sim or emulated")
    if at and not at.isdigit():
        raise PlanError(f"--fault {spec}: POSE must be a pose number, got {at!r}")
    return int(at or 0), lambda: rig.inject_fault(name)


def cmd_plan_check(args: argparse.Namespace) -> int:
    config = load_rig_config(args.rig_config)
    noise_model = load_noise_model(args.noise) if args.noise else None
    report = assess_plan(
        resolve_plan(args.plan, args.mounts),
        config,
        noise_model,
        warmup_c=args.warmup,
        warmup_tau_s=args.warmup_tau,
    )
    if args.json:
        sys.stdout.write(json.dumps(plan_words(report).model_dump(), indent=2) + "\n")
        return 0
    lines = plan_lines(report)
    sys.stdout.write("\n".join(lines) + "\n")
    return 0


def cmd_ports(args: argparse.Namespace) -> int:
    """List serial ports with the stable names to use in the rig config's [ports]."""
    from imulab.devices.ports import available_ports

    ports = available_ports()
    if args.json:
        sys.stdout.write(json.dumps([p.as_dict() for p in ports], indent=2) + "\n")
        return 0
    if not ports:
        sys.stdout.write("no serial ports found (is the adapter plugged in?)\n")
    for p in ports:
        sys.stdout.write(f"{p.device:24s} {p.stable_name:40s} {p.description}\n")
    return 0


def _warm_for(plan: SweepPlan, duration_s: float, config: RigConfig) -> SweepPlan:
    """A warm-up whose cycles fill about `duration_s` of rig time per mount."""
    one = plan.model_copy(update={"cycles": 2, "mounts": 1})
    per_cycle = plan_duration_s(one, config) - plan_duration_s(
        plan.model_copy(update={"cycles": 1, "mounts": 1}), config
    )
    cycles = max(1, min(1000, round(duration_s / max(per_cycle, 1e-3))))
    return SweepPlan.model_validate({**plan.model_dump(), "cycles": cycles})


def _held(plan: SweepPlan, args: argparse.Namespace, config: RigConfig) -> SweepPlan:
    """A static hold with the command line's --duration and --pose (Q1,Q2 in degrees)."""
    update: dict[str, Any] = {}
    if args.duration:
        update["hold_s"] = parse_duration(args.duration)
    if args.pose:
        try:
            q1, q2 = (float(v) for v in args.pose.split(","))
        except ValueError:
            raise PlanError(f"--pose {args.pose!r}: give Q1,Q2 in degrees, e.g. 135,150") from None
        update["q1"] = GridAxis(start_deg=q1, stop_deg=q1, step_deg=1.0)
        update["q2"] = GridAxis(start_deg=q2, stop_deg=q2, step_deg=1.0)
    held = SweepPlan.model_validate({**plan.model_dump(), **update})
    held.check_against(config)
    return held


def cmd_plan_optimize(args: argparse.Namespace) -> int:
    """The best plan within a rig-time budget, or the shortest that meets a target."""
    config = load_rig_config(args.rig_config)
    noise_model = load_noise_model(args.noise) if args.noise else None
    budget = parse_duration(args.budget_s) if args.budget_s else None
    result = optimize(
        config, budget_s=budget, target_deg=args.target_deg, mounts=args.mounts,
        noise_model=noise_model,
    )  # fmt: skip
    report = assess_plan(result.plan, config, noise_model)
    grid = seed_grid_check(config, args.mounts, noise_model)
    grid_error = grid.orientation_error_deg or float("nan")  # a grid's check predicts it
    if args.out:
        Path(args.out).write_text(plan_toml(result.plan))
    if args.json:
        out = {
            "plan": result.plan.model_dump(exclude_none=True),
            "check": report.model_dump(),
            "seed": grid.model_dump(),
        }
        sys.stdout.write(json.dumps(out, indent=2) + "\n")
        return 0
    lines = [
        f"optimized plan: {result.plan.total_poses()} poses on {result.plan.mounts} mount(s), "
        f"{report.duration_s:.0f} s of rig time; predicted held-out orientation error "
        f"{result.predicted_deg:.4f}° (noise: {report.noise_source})",
        f"seed grid:      {grid.poses} poses, {grid.duration_s:.0f} s; predicted "
        f"{grid_error:.4f}° "
        f"(the optimized plan: {result.predicted_deg / grid_error:.2f}× the "
        f"error in {report.duration_s / grid.duration_s:.1%} of the time)",
        f"{'parameter':26s} {'optimized σ':>12s} {'seed grid σ':>12s}",
    ]
    for name, std in report.std.items():
        if not name.startswith(("mount", "field")):
            lines.append(f"  {name:24s} {std:12.3g} {grid.std.get(name, float('nan')):12.3g}")
    gyro, gyro_grid = report.gyroscope, grid.gyroscope
    lines.append(f"  {'gyro bias':24s} {gyro.bias_std_dps:12.3g} {gyro_grid.bias_std_dps:12.3g}")
    for i, axis in enumerate("xyz"):
        lines.append(
            f"  {'gyro M[' + axis + ',' + axis + ']':24s} {gyro.matrix_std[i][i]:12.3g} "
            f"{gyro_grid.matrix_std[i][i]:12.3g}"
        )
    lines += [f"note: {n}" for n in report.notes if n]
    if args.out:
        lines.append(f"written to {args.out} (imulab sweep --plan {args.out})")
    sys.stdout.write("\n".join(lines) + "\n")
    return 0
