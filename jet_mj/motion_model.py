"""The OIs' motion model, shared by the simulated OIs and the estimators.

The model
---------
Each OI follows the 2-D near-constant-velocity model, state
``x = (px, py, vx, vy)`` (m, m/s), driven by continuous white-noise
acceleration of spectral intensity ``q`` (m^2/s^3) on each axis and sampled at
the planner period ``dt`` (s)::

    x_{k+1} = F x_k + w_k,   w_k ~ N(0, Q)

    F = [[I, dt I],          Q = q [[dt^3/3 I, dt^2/2 I],
         [0,    I]]                 [dt^2/2 I,     dt I]]

with ``I`` the 2x2 identity. ``Q`` is the exact discretisation, not the
piecewise-constant approximation. :class:`ConstantVelocityModel` holds it; the
tracked-OI Kalman filter uses the very same object, so the estimator and the
simulated OIs share one definition of ``F`` and ``Q``.

:mod:`jet_mj.targets` drives the simulated OIs with it;
:mod:`jet_mj.belief.tracked` and :mod:`jet_mj.planning` predict with it.
Numpy only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from jet_mj.scenario import Scenario


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True, kw_only=True)
class ConstantVelocityModel:
    """The 2-D near-constant-velocity (white-noise acceleration) model.

    Attributes
    ----------
    q : spectral intensity of the white-noise acceleration per axis, m^2/s^3.
    dt_s : sampling period, s.

    The state is ``(px, py, vx, vy)``; ``F`` and ``Q`` are read-only 4x4 arrays.
    """

    q: float
    dt_s: float

    def __post_init__(self) -> None:
        if not (isinstance(self.q, int | float) and math.isfinite(self.q) and self.q >= 0):
            raise ValueError(f"q = {self.q!r}: must be a non-negative finite number")
        if not (isinstance(self.dt_s, int | float) and math.isfinite(self.dt_s)
                and self.dt_s > 0):
            raise ValueError(f"dt_s = {self.dt_s!r}: must be a positive finite number")

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> ConstantVelocityModel:
        """``q = targets.accel_noise_q`` and ``dt_s = planner.dt_s``."""
        return cls(q=float(scenario.targets.accel_noise_q), dt_s=float(scenario.planner.dt_s))

    @cached_property
    def F(self) -> np.ndarray:
        """State transition over one ``dt_s``, (4, 4) (the paper's symbol, hence upper case)."""
        eye = np.eye(2)
        return _readonly(np.block([[eye, self.dt_s * eye], [np.zeros((2, 2)), eye]]))

    @cached_property
    def Q(self) -> np.ndarray:
        """Exact discretised process-noise covariance over one ``dt_s``, (4, 4).

        Units: m^2 (position block), m^2/s (cross terms), m^2/s^2 (velocity block).
        """
        dt, eye = self.dt_s, np.eye(2)
        return _readonly(self.q * np.block([[dt**3 / 3 * eye, dt**2 / 2 * eye],
                                            [dt**2 / 2 * eye, dt * eye]]))

    @cached_property
    def _chol_axis(self) -> np.ndarray:
        """Lower Cholesky factor of one axis' (position, velocity) noise block, (2, 2)."""
        dt, s = self.dt_s, math.sqrt(self.q)
        # Closed form of chol(q [[dt^3/3, dt^2/2], [dt^2/2, dt]]), valid also for q = 0.
        return _readonly(s * np.array([[math.sqrt(dt**3 / 3), 0.0],
                                       [math.sqrt(3 * dt) / 2, math.sqrt(dt) / 2]]))

    def sample_noise(self, rng: np.random.Generator, size: int | None = None) -> np.ndarray:
        """Draw process noise ``w ~ N(0, Q)``.

        Parameters
        ----------
        rng : the random source.
        size : number of draws; ``None`` for one.

        Returns
        -------
        (4,) or (size, 4) array ordered (px, py, vx, vy).
        """
        n = 1 if size is None else int(size)
        z = rng.standard_normal((n, 2, 2))  # (draw, axis, [pos, vel] standard normals)
        pv = z @ self._chol_axis.T  # (draw, axis, [pos, vel])
        w = np.concatenate([pv[:, :, 0], pv[:, :, 1]], axis=1)
        return w[0] if size is None else w

    def propagate(self, states: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """One model step ``F x (+ w)`` for states (..., 4); noise only when ``rng`` is given."""
        states = np.asarray(states, dtype=float)
        out = states @ self.F.T
        if rng is not None:
            flat = out.reshape(-1, 4)
            out = (flat + self.sample_noise(rng, flat.shape[0])).reshape(out.shape)
        return out


__all__ = ["ConstantVelocityModel"]
