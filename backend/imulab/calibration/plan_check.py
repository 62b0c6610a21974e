"""Before anything moves: what a plan will determine, how well, and how long it takes.

The uncertainties are the Cramér–Rao bound of the full method for this plan: the fit's
information (with the same priors) evaluated at a nominal part (datasheet values), the
datasheet noise and the rig's joint noise, from the fit's Jacobian there (no fit is run:
calibration/nominal_information.py). The duration is the physical limit: every move at the
plan's speed, the settle time, and each pose's samples at the serial line's rate. Beside
TRIAD's held-out error the check predicts what the operator sees, the fused orientation's
(`fused_error_deg`: static and moving, the gyroscope and the rig's joints included).
"""

from __future__ import annotations

from dataclasses import replace
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from imulab.calibration import priors
from imulab.calibration.contract import NoiseModel, SensorObservability
from imulab.calibration.gyro_fit import MAX_OTHER_JOINT_DEG, MIN_MOVE_DEG
from imulab.calibration.nominal_information import nominal_information
from imulab.calibration.observability import (
    MAG_ADVICE,
    RIG_ADVICE,
    RIG_PRIOR,
    describe,
    remount_advice,
    sensor_observability,
)
from imulab.calibration.orientation_error import (
    fused_error_deg,
    gyro_moving_terms_deg,
    orientation_sensitivity,
    predicted_orientation_error_deg,
)
from imulab.calibration.plan_report import (
    FusedError,
    GyroPrediction,
    NoiseAssumed,
    PlanReport,
    ThermalPrediction,
)
from imulab.calibration.poses import PoseStats
from imulab.calibration.thermal import GYRO_LINEAR_SIGMA_DPS_PER_C, ThermalDesign, plan_thermal
from imulab.data.plans import PlannedPose, SweepPlan, expand
from imulab.rig.config import RigConfig
from imulab.rig.kinematics import RigKinematics, mount_transform

Arr = NDArray[np.float64]
DEFAULT_WARMUP_TAU_S = 300.0  # an IMU board's self-heating, about five minutes
WARMUP_START_C = 25.0  # where the planner's die starts (only the rise matters)
ALIASED = 1.5  # the biases' σ grow this much with the temperature model: say why


def planner_field(rig: RigConfig) -> Arr:
    """The Earth's field the planner assumes, world frame (µT): the config's magnitude (else
    50 µT) at its dip, north along x."""
    field = rig.fit.earth_field_uT or 50.0
    dip = np.radians(rig.fit.earth_field_dip_deg)
    return field * np.array([np.cos(dip), 0.0, -np.sin(dip)])


@lru_cache(maxsize=8)
def _sensitivity(field: tuple[float, float, float]) -> Arr:
    return orientation_sensitivity(np.array(field))


def planner_sensitivity(rig: RigConfig) -> Arr:
    """A of calibration/orientation_error.py in the field the planner assumes (cached)."""
    f = planner_field(rig)
    return _sensitivity((float(f[0]), float(f[1]), float(f[2])))


def predicted_error_deg(cov: Arr, rig: RigConfig) -> float:
    """The held-out orientation error (RMS, deg) a fit's covariance predicts."""
    return predicted_orientation_error_deg(cov, planner_sensitivity(rig))


def pose_end_times_s(
    poses: list[PlannedPose], speed_rpm: float, settle_s: float, rate_hz: float
) -> Arr:
    """When each pose's last sample is taken, s from the first pose's move: every move at
    the plan's speed (the slower joint's), the settle, each pose's samples at the line rate.
    The move to the first pose (from wherever the arm is) and remounts are not counted."""
    speed_dps = speed_rpm * 6.0
    ends, t = [], 0.0
    previous = (poses[0].q1_deg, poses[0].q2_deg) if poses else (0.0, 0.0)
    for p in poses:
        t += max(abs(p.q1_deg - previous[0]), abs(p.q2_deg - previous[1])) / speed_dps
        t += settle_s + p.samples / rate_hz
        ends.append(t)
        previous = (p.q1_deg, p.q2_deg)
    return np.array(ends)


