"""The quality gates' verdict as the calibration JSON carries it (`report.quality`).

One verdict per sensor that has a gate: PASS or FAIL (`pass`) and its checks, each with the
figure (`value`), its threshold (`limit`) and whether it is within it. The accelerometer's
gate is always there; the gyroscope's where the sweep has moves (calibration/gyro_gate.py),
the magnetometer's where it has a field. The JSON's keys are fixed: other tools read them.
Fields a file carries beyond these are kept as they are.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class _Open(BaseModel):
    """`pass` in the JSON, `pass_` in Python; other fields kept as they are."""

    model_config = ConfigDict(extra="allow", populate_by_name=True, serialize_by_alias=True)


class GateCheck(_Open):
    """One check: the figure, its threshold, and whether it is within it (at most the limit,
    or at least it for a coverage)."""

    value: float
    limit: float
    pass_: bool = Field(alias="pass")

    @classmethod
    def of(cls, value: float, limit: float, at_least: bool = False) -> GateCheck:
        """The check of `value` against `limit` (the value rounded to 4 decimals, as shown)."""
        ok = value >= limit if at_least else value <= limit
        return cls(value=round(value, 4), limit=limit, pass_=bool(ok))


class _Checks(_Open):
    def named(self) -> list[tuple[str, GateCheck]]:
        """(name in the JSON, check) for each check, in the JSON's order."""
        return [(name, getattr(self, name)) for name in type(self).model_fields]

    def all_pass(self) -> bool:
        return all(check.pass_ for _, check in self.named())


class AccelerometerChecks(_Checks):
    norm_residual_mg: GateCheck = Field(description="RMS of |acc| − 1 g over the poses, mg")


class GyroscopeChecks(_Checks):
    move_error_deg_rms: GateCheck = Field(
        description="RMS angle between the integrated gyroscope and the reference, deg"
    )
    move_error_deg_worst: GateCheck = Field(description="the worst move's, deg")


class MagnetometerChecks(_Checks):
    """MotionCal's figures, in percent of the field, and the dip angle's spread."""

    fit_error_percent: GateCheck
    coverage_percent: GateCheck = Field(
        description="share of the sphere the field's directions visit (at least the limit)"
    )
    variance_percent: GateCheck
    wobble_percent: GateCheck
    dip_spread_deg: GateCheck


class GateVerdict(_Open):
    """A sensor's gate: it passes where every check does."""

    pass_: bool = Field(alias="pass")
    checks: _Checks


class AccelerometerVerdict(GateVerdict):
    checks: AccelerometerChecks


class GyroscopeVerdict(GateVerdict):
    checks: GyroscopeChecks
    moves: int = Field(description="the moves integrated")
    reference: Literal["rig", "gravity"] = Field(
        description="what they were compared with: the rig's rotation, or gravity's (hand-held)"
    )


class MagnetometerVerdict(GateVerdict):
    checks: MagnetometerChecks


class QualityReport(_Open):
    """Every sensor's gate; a sensor without one is left out of the JSON."""

    accelerometer: AccelerometerVerdict
    gyroscope: GyroscopeVerdict | None = None
    magnetometer: MagnetometerVerdict | None = None

    def verdicts(self) -> list[tuple[str, GateVerdict]]:
        """(sensor, verdict) for each sensor with a gate, in the JSON's order."""
        found = ((name, getattr(self, name)) for name in type(self).model_fields)
        return [(name, verdict) for name, verdict in found if verdict is not None]
