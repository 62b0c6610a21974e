"""Per-pose statistics of a sweep's static samples, the input of the rig-referenced fits."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from imulab.data.sweep_csv import SweepData

Arr = NDArray[np.float64]
MIN_DISTINCT_POSES = 6
# Each pose is summarised by a 20 % trimmed mean: corrupted serial lines cannot move it,
# quantised readings do not bias it (a median would snap to a count), and on Gaussian noise
# its variance is only about 1/0.94 of the mean's.
TRIM = 0.2
TRIMMED_VARIANCE_FACTOR = 1 / 0.94
DISTINCT_ACC_G = 0.05  # poses whose mean gravity differs by less are the same pose


class FitError(ValueError):
    """Data that cannot support the requested fit; the message says what is missing."""


DEAD_CHANNEL_SPREAD = 1e-6  # in the sensor's units: a reading that never moves is stuck


def refuse_dead_channels(values: Arr, sensor: str, source: str) -> None:
    """A channel that reads (nearly) the same value in every sample is a dead sensor axis."""
    dead = [axis for axis, spread in zip("xyz", np.ptp(values, axis=0), strict=True)
            if spread < DEAD_CHANNEL_SPREAD]  # fmt: skip
    if dead:
        raise FitError(
            f"{source}: {sensor} channel(s) {', '.join(dead)} never change: "
            "a dead sensor axis or a stuck reading?"
        )


@dataclass(frozen=True)
class PoseStats:
    """Robust per-pose means (trimmed) of the static samples, one row per pose."""

    pose: NDArray[np.int64]
    mount: NDArray[np.int64]
    q_deg: Arr  # (k, 2), measured; NaN without a rig
    acc_g: Arr  # (k, 3)
    gyro_dps: Arr
    mag_uT: Arr
    n_samples: NDArray[np.int64]
    torque: Arr  # (k,) servo 2's torque during the pose: 1 on, 0 released (torque check)
    temp_c: Arr  # (k,) the die's temperature, °C (NaN without a `temp` column)
    # per-sample noise (1σ, robust, pooled over poses and axes), measured within the poses
    acc_noise_g: float
    gyro_noise_dps: float
    mag_noise_uT: float

    def __len__(self) -> int:
        return len(self.pose)

    def mean_sigma(self, per_sample_sigma: float) -> Arr:
        """1σ of each pose's trimmed mean, from the per-sample σ."""
        return np.sqrt(TRIMMED_VARIANCE_FACTOR / self.n_samples) * per_sample_sigma


def pose_stats(data: SweepData) -> PoseStats:
    """Group static samples (pose ≥ 0) by pose; trimmed means resist corrupted lines."""
    static = np.flatnonzero(data.pose >= 0)
    if len(static) == 0:
        raise FitError(f"{data.source} has no static samples (every row has pose = -1)")
    order = static[np.argsort(data.pose[static], kind="stable")]
    poses, starts, counts = np.unique(data.pose[order], return_index=True, return_counts=True)
    # Poses of equal sample count are processed together as one (poses, samples, 3) block.
    by_size: dict[int, list[int]] = {}
    for k, n in enumerate(counts):
        by_size.setdefault(int(n), []).append(k)
    blocks = [
        (np.array(ks), order[starts[ks][:, None] + np.arange(n)]) for n, ks in by_size.items()
    ]

    def mean_by_pose(values: Arr) -> Arr:
        out = np.empty((len(poses), values.shape[1]))
        for ks, rows in blocks:
            ordered = np.sort(values[rows], axis=1)
            cut = int(TRIM * rows.shape[1])
            out[ks] = ordered[:, cut : rows.shape[1] - cut].mean(axis=1)
        return out

    def within_pose_noise(values: Arr) -> float:
        """Robust per-sample σ: the median absolute deviation within each pose, pooled."""
        mads = [
            np.median(np.abs(values[rows] - np.median(values[rows], axis=1, keepdims=True)), axis=1)
            for _, rows in blocks
            if rows.shape[1] >= 3
        ]
        if not mads:
            return float("nan")
        return float(1.4826 * np.sqrt(np.mean(np.square(np.concatenate(mads)))))

    stats = PoseStats(
        pose=poses,
        mount=data.mount[order[starts]],
        q_deg=mean_by_pose(data.q_deg),
        acc_g=mean_by_pose(data.acc_g),
        gyro_dps=mean_by_pose(data.gyro_dps),
        mag_uT=mean_by_pose(data.mag_uT),
        n_samples=counts,
        torque=mean_by_pose(data.torque_on[:, None])[:, 0],
        temp_c=mean_by_pose(data.temp_c[:, None])[:, 0],
        acc_noise_g=within_pose_noise(data.acc_g),
        gyro_noise_dps=within_pose_noise(data.gyro_dps),
        mag_noise_uT=within_pose_noise(data.mag_uT),
    )
    distinct = _count_distinct(stats.acc_g)
    if distinct < MIN_DISTINCT_POSES:
        moved = np.ptp(stats.q_deg, axis=0) if np.isfinite(stats.q_deg).all() else np.zeros(2)
        why = (
            f": the joints turned {moved.max():.0f}° but gravity barely turned in the IMU — "
            "is the IMU fixed to the tool, or a servo mounted a quarter turn wrong (both "
            "axes vertical)?"
            if len(stats) >= MIN_DISTINCT_POSES and moved.max() > 30.0
            else ""
        )
        raise FitError(
            f"{data.source} has {distinct} distinct static pose(s); a fit needs at least "
            f"{MIN_DISTINCT_POSES} orientations that differ by more than {DISTINCT_ACC_G} g" + why
        )
    return stats


def _count_distinct(acc: Arr, enough: int = MIN_DISTINCT_POSES) -> int:
    """How many of the poses' mean readings (g) differ by more than DISTINCT_ACC_G, counting
    no further than `enough`."""
    kept = np.empty((0, 3))
    for a in acc:
        if not (np.linalg.norm(kept - a, axis=1) <= DISTINCT_ACC_G).any():
            kept = np.vstack([kept, a])
            if len(kept) >= enough:
                break
    return len(kept)