def plan_duration_s(plan: SweepPlan, rig: RigConfig) -> float:
    """Moves at the plan's speed + settling + the samples' transfer at the line rate."""
    rate = rig.imu.sample_rate_hz
    if plan.hold_s is not None:  # one move (from wherever the arm is: not counted) and a hold
        chunks = plan.hold_chunks(rate)
        return plan.settle_s + chunks * plan.samples_per_pose / rate
    ends = pose_end_times_s(expand(plan), plan.speed_rpm, plan.settle_s, rate)
    return float(ends[-1]) if len(ends) else 0.0


def nominal_stats(
    plan: SweepPlan, rig: RigConfig, field_world: Arr, noise_model: NoiseModel | None = None
) -> PoseStats:
    """A nominal part's noise-free readings at the plan's poses, in `field_world` (µT)."""
    kin = RigKinematics(rig)
    poses = expand(plan)
    mounts = [mount_transform(m) for m in rig.mounts]
    R_world_imu: dict[tuple[int, float, float], Arr] = {}  # a pose at several sample counts
    acc, mag = [], []
    for p in poses:
        key = (p.mount, p.q1_deg, p.q2_deg)
        if key not in R_world_imu:
            R_world_imu[key] = kin.T_world_imu(p.q1_deg, p.q2_deg, mounts[p.mount])[:3, :3]
        R = R_world_imu[key]
        acc.append(R.T @ np.array([0.0, 0.0, 1.0]))
        mag.append(R.T @ field_world)
    k = len(poses)
    return PoseStats(
        pose=np.arange(k),
        mount=np.array([p.mount for p in poses]),
        q_deg=np.array([[p.q1_deg, p.q2_deg] for p in poses]),
        acc_g=np.array(acc),
        gyro_dps=np.zeros((k, 3)),
        mag_uT=np.array(mag),
        n_samples=np.array([p.samples for p in poses]),
        torque=np.array([1.0 if p.torque else 0.0 for p in poses]),
        temp_c=np.full(k, np.nan),
        acc_noise_g=_sigma(noise_model, "accelerometer", rig, priors.DATASHEET_ACC_NOISE_G),
        gyro_noise_dps=_sigma(noise_model, "gyroscope", rig, priors.DATASHEET_GYRO_NOISE_DPS),
        mag_noise_uT=_sigma(noise_model, "magnetometer", rig, priors.DATASHEET_MAG_NOISE_UT),
    )


def _sigma(model: NoiseModel | None, sensor: str, rig: RigConfig, datasheet: float) -> float:
    """Per-sample σ at the rig's line rate: the measured model's where it has the sensor."""
    measured = model.per_sample_sigma(sensor, rig.imu.sample_rate_hz) if model else None
    return datasheet if measured is None else measured


def _gyro_matrix_std(
    stats: PoseStats, rig: RigConfig, R_world_imu: Arr, joint_gain_std: float = 0.0
) -> Arr:
    """σ of the gyroscope matrix from the plan's single-joint moves (linear model θ = M w),
    with the fit's floors: the joints' noise off the diagonal, their gains' σ on it."""
    dq = np.abs(np.diff(stats.q_deg, axis=0))
    single = (
        (stats.mount[1:] == stats.mount[:-1])
        & (dq.min(axis=1) <= MAX_OTHER_JOINT_DEG)
        & (dq.max(axis=1) >= MIN_MOVE_DEG)
    )
    a = np.flatnonzero(single)
    prior = np.where(np.eye(3) == 1, priors.GYRO_SCALE_SIGMA, priors.GYRO_CROSS_SIGMA)
    if not len(a):
        return prior
    turns = R_world_imu[a].transpose(0, 2, 1) @ R_world_imu[a + 1]
    Wm = np.degrees(Rotation.from_matrix(turns).as_rotvec())
    angle = np.linalg.norm(Wm, axis=1)
    # a turn past 180° reads as the shorter one the other way: the joint turned max(dq), so
    # the rotation vector is the same axis, 360° − angle the other way
    past = (angle > 0) & (dq[a].max(axis=1) > 180.0)
    Wm[past] *= ((angle[past] - 360.0) / angle[past])[:, None]
    sigma_move = np.sqrt(2) * rig.fit.joint_noise_deg
    std = np.array(
        [
            np.sqrt(np.diag(np.linalg.inv(Wm.T @ Wm / sigma_move**2 + np.diag(1 / prior[i] ** 2))))
            for i in range(3)
        ]
    )
    floor = np.radians(rig.fit.joint_noise_deg) * (1 - np.eye(3)) + joint_gain_std * np.eye(3)
    return np.sqrt(std**2 + floor**2)


