"""`imulab train` and `imulab predict`."""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

import numpy as np

from imulab.calibration.contract import (
    load_calibration,
)
from imulab.commands.calibration import (
    load_model_or_calibration,
    recorded_device,
    write_atomically,
)
from imulab.data.sweep_csv import (
    concat,
    read_sweep_csv,
)
from imulab.learning.advice import advise
from imulab.learning.geometric import geometric_angles
from imulab.learning.metrics import angle_metrics
from imulab.learning.model_file import NetworkModel
from imulab.learning.train import predict_angles
from imulab.rig.config import load_rig_config

log = logging.getLogger("imulab")


def cmd_train(args: argparse.Namespace) -> int:
    from imulab.learning.train import TrainOptions, default_calibration, train

    rig = load_rig_config(args.rig_config)
    data = concat([read_sweep_csv(p) for p in args.sweeps])
    advice = advise(args.arch, args.inputs, len(np.unique(data.pose[data.pose >= 0])))
    if advice.warning:
        log.warning("warning: %s", advice.warning)
    cal = load_calibration(args.calibration) if args.calibration else None
    if cal is None and advice.needs_calibration:
        cal = default_calibration(data, rig, recorded_device(args.sweeps))
        fitted = cal.report
        assert fitted is not None
        log.info(
            "no --calibration: fitted one with the full method from the training sweep "
            "(%s poses, accelerometer %.2f mg, magnetometer %.3f µT RMS)",
            fitted.poses,
            fitted.accelerometer_norm_residual_mg_rms,
            fitted.magnetometer_norm_residual_uT_rms,
        )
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
    if args.eval:
        other = read_sweep_csv(args.eval)
        keep = other.pose >= 0
        q = predict_angles(model, other, rig)[keep]
        model.metrics = {
            **(model.metrics or {}),
            "separate_sweep": angle_metrics(q, other.q_deg[keep], rig),
        }
    write_atomically(args.out, json.dumps(model.model_dump()) + "\n")
    metrics = dict(model.metrics or {})
    if cal is not None and cal.mounts and args.eval:
        # the other route, on the same separate sweep, for the table
        other = read_sweep_csv(args.eval)
        keep = other.pose >= 0
        q = geometric_angles(cal, other, rig)[keep]
        metrics["separate_sweep_geometric_route"] = angle_metrics(q, other.q_deg[keep], rig)
    first, second = (rig.joints[j].name for j in (0, 1))
    for part, m in metrics.items():
        a, b = m.joints[first], m.joints[second]
        log.info(
            "%-15s %s RMSE %.3f°, max %.2f° | %s RMSE %.3f°, max %.2f°  (%d samples)",
            part,
            first,
            a.rmse_deg,
            a.max_error_deg,
            second,
            b.rmse_deg,
            b.max_error_deg,
            m.samples,
        )
    log.info("model written to %s", args.out)
    return 0


def cmd_predict(args: argparse.Namespace) -> int:
    rig = load_rig_config(args.rig_config)
    source = load_model_or_calibration(args.model)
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
