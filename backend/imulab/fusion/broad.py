"""BROAD (Laidig et al., Data 6(7), 2021; CC BY 4.0): reading a trial and its metric.

A trial: `imu_acc` m/s², `imu_gyr` rad/s, `imu_mag` µT at `sampling_rate` (286.3 Hz),
`opt_quat` the optical truth (sensor → ENU, y magnetic north; w x y z; NaN where the markers
were lost), `movement` the samples scored. The `.hdf5` files need h5py (a dev dependency);
the `.mat` copies load with scipy."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from imulab.fusion.robust import qmul

Arr = NDArray[np.float64]


@dataclass(frozen=True)
class BroadTrial:
    name: str
    rate_hz: float
    acc_mps2: Arr
    gyr_rad_s: Arr
    mag_uT: Arr
    opt_quat: Arr
    movement: NDArray[np.bool_]


def load_trial(path: Path) -> BroadTrial:
    """One trial from its .hdf5 or .mat file."""
    if path.suffix == ".mat":
        from scipy.io import loadmat

        raw = loadmat(path)
        get = {k: np.asarray(v) for k, v in raw.items() if not k.startswith("__")}
        rate = float(np.squeeze(get["sampling_rate"]))
    else:
        import h5py  # type: ignore[import-untyped]

        with h5py.File(path, "r") as f:
            get = {k: np.asarray(f[k]) for k in f}
            rate = float(f.attrs["sampling_rate"])
    return BroadTrial(
        name=path.stem,
        rate_hz=rate,
        acc_mps2=np.ascontiguousarray(get["imu_acc"], dtype=float),
        gyr_rad_s=np.ascontiguousarray(get["imu_gyr"], dtype=float),
        mag_uT=np.ascontiguousarray(get["imu_mag"], dtype=float),
        opt_quat=np.asarray(get["opt_quat"], dtype=float),
        movement=np.asarray(get["movement"]).astype(bool).ravel(),
    )


def errors_deg(q: Arr, q_truth: Arr) -> tuple[Arr, Arr, Arr]:
    """BROAD's errors (deg) per sample, e = q ⊗ q_truth⁻¹ in the earth frame: total
    2·acos|w|, heading 2·atan|z/w|, inclination 2·acos√(w² + z²); NaN where the truth is."""
    inv = q_truth * np.array([1.0, -1.0, -1.0, -1.0])
    e = qmul(q, inv)
    w, z = np.abs(e[:, 0]), e[:, 3]
    total = 2 * np.arccos(np.clip(w, 0, 1))
    heading = 2 * np.arctan(np.abs(z / np.where(w == 0, 1e-12, w)))
    inclination = 2 * np.arccos(np.clip(np.sqrt(w**2 + z**2), 0, 1))
    return np.degrees(total), np.degrees(heading), np.degrees(inclination)


def rmse_deg(q: Arr, trial: BroadTrial) -> dict[str, float]:
    """Total, heading and inclination RMSE (deg) over the trial's movement samples."""
    total, heading, inclination = errors_deg(q, trial.opt_quat)
    scored = trial.movement & np.isfinite(total)
    return {
        name: float(np.sqrt(np.mean(err[scored] ** 2)))
        for name, err in (("total", total), ("heading", heading), ("inclination", inclination))
    }