GYRO_DETERMINED = 0.25  # a gyroscope matrix σ this far below its prior is well determined
GYRO_UNDETERMINED = 0.5  # ... and one above this share of its prior is not determined at all
GYRO_NAMES = [f"gyro M[{r},{c}]" for r in "xyz" for c in "xyz"]


def gyro_observability(matrix_std: Arr) -> SensorObservability:
    """The gyroscope matrix's elements the plan's single-joint moves leave undetermined (σ
    above GYRO_UNDETERMINED of the datasheet's spread), in observability's shape."""
    prior = np.where(np.eye(3) == 1, priors.GYRO_SCALE_SIGMA, priors.GYRO_CROSS_SIGMA)
    loose = (np.asarray(matrix_std) > GYRO_UNDETERMINED * prior).ravel()
    undetermined = [n for n, bad in zip(GYRO_NAMES, loose, strict=True) if bad]
    return SensorObservability(parameters=9, rank=9 - len(undetermined), undetermined=undetermined)


def gyro_note(observability: SensorObservability) -> str | None:
    """A warning where the plan's moves leave part of the gyroscope's matrix undetermined."""
    missing = observability.undetermined
    if not missing:
        return None
    return (
        f"warning: the gyroscope's {', '.join(missing)} stay undetermined (at the "
        "datasheet's ±3 %/±2 %): the plan's single-joint moves turn the IMU about too few "
        "axes in its frame (q1-only moves turn it about one at a fixed q2). Add q2 moves, "
        "and q1 moves at several q2 on each mount"
    )


GYRO_BUDGET_SHARE = 0.25  # of the seed grid's predicted fused error while moving, a parameter
GYRO_TERM_NAMES = [*GYRO_NAMES, "gyro bias x", "gyro bias y", "gyro bias z"]


def gyro_beyond_budget(report: PlanReport, grid: PlanReport) -> list[str]:
    """The gyroscope's parameters a plan (its check, `report`) leaves worse than the seed
    grid (`grid`, its check on as many mounts) by more than the error budget allows: each
    one's part of the fused orientation's error while moving (`gyro_moving_terms_deg`) may
    exceed the grid's by GYRO_BUDGET_SHARE of the grid's whole predicted moving error (in
    quadrature), no more."""

    def terms(r: PlanReport) -> Arr:
        g = r.gyroscope
        return gyro_moving_terms_deg(np.asarray(g.matrix_std), np.full(3, g.bias_std_dps))

    mine, seed = terms(report), terms(grid)
    if grid.fused_error_deg is None:
        raise ValueError(f"the plan check of {grid.plan!r} predicts no fused error")
    allowed = GYRO_BUDGET_SHARE * grid.fused_error_deg.moving
    excess = np.sqrt(np.clip(mine**2 - seed**2, 0.0, None))
    return [n for n, e in zip(GYRO_TERM_NAMES, excess, strict=True) if e > allowed]


def pose_times_s(plan: SweepPlan, rig: RigConfig) -> Arr:
    """When each pose's samples are taken (s from the start, at mid-sampling): moves at the
    plan's speed, settling, samples at the line rate; remounts not counted."""
    rate = rig.imu.sample_rate_hz
    poses = expand(plan)
    ends = pose_end_times_s(poses, plan.speed_rpm, plan.settle_s, rate)
    return ends - np.array([p.samples for p in poses]) / rate / 2


