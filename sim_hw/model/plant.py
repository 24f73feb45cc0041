"""Exact discrete-time stepping of the rig's linear models at the sample rate.

Inputs are interpolated linearly between samples (first-order hold), and the discretisation by
matrix exponential is exact for such inputs. Linear interpolation matters here: with a
zero-order hold, outputs with a direct feed-through (stinger force from the drive, seat
acceleration from the platform command) would lead the state outputs by half a sample, a
phase error of 2.6° at 7.5 Hz between an FRF's input and output; with a first-order hold
every output sees the same, zero-delay reconstruction of the input. Blocks of samples are stepped in modal coordinates: each
mode is a first-order complex recursion, solved for a chunk of up to 64 samples and every mode
at once by one batched product with the lower-triangular matrix of powers of its eigenvalue,
so the cost per sample is a few vectorised operations rather than a Python loop. A nonlinear
lever torque (Coulomb friction) needs the state at every sample and falls back to a loop.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from numpy.typing import NDArray
from scipy import linalg

from sim_hw.model.linear import INPUTS, OUTPUTS, ContinuousModel

__all__ = ["DiscretePlant", "foh"]

#: ``external(theta_rate_rad_s) -> torque_nm`` evaluated at every sample (e.g. friction).
ExternalTorque = Callable[[float], float]

_EXTERNAL = INPUTS.index("external_nm")
_CHUNK = 64  # samples per batched modal product (power matrices: modes × 64 × 64)
_THETA_RATE = OUTPUTS.index("theta_rate_rad_s")


def foh(a: NDArray, b: NDArray, dt_s: float) -> tuple[NDArray, NDArray, NDArray]:
    """First-order-hold discretisation: ``x[k+1] = Φ x[k] + Γ0 u[k] + Γ1 u[k+1]``.

    The input ramps linearly from ``u[k]`` to ``u[k+1]`` over the step; the matrix exponential
    of the system augmented with the input and its slope gives ``(Φ, Γ0, Γ1)`` exactly.
    """
    n, m = b.shape
    big = np.zeros((n + 2 * m, n + 2 * m))
    big[:n, :n], big[:n, n : n + m] = a, b
    big[n : n + m, n + m :] = np.eye(m)
    e = linalg.expm(big * dt_s)
    phi, g1, g2 = e[:n, :n], e[:n, n : n + m], e[:n, n + m :] / dt_s
    return phi, g1 - g2, g2


class DiscretePlant:
    """A :class:`ContinuousModel` stepped at ``fs_hz`` with its state carried between calls."""

    def __init__(self, model: ContinuousModel, fs_hz: float, x0: NDArray | None = None) -> None:
        self.model = model
        self.fs_hz = float(fs_hz)
        self.ad, self.b0, self.b1 = foh(model.a, model.b, 1.0 / fs_hz)
        self.x = np.zeros(len(model.states)) if x0 is None else np.asarray(x0, float).copy()
        self.u_prev: NDArray | None = None  # the input at the sample of ``x``; None: at rest
        # eigenvectors of the balanced matrix: the states' scales differ by many decades
        # (the reflex's Padé realisation), which diagonal scaling by powers of 2 undoes exactly
        balanced, scale = linalg.matrix_balance(self.ad, permute=False)
        lam, vec_b = np.linalg.eig(balanced)
        self._modal = np.linalg.cond(vec_b) < 1e8
        if self._modal:
            self._lam = lam
            self._vec = scale @ vec_b
            self._vinv = np.linalg.solve(vec_b, np.diag(1.0 / np.diag(scale)))
            self._vinv_b0 = self._vinv @ self.b0
            self._vinv_b1 = self._vinv @ self.b1
            self._power_cache: dict[int, tuple[NDArray, NDArray]] = {}

    def _powers(self, n: int) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
        """For a chunk of ``n`` samples: ``λ^(k−j)`` (k ≥ j, else 0) and ``λ^(k+1)``, per mode.

        Mode ``i`` obeys ``q[k] = λ q[k−1] + g[k]``, so over a chunk
        ``q[k] = Σ_{j≤k} λ^(k−j) g[j] + λ^(k+1) q[−1]``: one batched matrix product.
        """
        cached = self._power_cache.get(n)
        if cached is None:
            k = np.arange(n)
            lag = k[:, None] - k[None, :]
            lower = np.where(lag >= 0, self._lam[:, None, None] ** np.maximum(lag, 0), 0.0)
            cached = (lower, self._lam[:, None] ** (k + 1))
            self._power_cache[n] = cached
        return cached

    def reconfigured(self, model: ContinuousModel) -> DiscretePlant:
        """A plant for ``model`` whose states start where this one's same-named states are.

        States the new model does not have are dropped (the lock pin stops the lever); new
        states start at rest (a hand just placed on the grip).
        """
        old = dict(zip(self.model.states, self.x))
        x0 = np.array([old.get(s, 0.0) for s in model.states])
        plant = DiscretePlant(model, self.fs_hz, x0)
        plant.u_prev = None if self.u_prev is None else self.u_prev.copy()
        return plant

    def step(
        self, u: NDArray[np.float64], external: ExternalTorque | None = None
    ) -> NDArray[np.float64]:
        """Advance by ``u.shape[1]`` samples; return outputs (outputs × samples).

        ``self.x`` is the state at the last sample stepped, reached with the input ``u_prev``;
        each new sample ``k`` moves it on with ``u[k−1]`` and ``u[k]``, then
        ``y[:, k] = C x[k] + D u[:, k]`` is the measurement at that sample instant.
        """
        u = np.asarray(u, dtype=float)
        n_samples = u.shape[1]
        if n_samples == 0:
            return np.zeros((len(OUTPUTS), 0))
        if self.u_prev is None:  # a plant at rest has held its first input forever
            self.u_prev = u[:, 0].copy()
        if external is not None or not self._modal:
            return self._step_loop(u.copy(), external)
        u_before = np.concatenate([self.u_prev[:, None], u[:, :-1]], axis=1)
        g = self._vinv_b0 @ u_before + self._vinv_b1 @ u
        q_last = self._vinv @ self.x
        q = np.empty((q_last.size, n_samples), dtype=complex)
        for s in range(0, n_samples, _CHUNK):
            n = min(_CHUNK, n_samples - s)
            lower, lam_pow = self._powers(n)
            q[:, s : s + n] = (lower @ g[:, s : s + n, None])[..., 0] + lam_pow * q_last[:, None]
            q_last = q[:, s + n - 1]
        x = (self._vec @ q).real
        self.x = x[:, -1].copy()
        self.u_prev = u[:, -1].copy()
        return self.model.c @ x + self.model.d @ u

    def _step_loop(self, u: NDArray, external: ExternalTorque | None) -> NDArray:
        c, d = self.model.c, self.model.d
        y = np.empty((c.shape[0], u.shape[1]))
        x, u_prev = self.x, self.u_prev
        for k in range(u.shape[1]):
            if external is not None:  # explicit: the torque of the previous sample's rate
                u[_EXTERNAL, k] += external(float(c[_THETA_RATE] @ x))
            x = self.ad @ x + self.b0 @ u_prev + self.b1 @ u[:, k]
            y[:, k] = c @ x + d @ u[:, k]
            u_prev = u[:, k]
        self.x, self.u_prev = x, u_prev.copy()
        return y
