"""Rig calibration: raw counts to engineering units (rig-icd.md §4).

Defaults are the ICD's default calibration, which the simulated rig uses and any rig without
its own calibration file falls back to. The service keeps the calibration in its
configuration; no driver hard-codes a scale.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, field_validator

from icd.defaults import DRIVE_V_PER_COUNT, R_CRANK_M, THETA0_DEG

__all__ = ["DEFAULT_GRIP_MATRIX", "Calibration"]

#: Default grip load-cell matrix C: rows Fx, Fy, Fz (N/count), Mx, My, Mz (N m/count).
DEFAULT_GRIP_MATRIX: tuple[tuple[float, ...], ...] = (
    (0.0200, 0.0003, -0.0002, 0.0, 0.0, 0.0),
    (-0.0004, 0.0200, 0.0003, 0.0, 0.0, 0.0),
    (0.0002, -0.0001, 0.0400, 0.0, 0.0, 0.0),
    (0.0, 0.0, 0.0, 0.0020, 0.00004, 0.0),
    (0.0, 0.0, 0.0, -0.00003, 0.0020, 0.00002),
    (0.0, 0.0, 0.0, 0.0, 0.00001, 0.0020),
)


class Calibration(BaseModel):
    """Scales of every raw channel and the rig geometry that turns them into torques."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    angle_rad_per_count: float = Field(2e-5, gt=0)
    force_n_per_count: float = Field(0.02, gt=0)
    accel_m_s2_per_count: float = Field(0.001, gt=0)
    drive_v_per_count: float = Field(DRIVE_V_PER_COUNT, gt=0)
    current_a_per_count: float = Field(0.001, gt=0)
    imu_accel_m_s2_per_count: float = Field(0.001, gt=0, description="seat IMU specific force")
    imu_rate_rad_s_per_count: float = Field(0.0001, gt=0, description="seat IMU angular rate")
    grip_matrix: tuple[tuple[float, ...], ...] = DEFAULT_GRIP_MATRIX
    grip_distance_m: float = Field(0.450, gt=0, description="load-cell centre from the pivot")
    r_crank_m: float = Field(R_CRANK_M, gt=0)
    theta0_deg: float = Field(THETA0_DEG, gt=-90, lt=90, description="lever reference angle")

    @field_validator("grip_matrix")
    @classmethod
    def _six_by_six(cls, m: tuple[tuple[float, ...], ...]) -> tuple[tuple[float, ...], ...]:
        arr = np.asarray(m, dtype=float)
        if arr.shape != (6, 6):
            raise ValueError(f"grip_matrix must be 6×6, got shape {arr.shape}")
        if not np.all(np.isfinite(arr)) or abs(np.linalg.det(arr)) < 1e-30:
            raise ValueError("grip_matrix must be finite and invertible")
        return m

    @property
    def theta0_rad(self) -> float:
        return math.radians(self.theta0_deg)

    @property
    def grip_c(self) -> NDArray[np.float64]:
        return np.asarray(self.grip_matrix, dtype=float)

    def grip_torque_nm(self, wrench: NDArray[np.float64]) -> NDArray[np.float64]:
        """Torque about the pivot ``My + d·Fx`` from wrenches (6 × samples)."""
        return wrench[4] + self.grip_distance_m * wrench[0]
