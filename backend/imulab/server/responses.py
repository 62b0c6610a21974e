"""What the API answers, route by route: the response models (the OpenAPI schema the console's
TypeScript types are generated from, frontend/src/api-types.ts).

Rich documents (a calibration, a simulator's truth) are their own models, a run's documents
open JSON; the shapes here are the ones the console and lab scripts read field by field, each
derived from the model of what it shows (a stored row, a rig's description) where there is one
(made from it by `View.model_validate(row, from_attributes=True)`).
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from imulab.calibration.contract import Calibration
from imulab.calibration.diagnostics import PoseDiagnostics
from imulab.calibration.history import CalibrationHistory
from imulab.calibration.plan_report import PlanReport
from imulab.calibration.plan_words import PlanWords, plan_words
from imulab.data.plans import GridAxis, SweepPlan
from imulab.devices.ports import PortInfo
from imulab.interop.kalibr import NoiseReportFile
from imulab.rig.config import RigConfig
from imulab.service.rig_answers import RigDescription
from imulab.storage import CalibrationRecord, RigCalibrationRecord, RunRecord


class Out(BaseModel):
    """An answer: every field is in it (a default is a value, not an absence), which the
    schema says, so the generated TypeScript types need no `?` where there is none."""

    model_config = ConfigDict(json_schema_serialization_defaults_required=True)


class Open(Out):
    """Typed where the console reads it; other fields are passed on as they are."""

    model_config = ConfigDict(extra="allow", json_schema_serialization_defaults_required=True)


class Health(Out):
    status: str


class Viz(Out):
    port: int | None
    path: str | None


class PresetPlan(Out):
    """A preset plan (a grid: SweepPlan's fields), and how many poses it has over all its
    mounts."""

    name: str
    q1: GridAxis
    q2: GridAxis
    samples_per_pose: int
    settle_s: float
    speed_rpm: float
    serpentine: bool
    mounts: int
    torque_check: bool
    hold_s: float | None = None
    cycles: int = 1
    poses: int


class PlanCheck(PlanWords, Out):
    """A plan's predicted σ per parameter (the full method's Cramér–Rao bound), what it
    leaves undetermined, and its duration: calibration/plan_words.py's `PlanWords`."""

    @classmethod
    def of(cls, report: PlanReport) -> PlanCheck:
        """A plan check's report with its words."""
        return cls.model_validate(dict(plan_words(report)))


class PlanPreview(Out):
    plan: SweepPlan
    poses: list[tuple[int, float, float]] = Field(description="[mount, q1_deg, q2_deg]")
    check: PlanCheck


class OptimizedPlan(PlanPreview):
    seed_grid: PlanCheck = Field(description="the seed grid's check on as many mounts")


class PreviewCleared(Out):
    poses: int


class RunView(RunRecord):
    """A stored run, of any rig (storage's `RunRecord`)."""


class CalibrationRow(CalibrationRecord):
    """A stored calibration's listing row (storage's `CalibrationRecord`)."""


class RunDetail(RunView):
    calibrations: list[CalibrationRow]


class FitResult(Out):
    id: str = Field(description="the stored calibration's id")
    job_id: str
    run_id: str
    method: str
    calibration: Calibration


class UploadFit(Out):
    method: str
    calibration: Calibration


class ActiveCalibration(Out):
    id: str | None


class Diagnostics(PoseDiagnostics, Out):
    """Per pose of one calibration's run (calibration/diagnostics.py's `PoseDiagnostics`),
    with the calibration it is of."""

    id: str
    run_id: str
    method: str


class History(CalibrationHistory, Out):
    """Every device's calibrations over time (calibration/history.py's `CalibrationHistory`),
    with the stored files that could not be read."""

    unreadable: list[str] = Field(
        default_factory=list, description="stored calibrations that cannot be read (their ids)"
    )


class Rigs(Out):
    kinds: dict[str, str]
    config: RigConfig
    connected: RigDescription | None
    rig_name: str = Field(description="this server's rig, as runs and jobs name it")


class PortView(PortInfo):
    """A serial port a `real` connect may use (devices/ports.py's `PortInfo`)."""


class Disconnected(Out):
    status: str


class RigCalibrationEntry(RigCalibrationRecord):
    """One of a rig's calibrations (storage's `RigCalibrationRecord`)."""


class RigHealth(Out):
    """A rig's own calibration: the latest (the prior of its next fit, the live view's
    kinematics), its history in the order of the sweeps, and what drifted last time."""

    rig: str = Field(description="the physical rig: its name and back-end")
    latest: RigCalibrationEntry | None
    history: list[RigCalibrationEntry]
    drift: list[str]


class Faults(Out):
    available: dict[str, str]
    active: list[str]


class TrainingAdviceView(Out):
    poses: int
    recommended: int
    needs_calibration: bool
    warning: str | None


class NoiseReportView(NoiseReportFile, Open):
    """A static capture's noise (interop/kalibr.py's `NoiseReportFile`: per axis the fitted
    terms, the Allan curves, the warnings), beside the datasheet's."""

    datasheet: dict[str, float] = Field(
        description="the MPU-9250 datasheet's white noise density per sensor (units/√Hz)"
    )
