"""Linear model of the collective lever about its reference position (science.md §3).

With ``θ`` the lever rotation from the reference angle ``θ0`` (above horizontal), ``a`` the
vertical seat acceleration and ``T`` the torque applied to the lever in the +θ sense::

    J θ'' + c θ' + (k_ℓ − S g sin θ0) θ = −S cos θ0 · a + T

``J`` is the inertia about the pivot (``J_cg + m x_cg²``), ``S = m x_cg`` the static moment and
``k_ℓ`` the rotational stiffness of the balancing spring (``k r²`` unless configured). The
gravity term is ``S g sin θ0``: linearising ``−S (g + a) cos(θ0 + θ)`` gives it, and it is the
form consistent with the forcing term ``−S cos θ0 · a``. The paper prints ``(k_ℓ − S g)``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field, model_validator

__all__ = ["STANDARD_GRAVITY_M_S2", "LeverParams"]

STANDARD_GRAVITY_M_S2 = 9.80665
#: half the paper's lever travel (0–44° about θ0 = 22°): the travel of a lever that names none
_HALF_TRAVEL_DEG = 22.0


class LeverParams(BaseModel):
    """Collective-lever mock-up parameters; defaults are the paper's Table 1."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field("paper-table-1", min_length=1, max_length=80,
                      pattern=r"^[A-Za-z0-9_.+-]+$", description="what the lab calls it")
    length_m: float = Field(0.500, gt=0, description="lever length, pivot to grip end")
    mass_kg: float = Field(3.776, gt=0)
    x_cg_m: float = Field(0.320, gt=0, description="centre of gravity from the pivot")
    j_cg_kgm2: float = Field(0.092, ge=0, description="inertia about the centre of gravity")
    # the lever's own reference angle; the host's calibration (icd.defaults.THETA0_DEG) starts
    # from the same paper value, deliberately a second instance: the two leaves never import
    # each other, and a calibration may be wrong about a lever
    theta0_deg: float = Field(22.0, gt=-90, lt=90, description="reference angle above horizontal")
    spring_k_n_per_m: float = Field(1500.0, ge=0, description="balancing spring stiffness")
    spring_r_m: float = Field(0.065, ge=0, description="spring lever arm at the pivot")
    damping_nms_per_rad: float = Field(0.1, ge=0, description="viscous damping c at the pivot")
    k_lever_nm_per_rad: float | None = Field(
        None, ge=0, description="rotational spring stiffness k_ℓ; None means k·r²"
    )
    g_m_s2: float = Field(STANDARD_GRAVITY_M_S2, gt=0)
    travel_deg: tuple[float, float] | None = Field(
        None, description="the lever's travel above horizontal, bottom stop to top stop; the "
        "pilot's display scales the collective on it. None: θ0 ± 22° (the paper's lever, "
        "θ0 = 22° in the middle of 0–44°)")

    @model_validator(mode="after")
    def _statically_stable(self) -> LeverParams:
        lo, hi = self.travel_range_deg
        if not -90.0 <= lo < self.theta0_deg < hi <= 90.0:
            raise ValueError(f"travel_deg {lo:g}–{hi:g}° must hold the reference angle "
                             f"θ0 = {self.theta0_deg:g}° strictly inside, within ±90°")
        if self.k_net_nm_per_rad <= 0:
            raise ValueError(
                f"net stiffness k_ℓ − S g sin θ0 = {self.k_net_nm_per_rad:.4g} N m/rad is not "
                "positive: the lever would fall over at the reference angle"
            )
        return self

    @property
    def theta0_rad(self) -> float:
        return math.radians(self.theta0_deg)

    @property
    def travel_range_deg(self) -> tuple[float, float]:
        """The travel, bottom stop to top stop, above horizontal (``travel_deg``, or θ0 ± 22°
        where it is not given)."""
        if self.travel_deg is not None:
            return self.travel_deg
        return (self.theta0_deg - _HALF_TRAVEL_DEG, self.theta0_deg + _HALF_TRAVEL_DEG)

    def travel_fraction(self, angle_deg: ArrayLike) -> NDArray[np.float64]:
        """Where ``angle_deg`` (above horizontal) lies on the travel: 0 at the bottom stop,
        1 at the top stop (outside [0, 1] past a stop)."""
        lo, hi = self.travel_range_deg
        return (np.asarray(angle_deg, dtype=float) - lo) / (hi - lo)

    @property
    def grip_arm_m(self) -> float:
        """Horizontal arm of the hand on the grip about the pivot, ``L_e = length·cos θ0``."""
        return self.length_m * math.cos(self.theta0_rad)

    @property
    def j_pivot_kgm2(self) -> float:
        """Inertia about the pivot, ``J_cg + m x_cg²`` (kg m²)."""
        return self.j_cg_kgm2 + self.mass_kg * self.x_cg_m**2

    @property
    def s_kgm(self) -> float:
        """Static moment about the pivot, ``S = m x_cg`` (kg m)."""
        return self.mass_kg * self.x_cg_m

    @property
    def k_spring_nm_per_rad(self) -> float:
        """Rotational stiffness of the balancing spring, ``k_ℓ`` (N m/rad)."""
        if self.k_lever_nm_per_rad is not None:
            return self.k_lever_nm_per_rad
        return self.spring_k_n_per_m * self.spring_r_m**2

    @property
    def k_gravity_nm_per_rad(self) -> float:
        """Destabilising gravity stiffness ``S g sin θ0`` (N m/rad)."""
        return self.s_kgm * self.g_m_s2 * math.sin(self.theta0_rad)

    @property
    def k_net_nm_per_rad(self) -> float:
        """Net stiffness ``K = k_ℓ − S g sin θ0`` (N m/rad)."""
        return self.k_spring_nm_per_rad - self.k_gravity_nm_per_rad

    @property
    def natural_freq_hz(self) -> float:
        """Undamped natural frequency of the free lever, ``sqrt(K/J)/2π`` (Hz)."""
        return math.sqrt(self.k_net_nm_per_rad / self.j_pivot_kgm2) / (2.0 * math.pi)

    @property
    def damping_ratio(self) -> float:
        """``ζ = c / (2 sqrt(K J))``."""
        return self.damping_nms_per_rad / (
            2.0 * math.sqrt(self.k_net_nm_per_rad * self.j_pivot_kgm2)
        )

    @property
    def h_cdft(self) -> float:
        """Torque on the lever per unit seat acceleration, pilot off: ``−S cos θ0`` (N m per m/s²)."""
        return -self.s_kgm * math.cos(self.theta0_rad)

    def h_cd(self, freq_hz: ArrayLike) -> NDArray[np.complex128]:
        """Free-lever FRF ``θ/T = 1/(J s² + c s + K)`` at ``s = j2πf`` (rad/(N m))."""
        s = 2j * np.pi * np.asarray(freq_hz, dtype=float)
        return 1.0 / (
            self.j_pivot_kgm2 * s**2 + self.damping_nms_per_rad * s + self.k_net_nm_per_rad
        )

    def h_bdft_free(self, freq_hz: ArrayLike) -> NDArray[np.complex128]:
        """Lever angle per unit seat acceleration with nobody holding it: ``H_CD · H_CDFT``."""
        return self.h_cd(freq_hz) * self.h_cdft
