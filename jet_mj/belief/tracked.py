"""Tracked-OI belief: one Kalman filter per detected OI.

Once OI ``j`` is detected it leaves the untracked Gaussian mixture and is
estimated by its own Kalman filter, so that (eq. Robot_KnownTarget_Dist)

    p(a_j^k | z^{1:k-1}, u^{1:k-1}) ~ N(a_bar_j^k, Sigma_j^k),   j in T.

The filter's motion model is the truth model of the OIs: the 2-D
near-constant-velocity (CV) model, state ``a = (px, py, vx, vy)``, driven by
white-noise acceleration of spectral intensity ``q`` (m^2/s^3) "in the velocity
states". Its exact discretisation over ``dt`` is, per axis,

    F_1 = [[1, dt], [0, 1]],   Q_1 = q [[dt^3/3, dt^2/2], [dt^2/2, dt]],

arranged for the state order (px, py, vx, vy); the matrices come from
:class:`jet_mj.motion_model.ConstantVelocityModel`, the same object that drives the
simulated OIs.

The OIs bounce off the arena's walls, so with ``TrackFilterParams.wall_box_m``
(``estimation.track_walls``, on by default) every
prediction that leaves the box is folded back in (:func:`reflect_at_walls`).
Without it (the paper's model) a track runs on through the wall after a bounce,
and a second track may be confirmed on the same OI (docs/studies.md, study 2).

The measurement is the OI's world-frame position, ``z_world = H a + v`` with
``H = [I_2 0]``. A camera measures the OI relative to the robot, so the
world-frame noise includes the robot pose uncertainty; see
:func:`world_measurement`.

Numerics: filterpy's ``KalmanFilter.update`` uses the Joseph form
``P = (I - K H) P (I - K H)' + K R K'``; on top of that the covariance is
symmetrised after every predict and update.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from functools import lru_cache

import numpy as np
from filterpy.kalman import KalmanFilter

from jet_mj.motion_model import ConstantVelocityModel

STATE_DIM = 4
"""Dimension of the OI state (px, py, vx, vy)."""

MEAS_DIM = 2
"""Dimension of the position measurement (px, py)."""

H_POSITION = np.hstack([np.eye(2), np.zeros((2, 2))])
"""Measurement matrix ``H``: the position block of the CV state."""
H_POSITION.setflags(write=False)


# ---------------------------------------------------------------------------
# Model
# ---------------------------------------------------------------------------


@lru_cache(maxsize=64)
def _cv_model(accel_noise_q: float, dt_s: float) -> ConstantVelocityModel:
    # One model object per (q, dt): its F and Q are cached, read-only properties.
    return ConstantVelocityModel(q=accel_noise_q, dt_s=dt_s)


def _cv_matrices(accel_noise_q: float, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """``(F, Q)`` of the near-constant-velocity model, exact discretisation.

    Taken from :class:`jet_mj.motion_model.ConstantVelocityModel`, the object that also
    drives the simulated OIs, so estimator and truth share one definition.

    Parameters
    ----------
    accel_noise_q : white-noise acceleration intensity ``q``, m^2/s^3.
    dt_s : step ``dt``, seconds, > 0.

    Returns
    -------
    F, Q : (4, 4) read-only arrays for the state order (px, py, vx, vy).
    """
    m = _cv_model(float(accel_noise_q), float(dt_s))
    return m.F, m.Q


def rotation(theta_rad: float) -> np.ndarray:
    """Planar rotation ``R(theta)`` taking robot-frame vectors to the world frame."""
    c, s = math.cos(theta_rad), math.sin(theta_rad)
    return np.array([[c, -s], [s, c]])


def rotation_derivative(theta_rad: float) -> np.ndarray:
    """``dR/dtheta = [[-sin, -cos], [cos, -sin]] = R(theta) [[0, -1], [1, 0]]``."""
    c, s = math.cos(theta_rad), math.sin(theta_rad)
    return np.array([[-s, -c], [c, -s]])


def world_measurement(
    z_rel_m: np.ndarray,
    R_rel_m2: np.ndarray,
    pose_mean: np.ndarray,
    pose_cov: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Turn a robot-frame OI position into a world-frame measurement and its covariance.

    The camera gives ``z_rel = R(theta)' (a - p) + v_rel`` with ``v_rel ~ N(0, R_rel)``;
    the robot's pose ``x = (p, theta)`` is only known as ``N(x_bar, Sigma_x)`` from
    the localisation filter (eq. Robot_KnownTarget_Dist). The world-frame
    measurement is

        z_world = p_bar + R(theta_bar) z_rel.

    Its error to first order in the pose error ``(dp, dtheta)`` and ``v_rel`` is

        z_world - a ~= -dp - J dtheta + R(theta_bar) v_rel,   J = dR/dtheta(theta_bar) z_rel,

    (``p = p_bar + dp``, ``theta = theta_bar + dtheta``), so with the pose error
    independent of the camera noise

        R_world = R R_rel R' + [I_2 J] Sigma_x [I_2 J]'.

    For a block-diagonal ``Sigma_x = diag(Sigma_pos, sigma_theta^2)`` this is the
    familiar ``R R_rel R' + Sigma_pos + J sigma_theta^2 J'``; the full form also
    keeps the position-heading cross-covariance that an EKF builds up while
    driving. The pose error is shared by every OI the robot sees and is
    correlated in time; the tracker treats it as white, which is exact only
    when the pose is re-estimated independently between measurements.

    Parameters
    ----------
    z_rel_m : (2,) OI position in the robot frame, metres.
    R_rel_m2 : (2, 2) covariance of ``z_rel``, m^2.
    pose_mean : (3,) ``x_bar = (x m, y m, theta rad)``.
    pose_cov : (3, 3) ``Sigma_x`` in (m, m, rad) units, or (2, 2) for a
        position-only pose covariance (perfect heading).

    Returns
    -------
    z_world_m : (2,) world-frame position, metres.
    R_world_m2 : (2, 2) symmetric covariance of ``z_world``, m^2.
    """
    z_rel = np.asarray(z_rel_m, dtype=float).reshape(2)
    R_rel = np.asarray(R_rel_m2, dtype=float).reshape(2, 2)
    pose = np.asarray(pose_mean, dtype=float).reshape(3)
    Sx = np.asarray(pose_cov, dtype=float)
    Rot = rotation(pose[2])
    z_world = pose[:2] + Rot @ z_rel
    R_world = Rot @ R_rel @ Rot.T
    if Sx.shape == (2, 2):
        R_world = R_world + Sx
    elif Sx.shape == (3, 3):
        J = rotation_derivative(pose[2]) @ z_rel
        A = np.hstack([np.eye(2), J[:, None]])  # d z_world / d (p, theta)
        R_world = R_world + A @ Sx @ A.T
    else:
        raise ValueError(f"pose_cov has shape {Sx.shape}, expected (3, 3) or (2, 2)")
    return z_world, 0.5 * (R_world + R_world.T)


