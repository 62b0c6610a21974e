"""The full fit's information at a nominal part, for the planner: what `fit_acc_mag` would
report (its covariance, the data's information) for a nominal part's noise-free readings,
without solving.

Such readings are fitted exactly at the nominal parameters (the priors' means in the
planner's field), where the robust loss's slope is 1 and χ² is 0: the fit's covariance there
is (JᵀJ + priors' and gauge's information)⁻¹ with J the whitened data rows' Jacobian at that
point, and this module computes it from the Jacobian alone.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from imulab.calibration.acc_mag_model import (
    AccMagProblem,
    ParameterLayout,
    acc_mag_problem,
    data_jacobian,
    nominal_parameters,
    prior_information,
    unpack,
    whitening,
)
from imulab.calibration.poses import PoseStats
from imulab.calibration.rig_model import RigModel
from imulab.calibration.thermal import ThermalDesign
from imulab.rig.config import RigConfig

Arr = NDArray[np.float64]


@dataclass(frozen=True)
class NominalInformation:
    """The fit's information at a nominal part, pose by pose."""

    problem: AccMagProblem
    params: Arr  # the nominal parameters (the layout's)
    data_jacobian: Arr  # (6 per pose, params) the whitened data rows' Jacobian
    prior_information: Arr  # the priors' and the gauge's information (params × params)

    @property
    def layout(self) -> ParameterLayout:
        return self.problem.layout

    @property
    def rig(self) -> RigModel:
        return self.problem.model

    @property
    def names(self) -> list[str]:
        return self.layout.names(self.rig.mount_ids) + self.rig.layout.names()

    @property
    def prior_sigma(self) -> Arr:
        return self.problem.prior_sigma

    @property
    def pose_jacobians(self) -> Arr:
        """(k, 6, params) each pose's rows of `data_jacobian`."""
        return self.data_jacobian.reshape(self.problem.n_poses, 6, self.problem.size)

    @cached_property
    def fisher_data(self) -> Arr:
        """The data's information alone, JᵀJ."""
        return self.data_jacobian.T @ self.data_jacobian

    @cached_property
    def cov(self) -> Arr:
        """The parameters' covariance: the Cramér–Rao bound with the priors."""
        return np.asarray(np.linalg.pinv(self.fisher_data + self.prior_information))

    def std(self) -> Arr:
        return np.sqrt(np.clip(np.diag(self.cov), 0.0, None))

    @property
    def R_base_imu(self) -> Arr:
        """(k, 3, 3) each pose's IMU orientation in the base frame."""
        R_base_tool, _, _ = self.rig.frames(self.params[self.problem.rig_block])
        R_tool_imu = unpack(self.problem, self.params).R_tool_imu
        return R_base_tool @ R_tool_imu[self.rig.mount_index]


def nominal_information(
    stats: PoseStats, rig: RigConfig, field_base_uT: Arr, thermal: ThermalDesign | None = None
) -> NominalInformation:
    """The information of `stats` (a nominal part's readings at a plan's poses, in the field
    `field_base_uT`, with the stats' own noise) at the nominal parameters."""
    problem = acc_mag_problem(stats, rig, stats.acc_noise_g, stats.mag_noise_uT, thermal=thermal)
    p = nominal_parameters(problem, field_base_uT)
    J = data_jacobian(problem, p, whitening(problem, p))
    return NominalInformation(problem, p, J, prior_information(problem, p))
