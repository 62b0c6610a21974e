"""What the rig session answers to the operator's direct requests (health, jog, torque, the
installed mount) and what it says about the connected rig: typed here, where they are made;
the server's responses are these."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from imulab.devices.description import BackendDescription


class Answer(BaseModel):
    """Every field is in it (a default is a value, not an absence), which the schema says,
    so the generated TypeScript types need no `?` where there is none."""

    model_config = ConfigDict(json_schema_serialization_defaults_required=True)


class JointHealth(Answer):
    model_config = ConfigDict(extra="allow", json_schema_serialization_defaults_required=True)

    joint: str
    servo_id: int
    temperature_c: float
    voltage_v: float
    load: float
    q_deg: float
    retries: int = Field(description="status packets asked for again since the rig connected")


class ServoHealth(Answer):
    joints: list[JointHealth]
    imu_corrupt_lines: int = Field(description="IMU lines skipped as corrupt since connecting")
    imu_dropped_lines: int = Field(description="IMU lines that never arrived since connecting")


class JogGoal(Answer):
    goal_deg: list[float]


class Torque(Answer):
    torque: bool


class InstalledMount(Answer):
    mount: int
    name: str


class RigDescription(BackendDescription):
    """The connected rig: its back-end's description, and the session's state of it."""

    error: str | None = Field(None, description="the device thread's last error (None: fine)")
    busy: bool = Field(False, description="a sweep waits or runs (jogs and reads are refused)")
    mounts: list[str] = Field(default_factory=list, description="the rig config's mounts' names")
    installed_mount: int = Field(0, description="the mount the IMU sits on now")
    rig_key: str = Field("", description="the physical rig (name / back-end): its own state")