# ---------------------------------------------------------------------------
# Filter
# ---------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class TrackFilterParams:
    """Parameters of a tracked-OI Kalman filter.

    Attributes
    ----------
    accel_noise_q : white-noise acceleration intensity ``q`` of the CV model,
        m^2/s^3; match ``targets.accel_noise_q`` of the scenario.
    initial_velocity_std_m_s : per-axis std of the velocity prior at the first
        detection, m/s (one position fix says nothing about velocity; OIs move
        at up to 0.5 m/s, so a zero-mean prior with std ~0.3 m/s covers them).
    wall_box_m : ``(xmin, xmax, ymin, ymax)`` the OI's centre stays in (the arena
        shrunk by the OI's radius), m. With it, a prediction that leaves the box
        is reflected back, as the OIs bounce off the walls (:func:`reflect_at_walls`).
        ``None`` (default) is the paper's unbounded CV model.
    """

    accel_noise_q: float = 0.05
    initial_velocity_std_m_s: float = 0.3
    wall_box_m: tuple[float, float, float, float] | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.accel_noise_q) and self.accel_noise_q >= 0.0):
            raise ValueError(f"accel_noise_q = {self.accel_noise_q!r}: must be finite and >= 0")
        v = self.initial_velocity_std_m_s
        if not (math.isfinite(v) and v > 0.0):
            raise ValueError(f"initial_velocity_std_m_s = {v!r}: must be finite and > 0")
        box = self.wall_box_m
        if box is not None and not (len(box) == 4 and all(math.isfinite(b) for b in box)
                                    and box[0] < box[1] and box[2] < box[3]):
            raise ValueError(f"wall_box_m = {box!r}: need finite (xmin, xmax, ymin, ymax) "
                             "with xmin < xmax and ymin < ymax")


