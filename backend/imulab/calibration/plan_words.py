"""One plan check, said the same way by the CLI (`imulab plan check`) and the Plan page:
the duration in words, the predicted orientation error, and one row per parameter with its
σ in its unit and whether the plan determines it (the gyroscope's bias included)."""

from __future__ import annotations

from pydantic import Field

from imulab.calibration.plan_report import PlanReport, ReportModel

# A parameter's unit by the start of its name (the full fit's layout; first match wins).
UNITS = (
    ("acc bias", "g"),
    ("acc M", "1"),
    ("mag bias", "µT"),
    ("mag M", "1"),
    ("field", "µT"),
    ("mount", "rad"),  # a small rotation vector off the nominal mount
    ("rig servo 2 field", "µT"),
    ("rig holding field", "µT"),
    ("rig q1 gain", "1"),
    ("rig q2 gain", "1"),
    ("rig", "°"),  # base tilt, servo 2's axis, the pots' harmonics
    ("gyro bias", "°/s"),
    ("gyro thermal", "°/s/°Cᵏ"),
)


def unit_of(name: str) -> str:
    return next((unit for start, unit in UNITS if name.startswith(start)), "")


def duration_words(seconds: float) -> str:
    """The plan's duration as both say it: its physical limit, so 'at least'."""
    span = f"{seconds:.0f} s" if seconds < 120 else f"{seconds / 60:.1f} min"
    return f"{span} at least (moves, settling and samples at the line rate; remounts not counted)"


class PlanRow(ReportModel):
    """One parameter's predicted σ, in its unit, and whether the plan determines it."""

    name: str
    std: float
    unit: str
    determined: bool


class PlanWords(PlanReport):
    """A plan check with its words (the server's answer, the CLI's --json)."""

    duration_words: str = Field("", description="the duration as the CLI says it too")
    rows: list[PlanRow] = Field(
        default_factory=list, description="every parameter's σ with its unit (the CLI's rows)"
    )


def plan_rows(report: PlanReport) -> list[PlanRow]:
    """Every parameter's predicted σ with its unit and whether the plan determines it
    (undetermined: the prior only), then the gyroscope's bias (and thermal terms)."""
    undetermined = {n for o in report.observability.values() for n in o.undetermined}
    rows = [
        PlanRow(name=name, std=std, unit=unit_of(name), determined=name not in undetermined)
        for name, std in report.std.items()
    ]
    rows.append(
        PlanRow(name="gyro bias", std=report.gyroscope.bias_std_dps, unit="°/s", determined=True)
    )
    thermal = report.thermal.gyro_thermal_std_dps if report.thermal is not None else []
    for k, std in enumerate(thermal):
        rows.append(
            PlanRow(name=f"gyro thermal c{k + 1}", std=std, unit="°/s/°Cᵏ", determined=True)
        )
    return rows


def plan_words(report: PlanReport) -> PlanWords:
    """The report with its words: `duration_words` and `rows`."""
    return PlanWords(
        **dict(report), duration_words=duration_words(report.duration_s), rows=plan_rows(report)
    )


def plan_lines(report: PlanReport) -> list[str]:
    """The CLI's text of a plan check (the Plan page shows the same rows)."""
    said = plan_words(report)
    error = report.orientation_error_deg
    fused = report.fused_error_deg
    lines = [
        f"plan {report.plan}: {report.poses} poses, {said.duration_words}",
        *(
            [f"predicted held-out orientation error {error:.4f}° (TRIAD)"]
            if error is not None
            else []
        ),
        *(
            [
                f"predicted fused orientation error {fused.static:.3f}° static, "
                f"{fused.moving:.3f}° moving (gyroscope and the rig's joints included)"
            ]
            if fused is not None
            else []
        ),
        f"predicted 1σ (Cramér–Rao bound of the full method; noise: {report.noise_source}):",
    ]
    for row in said.rows:
        flag = "" if row.determined else "  not determined: prior only"
        lines.append(f"  {row.name:24s} {row.std:.3g} {row.unit}{flag}")
    return lines + [f"note: {n}" for n in report.notes]
