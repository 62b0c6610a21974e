"""The websockets' messages: what /ws/live and /ws/documents send, as typed models.

They are not HTTP answers, so FastAPI does not put them in the schema; `server/openapi.py`
adds them as extra component schemas, and the console's TypeScript (`frontend/src/messages.ts`)
takes its shapes from the generated `api-types.ts`. A field typed `Omitted[...]` is left out of
the JSON when it is None (the message has no such part); a field typed `X | None` is always
sent, null when it has no value. `as_json` is the one way to turn them into the data the
stream encodes.
"""

from __future__ import annotations

from typing import Annotated, Any, TypeVar

from pydantic import BaseModel, ConfigDict, Field
from pydantic.json_schema import SkipJsonSchema

from imulab.fusion.filters import FilterKind

T = TypeVar("T")


def _is_none(value: object) -> bool:
    return value is None


def _no_default(field_schema: dict[str, Any]) -> None:
    # openapi-typescript makes a field with a default required; an Omitted one is optional.
    field_schema.pop("default", None)


# Absent from the JSON (and optional, never null, in the schema) when None.
Omitted = Annotated[
    T | SkipJsonSchema[None], Field(exclude_if=_is_none, json_schema_extra=_no_default)
]

# A reading: null where the IMU lacks the sensor (JSON has no NaN).
Reading = float | None
# A sample's nine readings [ax, ay, az, gx, gy, gz, mx, my, mz] (g, deg/s, µT), and its row on
# the stream: [t, ax, …, mz] (t: sensor s, always a number).
Readings = tuple[Reading, Reading, Reading, Reading, Reading, Reading, Reading, Reading, Reading]
SampleRow = tuple[
    float, Reading, Reading, Reading, Reading, Reading, Reading, Reading, Reading, Reading
]


class Message(BaseModel):
    """A websocket message: its JSON is `as_json()`'s, the keys the schema says."""

    model_config = ConfigDict(frozen=True)

    def as_json(self) -> dict[str, Any]:
        """The data `json.dumps` encodes: the Omitted fields that are None left out, the rest
        as they are (Python mode, so a document's extra fields are encoded as before)."""
        return self.model_dump()


class FusionFlags(Message):
    """What the robust filter used for this sample."""

    rest: bool
    gravity_used: bool
    field_used: bool
    field_disturbed: bool
    heading_free: bool


class FusedNote(Message):
    """No fused orientation for this sample, and why (the stream lacks a sensor the filter
    needs)."""

    note: str


class FusedOrientation(Message):
    """The filter's orientation for the newest sample: R_world_imu's quaternion (scalar first;
    world: the rig's level frame, or ENU with y magnetic north without a rig frame), its 1σ
    total uncertainty (deg; null where the filter gives none) and, where the rig's joints and
    the calibration's mount give the rig's orientation, the angle between them (deg)."""

    wxyz: tuple[float, float, float, float]
    calibration: str = Field(description="the active calibration's id")
    note: str | None = Field(description="what the view cannot show, and why")
    filter: FilterKind
    sigma_deg: float | None
    error_deg: Omitted[float] = Field(
        default=None, description="to the rig's DH orientation; absent without a rig comparison"
    )


class RobustFusedOrientation(FusedOrientation):
    """The robust filter's orientation: its σ split into inclination and heading (deg; the
    heading's null while it is free) and this sample's flags."""

    sigma_inclination_deg: float
    sigma_heading_deg: float | None
    flags: FusionFlags


# What the live stream says of the fused orientation (the robust filter's first, so that a
# message that fits both is read as the fuller).
Fused = RobustFusedOrientation | FusedOrientation | FusedNote


class LiveBatchHead(Message):
    """A /ws/live batch without its sample rows, which the stream appends as JSON text (each
    sample's row is encoded once, for every client)."""

    q: tuple[float, float] | None = Field(description="the newest measured joint angles (deg)")
    skipped: int = Field(description="samples left out to keep to the client's rate, or lost")
    published: tuple[float, float] = Field(
        description="wall-clock publication time of the oldest and newest sample (s)"
    )
    temp_c: Omitted[float] = Field(
        default=None, description="the newest sample's die temperature (°C)"
    )
    fused: Omitted[Fused] = None
    calibration: Omitted[str] = Field(default=None, description="the active calibration's id")
    calibrated: Omitted[list[Readings]] = Field(
        default=None,
        description="the samples calibrated, row by row: [ax, …, mz] (g, deg/s, µT)",
    )


class LiveBatch(LiveBatchHead):
    """A batch on /ws/live: the samples new since the last, decimated to the client's rate."""

    samples: list[SampleRow] = Field(
        description="rows [t, ax, ay, az, gx, gy, gz, mx, my, mz] (t: sensor s; g, deg/s, µT)"
    )


class DocumentMessage(Message):
    """A message on /ws/documents: a run's document (data/documents.py's, without its sample
    rows: `summary`) or a job's (a training's progress, a job's end), each with its kind's own
    fields beside these."""

    model_config = ConfigDict(extra="allow")

    kind: str
    run_id: str | None = Field(description="the run's id (null: a job that has no run)")
    job_id: Omitted[str] = Field(default=None, description="a job's documents only")


MESSAGES: tuple[type[Message], ...] = (LiveBatch, DocumentMessage)
