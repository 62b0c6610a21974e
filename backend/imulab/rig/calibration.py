"""A rig's own calibration: its geometry and magnets as a full fit found them, with σ.

The IMU's calibration holds the IMU's parameters only; this is the rig's, stored with the
rig (the database keeps its history) and the prior of the rig's next fit. A fit's report
carries a copy, for provenance.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from imulab.rig.config import RigGeometry


class RigCalibration(BaseModel):
    """A rig's calibration: `geometry` its parameters, `std` their 1σ (same shapes), the
    names the sweep determined and those left at their prior, and the words for a person."""

    model_config = ConfigDict(extra="allow")

    format: str = "imulab-rig-calibration"
    version: int = 1
    rig: str | None = None
    geometry: RigGeometry
    std: RigGeometry
    determined: list[str] = Field(default_factory=list)
    undetermined: list[str] = Field(default_factory=list)
    words: list[str] = Field(default_factory=list)
    holding_field_measured: bool = False
    drift: list[str] = Field(default_factory=list)  # what moved since the rig's last one
