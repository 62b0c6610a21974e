"""What a rig back-end says about itself (`RigBackend.describe`): shown by the server and
stored in each run's start document."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

BackendKind = Literal["sim", "emulated", "real"]


class BackendPorts(BaseModel):
    """The serial ports a back-end's drivers opened (a real rig's, or an emulated rig's
    pseudo-terminals)."""

    model_config = ConfigDict(json_schema_serialization_defaults_required=True)

    servos: str = Field(description="the servo bus's port (dynamixel-sdk)")
    imu: str = Field(description="the IMU stream's port (pyserial)")


class BackendDescription(BaseModel):
    """A connected back-end: what it is, which rig config it runs, its IMU's name, its clock.

    Every field is in the answer (a default is a value, not an absence), which the schema
    says, so the generated TypeScript types need no `?` where there is none."""

    model_config = ConfigDict(json_schema_serialization_defaults_required=True)

    kind: BackendKind
    rig: str = Field(description="the rig config's name")
    seed: int | None = Field(None, description="the simulated part's seed (None: real)")
    device_id: str | None = Field(
        None, description="the IMU's name: a simulated part's, or the real IMU's serial port"
    )
    clock_speed: float | None = Field(
        None, description="device seconds per wall-clock second (None: as fast as it computes)"
    )
    sample_rate_hz: float = Field(description="the IMU's sample rate, Hz")
    ports: BackendPorts | None = Field(None, description="the ports opened (None: in-process)")

    def as_json(self) -> dict[str, Any]:
        """JSON-ready, as a run's start document stores it (an in-process rig's has no
        `ports`, as before the description was typed)."""
        return self.model_dump(mode="json", exclude_unset=True)
