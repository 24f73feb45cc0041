"""Exact discrete-time stepping of the rig's linear models at the sample rate.

Inputs are held over each sample (zero-order hold), so the discretisation by matrix exponential
is exact for the model as sampled. Blocks of samples are stepped in modal coordinates: each
mode is a first-order complex recursion run by ``scipy.signal.lfilter`` over the whole block,
so the cost per sample is a few vectorised operations rather than a Python loop. A nonlinear
lever torque (Coulomb friction) needs the state at every sample and falls back to a loop.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from numpy.typing import NDArray
from scipy import linalg, signal

from sim_hw.model.linear import INPUTS, OUTPUTS, ContinuousModel

__all__ = ["DiscretePlant", "zoh"]

#: ``external(theta_rate_rad_s) -> torque_nm`` evaluated at every sample (e.g. friction).
ExternalTorque = Callable[[float], float]

_EXTERNAL = INPUTS.index("external_nm")
_THETA_RATE = OUTPUTS.index("theta_rate_rad_s")


def zoh(a: NDArray, b: NDArray, dt_s: float) -> tuple[NDArray, NDArray]:
    """Zero-order-hold discretisation ``(A_d, B_d)`` by the matrix exponential."""
    n, m = b.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n], block[:n, n:] = a, b
    e = linalg.expm(block * dt_s)
    return e[:n, :n], e[:n, n:]


class DiscretePlant:
    """A :class:`ContinuousModel` stepped at ``fs_hz`` with its state carried between calls."""

    def __init__(self, model: ContinuousModel, fs_hz: float, x0: NDArray | None = None) -> None:
        self.model = model
        self.fs_hz = float(fs_hz)
        self.ad, self.bd = zoh(model.a, model.b, 1.0 / fs_hz)
        self.x = np.zeros(len(model.states)) if x0 is None else np.asarray(x0, float).copy()
        # eigenvectors of the balanced matrix: the states' scales differ by many decades
        # (the reflex's Padé realisation), which diagonal scaling by powers of 2 undoes exactly
        balanced, scale = linalg.matrix_balance(self.ad, permute=False)
        lam, vec_b = np.linalg.eig(balanced)
        self._modal = np.linalg.cond(vec_b) < 1e8
        if self._modal:
            self._lam = lam
            self._vec = scale @ vec_b
            self._vinv = np.linalg.solve(vec_b, np.diag(1.0 / np.diag(scale)))
            self._vinv_b = self._vinv @ self.bd

    def reconfigured(self, model: ContinuousModel) -> DiscretePlant:
        """A plant for ``model`` whose states start where this one's same-named states are.

        States the new model does not have are dropped (the lock pin stops the lever); new
        states start at rest (a hand just placed on the grip).
        """
        old = dict(zip(self.model.states, self.x))
        x0 = np.array([old.get(s, 0.0) for s in model.states])
        return DiscretePlant(model, self.fs_hz, x0)

    def step(
        self, u: NDArray[np.float64], external: ExternalTorque | None = None
    ) -> NDArray[np.float64]:
        """Advance by ``u.shape[1]`` samples; return outputs (outputs × samples).

        ``y[:, k] = C x[k] + D u[:, k]`` is the measurement at the sample instant, before the
        held input ``u[:, k]`` moves the state on to ``x[k+1]``.
        """
        u = np.asarray(u, dtype=float)
        n_samples = u.shape[1]
        if external is not None:
            return self._step_loop(u.copy(), external)
        if not self._modal:
            return self._step_loop(u, None)
        g = self._vinv_b @ u
        q0 = self._vinv @ self.x
        q = np.empty((q0.size, n_samples + 1), dtype=complex)
        q[:, 0] = q0
        for i, lam in enumerate(self._lam):
            q[i, 1:] = signal.lfilter([1.0], [1.0, -lam], g[i], zi=[lam * q0[i]])[0]
        x = (self._vec @ q).real
        self.x = x[:, -1].copy()
        return self.model.c @ x[:, :-1] + self.model.d @ u

    def _step_loop(self, u: NDArray, external: ExternalTorque | None) -> NDArray:
        c, d = self.model.c, self.model.d
        y = np.empty((c.shape[0], u.shape[1]))
        x = self.x
        for k in range(u.shape[1]):
            if external is not None:
                rate = float(c[_THETA_RATE] @ x)
                u[_EXTERNAL, k] += external(rate)
            y[:, k] = c @ x + d @ u[:, k]
            x = self.ad @ x + self.bd @ u[:, k]
        self.x = x
        return y
