"""What the rig session answers to the operator's direct requests (health, jog, torque, the
installed mount): typed here, where they are made; the server's responses are these."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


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
