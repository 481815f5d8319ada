"""Motion of the Objects of Interest (OIs): the paper's LTI model and the driver.

The model
---------
Each OI follows the 2-D near-constant-velocity model of
:mod:`jet_mj.motion_model` (:class:`ConstantVelocityModel`, re-exported here);
the tracked-OI Kalman filter uses the very same object, so the estimator and
the simulated OIs share one definition of ``F`` and ``Q``.

How the physics realises it
---------------------------
The truth is the physics, not the model: every ``dt`` the :class:`TargetDriver`
reads each OI's position and velocity back from the :class:`jet_mj.world.World`,
draws the next velocity ``v_{k+1} = v_k + w_v`` with ``w_v ~ N(0, q dt I)``
(the velocity block of ``Q``; the position block is what the physics
integrates), caps the speed at ``max_speed_m_s`` and commands it to the OI's
velocity actuators, which reach it within about 20 ms. Walls, obstacles and
robots stop or push the OI bodies physically.

Walls and obstacles
-------------------
The model itself has no walls. To keep OIs from pressing against a wall until
noise happens to turn them, the driver reflects them specularly: when an OI is
within one step's travel (plus ``contact_tolerance_m``) of a wall or an
obstacle and its velocity points into it, the normal component of the velocity
is reversed, the tangential one kept. A wall-pinned OI whose noise pushes it
back into the wall is therefore turned away.

The estimators treat this differently, on purpose:

* the tracked-OI Kalman filter uses the free-space model above; a bounce is
  an unmodelled acceleration that its process noise ``Q`` (and the next
  measurement) must absorb;
* the untracked-OI belief models the walls as reflecting, exactly as this
  driver behaves (method of images, see ``docs/design.md``), and never loses mass
  through them. Obstacles are small and only have their interior mass removed.

With ``deterministic=True`` the driver keeps each OI's commanded velocity
constant (no noise, no drift from contact), still reflecting it at walls and
obstacles, so a constant-velocity OI bounces around the arena at its initial
speed; the estimator still assumes ``accel_noise_q``.

Everything here is numpy; no MuJoCo import. Randomness only comes from the
:class:`numpy.random.Generator` passed in.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol

import numpy as np

from jet_mj.motion_model import ConstantVelocityModel
from jet_mj.scenario import ArenaConfig, Obstacle, Scenario


class _TargetWorld(Protocol):
    """What the driver needs from :class:`jet_mj.world.World`."""

    def target_positions(self) -> np.ndarray: ...

    def target_velocities(self) -> np.ndarray: ...

    def set_target_velocity_commands(self, velocities_m_s: np.ndarray) -> None: ...


def cap_speed(velocities: np.ndarray, max_speed_m_s: float) -> np.ndarray:
    """Scale rows of ``velocities`` (k, 2) whose norm exceeds ``max_speed_m_s`` down to it."""
    speed = np.linalg.norm(velocities, axis=-1, keepdims=True)
    scale = np.minimum(1.0, max_speed_m_s / np.maximum(speed, 1e-300))
    return velocities * scale


class TargetDriver:
    """Draws every OI's next velocity command from the model, every ``dt``.

    Parameters
    ----------
    model : the OI motion model (its ``q`` and ``dt_s`` are used).
    rng : the only random source; the same seed gives the same commands.
    arena : the walled arena (walls at its bounds).
    obstacles : axis-aligned box obstacles.
    radius_m : OI body radius, m.
    max_speed_m_s : speed cap, m/s.
    deterministic : keep the commanded velocity constant (reflections only).
    initial_velocities : (m, 2) commands to start from in deterministic mode, m/s;
        when ``None`` the first physical velocities read are used.
    contact_tolerance_m : an OI closer than this to a surface counts as touching
        it, m; covers the actuator lag and the contact's soft penetration.

    Notes
    -----
    Reflection happens when the gap between the OI's surface and a wall or an
    obstacle is below ``max(0, v_n) * dt_s + contact_tolerance_m``, with ``v_n``
    the candidate velocity's component towards the surface; so the OI turns
    before the physics has to stop it.
    """

    def __init__(self, *, model: ConstantVelocityModel, rng: np.random.Generator,
                 arena: ArenaConfig, obstacles: Sequence[Obstacle] = (), radius_m: float,
                 max_speed_m_s: float, deterministic: bool = False,
                 initial_velocities: np.ndarray | None = None,
                 contact_tolerance_m: float = 0.02) -> None:
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        if not radius_m > 0:
            raise ValueError(f"radius_m = {radius_m!r}: must be positive")
        if not max_speed_m_s > 0:
            raise ValueError(f"max_speed_m_s = {max_speed_m_s!r}: must be positive")
        if not contact_tolerance_m >= 0:
            raise ValueError(f"contact_tolerance_m = {contact_tolerance_m!r}: must be >= 0")
        self.model = model
        self.rng = rng
        self.radius_m = float(radius_m)
        self.max_speed_m_s = float(max_speed_m_s)
        self.deterministic = bool(deterministic)
        self.contact_tolerance_m = float(contact_tolerance_m)
        xmin, xmax, ymin, ymax = arena.bounds
        self._lo = np.array([xmin, ymin])
        self._hi = np.array([xmax, ymax])
        self._box_lo = np.array([np.subtract(o.center_m, o.half_size_m) for o in obstacles],
                                dtype=float).reshape(-1, 2)
        self._box_hi = np.array([np.add(o.center_m, o.half_size_m) for o in obstacles],
                                dtype=float).reshape(-1, 2)
        self._commands: np.ndarray | None = None
        if initial_velocities is not None:
            self._commands = cap_speed(np.array(initial_velocities, dtype=float).reshape(-1, 2),
                                       self.max_speed_m_s)

    @classmethod
    def from_scenario(cls, scenario: Scenario, rng: np.random.Generator,
                      initial_velocities: np.ndarray | None = None) -> TargetDriver:
        """A driver with the scenario's arena, obstacles and ``targets`` settings."""
        t = scenario.targets
        return cls(model=ConstantVelocityModel.from_scenario(scenario), rng=rng,
                   arena=scenario.arena, obstacles=scenario.obstacles, radius_m=t.radius_m,
                   max_speed_m_s=t.max_speed_m_s, deterministic=t.deterministic,
                   initial_velocities=initial_velocities)

    @property
    def commands(self) -> np.ndarray | None:
        """The last velocity commands, (m, 2) m/s (``None`` before the first step)."""
        return None if self._commands is None else self._commands.copy()

    def next_velocities(self, positions: np.ndarray, velocities: np.ndarray) -> np.ndarray:
        """The next velocity command of every OI from its physical state.

        Parameters
        ----------
        positions : (m, 2) OI positions read from the physics, m.
        velocities : (m, 2) OI velocities read from the physics, m/s.

        Returns
        -------
        (m, 2) velocity commands, m/s, with speed at most ``max_speed_m_s``.
        """
        p = np.asarray(positions, dtype=float).reshape(-1, 2)
        v = np.asarray(velocities, dtype=float).reshape(-1, 2)
        if p.shape != v.shape:
            raise ValueError(f"positions {p.shape} and velocities {v.shape} differ in shape")
        if self.deterministic:
            v_next = v.copy() if self._commands is None else self._commands.copy()
            if v_next.shape != v.shape:
                raise ValueError(f"driver holds {v_next.shape[0]} OIs, got {v.shape[0]}")
        else:
            sigma = math.sqrt(self.model.q * self.model.dt_s)  # sqrt of Q's velocity block
            v_next = v + sigma * self.rng.standard_normal(v.shape)
        v_next = self.reflect(p, cap_speed(v_next, self.max_speed_m_s))
        self._commands = v_next
        return v_next.copy()

    def drive(self, world: _TargetWorld) -> np.ndarray:
        """Read the OIs' state from ``world``, command their next velocity, return it (m, 2)."""
        v = self.next_velocities(world.target_positions(), world.target_velocities())
        world.set_target_velocity_commands(v)
        return v

    def reflect(self, positions: np.ndarray, velocities: np.ndarray) -> np.ndarray:
        """Specularly reflect velocities that point into a nearby wall or obstacle.

        Parameters
        ----------
        positions : (m, 2) OI centres, m.
        velocities : (m, 2) candidate velocities, m/s.

        Returns
        -------
        (m, 2) velocities; each normal component towards a surface within reach
        of one step is reversed. Speeds are unchanged.
        """
        p = np.asarray(positions, dtype=float)
        v = np.array(velocities, dtype=float)
        dt, r, tol = self.model.dt_s, self.radius_m, self.contact_tolerance_m
        # A few passes: a reflection off an obstacle can point at a wall (narrow gaps).
        for _ in range(3):
            changed = False
            # Walls: outward normals +-x, +-y; gap between OI surface and wall.
            for sign, bound in ((1.0, self._hi), (-1.0, self._lo)):
                gap = sign * (bound - p) - r
                v_n = sign * v
                hit = (v_n > 0) & (gap < v_n * dt + tol)
                v[hit] = -v[hit]
                changed |= bool(np.any(hit))
            # Obstacles: normal from the nearest point of each box towards the OI.
            for lo, hi in zip(self._box_lo, self._box_hi, strict=True):
                nearest = np.clip(p, lo, hi)
                diff = p - nearest
                dist = np.linalg.norm(diff, axis=-1)
                inside = dist == 0.0
                n = np.zeros_like(p)
                n[~inside] = diff[~inside] / dist[~inside, None]
                if np.any(inside):  # centre inside the box: leave by the nearest face
                    depth = np.concatenate([p[inside] - lo, hi - p[inside]], axis=-1)
                    face = np.argmin(depth, axis=-1)
                    n_in = np.zeros((face.size, 2))
                    n_in[np.arange(face.size), face % 2] = np.where(face < 2, -1.0, 1.0)
                    n[inside] = n_in
                v_in = -np.sum(v * n, axis=-1)  # speed towards the box
                hit = (v_in > 0) & (dist - r < v_in * dt + tol)
                v[hit] += 2.0 * v_in[hit, None] * n[hit]
                changed |= bool(np.any(hit))
            if not changed:
                break
        return v