def _gyro_thermal_std(stats: PoseStats, design: ThermalDesign) -> list[float]:
    """σ of the gyroscope bias's temperature coefficients (per axis alike): the static poses'
    linear model in (b, K, cₖ) with their priors."""
    X = np.column_stack([np.ones(len(stats)), stats.acc_g, design.powers(stats.temp_c)])
    w = 1.0 / stats.mean_sigma(stats.gyro_noise_dps) ** 2
    prior = np.array(
        [
            priors.GYRO_BIAS_SIGMA_DPS,
            *[priors.GYRO_G_SENSITIVITY_SIGMA] * 3,
            *design.prior_sigma(GYRO_LINEAR_SIGMA_DPS_PER_C),
        ]
    )
    cov = np.linalg.inv((X.T * w) @ X + np.diag(1.0 / prior**2))
    return [float(v) for v in np.sqrt(np.diag(cov))[4:]]


def assess_plan(
    plan: SweepPlan,
    rig: RigConfig,
    noise_model: NoiseModel | None = None,
    warmup_c: float | None = None,
    warmup_tau_s: float = DEFAULT_WARMUP_TAU_S,
) -> PlanReport:
    """Predicted σ per parameter, observability in words, and the sweep's duration; the
    noise is the measured model's where given, else the datasheet's (the report says which).
    `warmup_c`: the die is expected to warm this much from the sweep's start (first order,
    time constant `warmup_tau_s`): the biases' temperature coefficients join the bound."""
    plan.check_against(rig)
    if plan.hold_s is not None:
        return _hold_check(plan, rig, noise_model)
    field_world = planner_field(rig)
    stats = nominal_stats(plan, rig, field_world, noise_model)
    thermal: ThermalDesign | None = None
    thermal_notes: list[str] = []
    if warmup_c:
        times = pose_times_s(plan, rig)
        temps = WARMUP_START_C + warmup_c * (1.0 - np.exp(-times / warmup_tau_s))
        stats = replace(stats, temp_c=temps)
        thermal, thermal_notes = plan_thermal(stats, "auto")
    sol = nominal_information(stats, rig, field_world, thermal)
    if thermal is not None:
        # Temperature aliased with orientation (a grid whose temperature follows its pose
        # order) would make the accelerometer's matrix and the mounts less certain once the
        # biases may drift; the biases' own σ at T₀ grow anyway (they are interpolated).
        watched = np.r_[sol.layout.acc_T, sol.layout.mounts]
        constant = nominal_information(stats, rig, field_world).std()
        inflation = float(np.max(sol.std()[watched] / constant[watched]))
        if inflation > ALIASED:
            thermal_notes.append(
                f"temperature: with the biases drifting in temperature this plan leaves the "
                f"accelerometer's matrix or the mounts {inflation:.1f}× less certain: the die "
                "warms along the pose order, so temperature is aliased with orientation; "
                "cycle the grid (the warmup plan) to see every orientation at many temperatures"
            )
    std = sol.std()
    R_world_imu = sol.R_base_imu

    def observed(prefix: str) -> SensorObservability:
        return sensor_observability(sol.names, sol.fisher_data, sol.prior_sigma, std, prefix)

    observability = {"accelerometer": observed("acc "), "magnetometer": observed("mag ")}
    notes = [
        describe(
            "accelerometer",
            observability["accelerometer"],
            remount_advice(rig, sol.rig.mount_ids),
        ),
        describe("magnetometer", observability["magnetometer"], MAG_ADVICE),
    ]
    if sol.rig.size:
        observability["rig"] = observed("rig ")
        notes.append(describe("the rig", observability["rig"], RIG_ADVICE, RIG_PRIOR))
        if not plan.torque_check:
            notes.append(
                "the rig: without torque-check poses the field of servo 2's holding current "
                "is not told apart from its magnets' (set torque_check to measure it)"
            )
    else:
        notes.append(
            "the rig: this rig's fit takes its nominal chain as exact (fit.rig_model = false): "
            "a bent bracket or a tilted table will show as IMU error"
        )
    gyro_bias_std = stats.gyro_noise_dps / np.sqrt(float(stats.n_samples.sum()) * 0.94)
    gains = [float(v) for n, v in zip(sol.names, std, strict=True) if n.endswith(" gain")]
    gyro_matrix_std = _gyro_matrix_std(stats, rig, R_world_imu, max(gains, default=0.0))
    observability["gyroscope"] = gyro_observability(gyro_matrix_std)
    notes.append(gyro_note(observability["gyroscope"]))
    thermal_report = None
    if warmup_c:
        thermal_report = ThermalPrediction(
            warmup_c=warmup_c,
            warmup_tau_s=warmup_tau_s,
            span_c=float(np.ptp(stats.temp_c)),
            order=thermal.order if thermal is not None else 0,
            determined=bool(thermal is not None and thermal.determined),
            gyro_thermal_std_dps=_gyro_thermal_std(stats, thermal) if thermal else [],
        )
    notes += thermal_notes
    triad = predicted_error_deg(sol.cov, rig)
    fused = fused_error_deg(
        triad, gyro_matrix_std, np.full(3, gyro_bias_std), rig.fit.joint_noise_deg
    )
    return PlanReport(
        plan=plan.name,
        poses=len(stats),
        duration_s=plan_duration_s(plan, rig),
        noise_assumed=NoiseAssumed(
            acc_g=stats.acc_noise_g,
            mag_uT=stats.mag_noise_uT,
            gyro_dps=stats.gyro_noise_dps,
            joint_deg=rig.fit.joint_noise_deg,
        ),
        noise_source=(
            "datasheet (MPU-9250)"
            if noise_model is None
            else f"measured ({noise_model.source or 'a static capture'})"
        ),
        std={name: float(s) for name, s in zip(sol.names, std, strict=True)},
        orientation_error_deg=triad,
        fused_error_deg=FusedError(**fused),
        gyroscope=GyroPrediction(
            bias_std_dps=float(gyro_bias_std), matrix_std=gyro_matrix_std.tolist()
        ),
        observability=observability,
        notes=[n for n in notes if n is not None],
        thermal=thermal_report,
    )


