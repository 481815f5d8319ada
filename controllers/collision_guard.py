"""A reactive collision guard between the trajectory tracker and the wheels.

The paper's planners treat robots and OIs as points; in physics they are
bodies (robot footprint radius 0.2 m, OI 0.15 m), and nothing in JET keeps
them apart. Measured on ``paper-multi`` without a guard (40 s, two seeds): a
robot touched an OI in 8 to 10 % of control ticks and another robot in 11 to
14 %. A push changes the OI's velocity, which the tracking filter's
near-constant-velocity model does not expect, and a jammed robot's wheels slip,
which breaks its odometry.

The guard only ever slows a robot down, never steers it, so it cannot make a
wheel-feasible command infeasible. For robot ``i`` at ``p_i`` with heading
``h_i`` and every obstacle ``j`` (teammates' estimated positions, the team's
tracked OI means) with centre distance ``d_ij``, unit bearing ``b_ij`` and
footprint gap ``g_ij = d_ij - R_i - R_j``, the speed *towards* the obstacle
is capped:

    v_i (h_i . b_ij) <= v_max clip((g_ij - c) / D, 0, 1),

with clearance ``c`` and braking distance ``D``, at least ``v_max^2 / (2 a_b)``
so that a robot at top speed can stop at the braking deceleration ``a_b``
(2.5 m/s^2, within the motors' 2.8): 0.2 m at 1 m/s, 1.27 m at 2.5 m/s. (With
a fixed 0.2 m a 2.5 m/s robot would have needed 15.6 m/s^2; in study 1 at 2.3 m/s
of excess authority it was touching its OI 24 % of the time and pushed it 2 m
off its course.) Motion sideways or away
(``h_i . b_ij <= 0``) is never limited, so a robot can always drive past or
back off, and turning on the spot is always allowed. Between two robots
facing each other both caps apply; the planners re-plan every ``dt`` and
the turn-rate command is untouched, so a stand-off lasts until one turns.

NumPy only, like the rest of :mod:`controllers`; every position is an
estimate, never the truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["CollisionGuard", "GuardParams"]


@dataclass(frozen=True, kw_only=True)
class GuardParams:
    """Parameters of :class:`CollisionGuard`.

    Attributes
    ----------
    clearance_m : footprint gap ``c`` at which the speed towards an obstacle is zero, m.
    braking_distance_m : the cap rises linearly from 0 at ``c`` to ``v_max`` at
        ``c + D``, m. From 1 m/s over 0.2 m that asks for about 2.5 m/s^2, within what the
        motors give (0 to 0.95 m/s in 0.34 s, models/diff_drive/README.md).
    braking_decel_m_s2 : the braking distance is at least ``v_max^2 / (2 a_b)`` with
        this ``a_b``, m/s^2, so that faster robots start braking earlier.
    enabled : ``False`` passes every command through unchanged.
    """

    clearance_m: float = 0.05
    braking_distance_m: float = 0.2
    braking_decel_m_s2: float = 2.5
    enabled: bool = True

    def __post_init__(self) -> None:
        for name in ("clearance_m", "braking_distance_m", "braking_decel_m_s2"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"GuardParams.{name} = {value!r}: must be a finite number >= 0")
        for name in ("braking_distance_m", "braking_decel_m_s2"):
            if getattr(self, name) <= 0:
                raise ValueError(f"GuardParams.{name} = {getattr(self, name)!r}: "
                                 "must be positive")


class CollisionGuard:
    """Caps each robot's forward speed by its gap to the bodies ahead of it.

    Parameters
    ----------
    params : guard parameters.
    robot_radius_m : footprint radius of every robot, m.
    max_speed_m_s : the robots' top speed ``v_max``, m/s.
    """

    def __init__(self, params: GuardParams, *, robot_radius_m: float,
                 max_speed_m_s: float) -> None:
        self.params = params
        self.robot_radius_m = float(robot_radius_m)
        self.max_speed_m_s = float(max_speed_m_s)
        #: ``D``, m: the configured distance, or longer where top speed needs it.
        self.braking_distance_m = max(params.braking_distance_m, self.max_speed_m_s ** 2
                                      / (2.0 * params.braking_decel_m_s2))

    def command(self, poses: np.ndarray, v_omega: np.ndarray, obstacles_xy: np.ndarray,
                obstacle_radii_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The guarded commands.

        Parameters
        ----------
        poses : (n, 3) estimated robot poses (x m, y m, theta rad).
        v_omega : (n, 2) commanded (v m/s, omega rad/s).
        obstacles_xy : (k, 2) other bodies' estimated centres, m (OIs, ...). Teammates
            are added from ``poses``; a robot is never its own obstacle.
        obstacle_radii_m : (k,) their footprint radii, m.

        Returns
        -------
        (v_omega, limited): (n, 2) guarded commands, and (n,) whether a robot's speed was cut.
        """
        vw = np.array(v_omega, dtype=float)
        poses = np.asarray(poses, dtype=float)
        n = len(poses)
        if not self.params.enabled or n == 0:
            return vw, np.zeros(n, dtype=bool)
        obs = np.vstack([poses[:, :2], np.asarray(obstacles_xy, dtype=float).reshape(-1, 2)])
        radii = np.concatenate([np.full(n, self.robot_radius_m),
                                np.asarray(obstacle_radii_m, dtype=float).ravel()])
        rel = obs[None, :, :] - poses[:, None, :2]  # (n, n + k, 2)
        dist = np.hypot(rel[..., 0], rel[..., 1])
        heading = np.stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])], axis=-1)
        with np.errstate(invalid="ignore", divide="ignore"):
            towards = np.einsum("ijk,ik->ij", rel, heading) / dist  # cos of the bearing
        towards[np.arange(n), np.arange(n)] = 0.0  # not its own obstacle
        towards = np.nan_to_num(towards, nan=0.0)
        gap = dist - self.robot_radius_m - radii[None, :]
        p = self.params
        allowed = self.max_speed_m_s * np.clip((gap - p.clearance_m) / self.braking_distance_m,
                                               0.0, 1.0)
        with np.errstate(divide="ignore"):
            cap = np.where(towards > 1e-9, allowed / np.maximum(towards, 1e-9), np.inf)
        v_cap = cap.min(axis=1)
        limited = vw[:, 0] > v_cap
        vw[:, 0] = np.where(limited, v_cap, vw[:, 0])
        return vw, limited