def reflect_at_walls(mean: np.ndarray, cov: np.ndarray,
                     box: tuple[float, float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Fold a CV state that has left ``box`` back in, as a specular wall bounce.

    Per axis beyond a wall at ``w``: ``p <- 2 w - p`` and ``v <- -v``. The map is
    linear with Jacobian ``J = diag(+-1)`` (-1 on that axis' position and
    velocity), so ``Sigma <- J Sigma J'``: the signs of their rows and columns
    flip. One fold per axis suffices while an OI moves less than the box's width
    in one step; a state still outside after it is clipped to the wall.

    Returns
    -------
    New ``(mean, cov)``; the inputs are not changed.
    """
    x = np.array(mean, dtype=float)
    P = np.array(cov, dtype=float)
    for ax in (0, 1):
        lo, hi = box[2 * ax], box[2 * ax + 1]
        if lo <= x[ax] <= hi:
            continue
        wall = hi if x[ax] > hi else lo
        x[ax] = min(max(2.0 * wall - x[ax], lo), hi)
        x[ax + 2] = -x[ax + 2]
        sign = np.ones(STATE_DIM)
        sign[[ax, ax + 2]] = -1.0
        P = sign[:, None] * P * sign[None, :]
    return x, P


def _check_measurement(z_world_m: np.ndarray, R_world_m2: np.ndarray) -> tuple[
        np.ndarray, np.ndarray]:
    z = np.asarray(z_world_m, dtype=float).reshape(MEAS_DIM)
    R = np.asarray(R_world_m2, dtype=float).reshape(MEAS_DIM, MEAS_DIM)
    if not (np.all(np.isfinite(z)) and np.all(np.isfinite(R))):
        raise ValueError(f"non-finite measurement z = {z}, R = {R.tolist()}")
    return z, 0.5 * (R + R.T)


class TrackedTarget:
    """Kalman filter of one tracked OI: ``N(a_bar_j, Sigma_j)`` over (px, py, vx, vy).

    A thin wrapper round a filterpy :class:`~filterpy.kalman.KalmanFilter`
    (available as :attr:`kf`) with the CV model built in.

    Parameters
    ----------
    mean : (4,) initial ``a_bar`` (m, m, m/s, m/s).
    cov : (4, 4) initial ``Sigma``, symmetric positive definite.
    params : filter parameters.
    """

    def __init__(self, mean: np.ndarray, cov: np.ndarray,
                 params: TrackFilterParams | None = None) -> None:
        self.params = params if params is not None else TrackFilterParams()
        mean = np.asarray(mean, dtype=float).reshape(STATE_DIM)
        cov = np.asarray(cov, dtype=float).reshape(STATE_DIM, STATE_DIM)
        if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(cov))):
            raise ValueError("TrackedTarget: non-finite initial mean or covariance")
        self.kf = KalmanFilter(dim_x=STATE_DIM, dim_z=MEAS_DIM)
        self.kf.x = mean.copy()  # 1-D state; filterpy keeps z 1-D to match
        self.kf.P = 0.5 * (cov + cov.T)
        self.kf.H = H_POSITION.copy()

    @classmethod
    def from_detection(cls, z_world_m: np.ndarray, R_world_m2: np.ndarray,
                       params: TrackFilterParams | None = None) -> TrackedTarget:
        """Start a filter at a first detection: position ``N(z, R)``, velocity ``N(0, s_v^2 I)``."""
        params = params if params is not None else TrackFilterParams()
        z, R = _check_measurement(z_world_m, R_world_m2)
        mean = np.concatenate([z, np.zeros(2)])
        cov = np.zeros((STATE_DIM, STATE_DIM))
        cov[:2, :2] = R
        cov[2:, 2:] = params.initial_velocity_std_m_s**2 * np.eye(2)
        return cls(mean, cov, params)

    # -- verbs ---------------------------------------------------------------

    def predict(self, dt_s: float) -> None:
        """Propagate ``dt_s`` seconds: ``a <- F a``, ``Sigma <- F Sigma F' + Q``."""
        if not (math.isfinite(dt_s) and dt_s >= 0.0):
            raise ValueError(f"dt_s = {dt_s!r}: must be finite and >= 0")
        if dt_s == 0.0:
            return
        F, Q = _cv_matrices(self.params.accel_noise_q, dt_s)
        self.kf.predict(F=F, Q=Q)
        if self.params.wall_box_m is not None:
            self.kf.x, self.kf.P = reflect_at_walls(self.kf.x, self.kf.P,
                                                    self.params.wall_box_m)
        self._symmetrise()

    def update(self, z_world_m: np.ndarray, R_world_m2: np.ndarray) -> None:
        """Fuse a world-frame position ``z ~ N(H a, R)`` (Joseph form, then symmetrised)."""
        z, R = _check_measurement(z_world_m, R_world_m2)
        self.kf.update(z, R=R)
        self._symmetrise()

    def _symmetrise(self) -> None:
        # Rounding in F P F' and the Joseph form leaves P asymmetric at the 1e-17 level;
        # left alone that grows, and Cholesky-based consumers (gating, planner) reject it.
        self.kf.P = 0.5 * (self.kf.P + self.kf.P.T)

    # -- reading -------------------------------------------------------------

    @property
    def mean(self) -> np.ndarray:
        """(4,) copy of ``a_bar = (px, py, vx, vy)``."""
        return np.array(self.kf.x, dtype=float).reshape(STATE_DIM)

    @property
    def cov(self) -> np.ndarray:
        """(4, 4) copy of ``Sigma``."""
        return np.array(self.kf.P, dtype=float)

    def position_mean(self) -> np.ndarray:
        """(2,) ``H a_bar``, metres."""
        return self.mean[:2]

    def position_cov(self) -> np.ndarray:
        """(2, 2) ``H Sigma H'``, m^2: the ``Sigma_j`` the planner's constraint uses."""
        return self.cov[:2, :2]

    def predicted(self, horizon_s: float) -> tuple[np.ndarray, np.ndarray]:
        """``(a_bar(t+h), Sigma(t+h))`` after ``horizon_s`` seconds with no measurement.

        The filter itself is not changed; the planner uses this for ``a_bar_j^K``
        and ``Sigma_j^K`` at the NBV horizon (eq. Coarse_Dynamics).
        """
        if not (math.isfinite(horizon_s) and horizon_s >= 0.0):
            raise ValueError(f"horizon_s = {horizon_s!r}: must be finite and >= 0")
        if horizon_s == 0.0:
            return self.mean, self.cov
        F, Q = _cv_matrices(self.params.accel_noise_q, horizon_s)
        P = F @ self.kf.P @ F.T + Q
        x = F @ self.mean
        if self.params.wall_box_m is not None:
            x, P = reflect_at_walls(x, P, self.params.wall_box_m)
        return x, 0.5 * (P + P.T)

    def innovation(self, z_world_m: np.ndarray, R_world_m2: np.ndarray) -> tuple[
            np.ndarray, np.ndarray]:
        """Innovation ``y = z - H a_bar`` and its covariance ``S = H Sigma H' + R``."""
        z, R = _check_measurement(z_world_m, R_world_m2)
        return z - self.position_mean(), self.position_cov() + R


# ---------------------------------------------------------------------------
# Track
# ---------------------------------------------------------------------------


class TrackStatus(StrEnum):
    """Life-cycle state of a track; lost or deleted tracks leave the manager."""

    TENTATIVE = "tentative"
    CONFIRMED = "confirmed"


@dataclass(kw_only=True, eq=False)
class Track:
    """One tracked OI: its filter and the bookkeeping of the track manager.

    Attributes
    ----------
    id : unique track number (the paper's ``j in T``, assigned in order).
    filter : the OI's Kalman filter.
    status : tentative until confirmed (at once without clutter, M-of-N with).
    hits : scans in which the track was updated (the birth scan counts).
    misses : scans in which it was expected in view but not updated.
    last_seen_s : time of the last update, seconds.
    born_s : time of the first detection, seconds.
    """

    id: int
    filter: TrackedTarget
    status: TrackStatus = TrackStatus.TENTATIVE
    hits: int = 1
    misses: int = 0
    last_seen_s: float = 0.0
    born_s: float = 0.0

    @property
    def scans(self) -> int:
        """Scans counted towards M-of-N confirmation: ``hits + misses``."""
        return self.hits + self.misses

    @property
    def confirmed(self) -> bool:
        return self.status is TrackStatus.CONFIRMED

    def predict(self, dt_s: float) -> None:
        """See :meth:`TrackedTarget.predict`."""
        self.filter.predict(dt_s)

    def update(self, z_world_m: np.ndarray, R_world_m2: np.ndarray) -> None:
        """See :meth:`TrackedTarget.update` (bookkeeping is the manager's job)."""
        self.filter.update(z_world_m, R_world_m2)

    @property
    def mean(self) -> np.ndarray:
        return self.filter.mean

    @property
    def cov(self) -> np.ndarray:
        return self.filter.cov

    def position_mean(self) -> np.ndarray:
        return self.filter.position_mean()

    def position_cov(self) -> np.ndarray:
        return self.filter.position_cov()