def _hold_check(plan: SweepPlan, rig: RigConfig, noise_model: NoiseModel | None) -> PlanReport:
    """A static hold calibrates nothing: its check is its duration, the gyro bias it pins
    down, and what to do with it."""
    rate = rig.imu.sample_rate_hz
    hold_h = (plan.hold_s or 0.0) / 3600
    samples = plan.hold_chunks(rate) * plan.samples_per_pose
    gyro = _sigma(noise_model, "gyroscope", rig, priors.DATASHEET_GYRO_NOISE_DPS)
    return PlanReport(
        plan=plan.name,
        poses=1,
        duration_s=plan_duration_s(plan, rig),
        noise_assumed=NoiseAssumed(
            acc_g=_sigma(noise_model, "accelerometer", rig, priors.DATASHEET_ACC_NOISE_G),
            mag_uT=_sigma(noise_model, "magnetometer", rig, priors.DATASHEET_MAG_NOISE_UT),
            gyro_dps=gyro,
            joint_deg=rig.fit.joint_noise_deg,
        ),
        noise_source="datasheet (MPU-9250)" if noise_model is None else "measured",
        std={},
        gyroscope=GyroPrediction(
            bias_std_dps=gyro / float(np.sqrt(samples)),
            matrix_std=np.where(
                np.eye(3) == 1, priors.GYRO_SCALE_SIGMA, priors.GYRO_CROSS_SIGMA
            ).tolist(),
        ),
        observability={},
        notes=[
            f"a static hold of {hold_h:.2f} h at one pose: it measures the IMU's "
            "noise (imulab noise: Allan deviation, Kalibr's imu.yaml), not a calibration. "
            "The bias random walk shows at τ beyond a tenth of the hold: an MPU-9250's needs "
            "two hours or more"
        ],
    )
