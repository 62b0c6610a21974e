"""A simulated run's ground truth: what a fit of it should recover (the simulated part's exact
calibration, its true mounts, the Earth field, the rig as built). The simulated and emulated
back-ends make it; it is stored beside each of their runs and served as the run's truth."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, Field

from imulab.calibration.contract import Calibration, Mat3, Vec3
from imulab.rig.config import RigGeometry


class GroundTruth(BaseModel):
    """The simulator's true parameters of one part and one sweep of it. Served without its
    empty fields, as it is stored (`as_json`)."""

    calibration: Calibration = Field(
        description="the part's exact calibration (contract 2; method 'simulator ground "
        "truth', with its per-sample noise 1σ)"
    )
    R_tool_imu: list[Mat3] = Field(
        description="per mount, the IMU box's true rotation to the tool frame from the IMU's"
    )
    field_world_uT: Vec3 = Field(description="the Earth field in the world frame, µT")
    rig: RigGeometry = Field(
        default_factory=RigGeometry,
        description="the rig as built (its errors from the nominal chain; a run stored before "
        "the simulator built its rig wrong has the perfect one)",
    )
    seed: int = Field(description="the seed that drew the part (error model, mount errors)")
    run_seed: int | None = Field(
        None, description="the seed of the sweep's noise and servo scatter (None: `seed`'s)"
    )

    def as_json(self) -> dict[str, Any]:
        """JSON-ready, without the calibration's empty optional fields (as it is stored)."""
        return self.model_dump(mode="json", exclude_none=True)
