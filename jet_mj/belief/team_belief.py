"""Everything the team believes, updated once per ``dt``: the estimation step.

Three estimators, one verb each:

- every control tick, :meth:`TeamBelief.predict_odometry` runs each robot's
  localisation EKF on its measured wheel speeds;
- every ``dt``, :meth:`TeamBelief.update` fuses position fixes that are due,
  turns the camera's robot-frame detections into world-frame measurements
  (with the robot pose uncertainty, :func:`world_measurement`), runs the track
  manager, and moves the untracked-OI belief forward;
- the readers (:meth:`robot_poses`, :attr:`tracks`, :attr:`untracked`) are
  what the planner is given.

The untracked belief and the expected count
-------------------------------------------
All untracked OIs share one belief ``p(a)`` (eq. GM_Unknown); ``N_u`` is the
expected number of them (the scenario's ``prior.expected_count``, by default
``targets.count``). Per step:

1. ``p`` is predicted by the random-walk diffusion over ``dt``;
2. every robot's scan is a negative measurement for every *remaining*
   untracked OI, including a robot that has just detected one (OIs are
   independent, so a detection of one OI says nothing about the others being
   there): ``p(a) <- p(a) prod_i (1 - P_d(x_bar_i, a))``, with the robots'
   estimated poses;
3. a confirmed new track takes one OI out of the set: ``N_u <- max(N_u - 1, 0)``
   and ``p`` is unchanged (the others still follow the shared belief);
4. a lost track's Gaussian ``N(a_bar, Sigma)`` goes back in:
   ``p <- (N_u p + N) / (N_u + 1)`` and ``N_u <- N_u + 1``.

The input gate
--------------
Before any filter sees them, :meth:`TeamBelief.update` and
:meth:`TeamBelief.update_fixes` drop (and count, in
:attr:`TeamBelief.rejected_measurements`) what no working sensor can produce:
a detection with a non-finite position or covariance, a covariance that is not
symmetric positive definite, a robot index out of range, or a range beyond the
sensor's reach plus six standard deviations of its range noise; a position fix
that is not finite or lies outside the arena grown by six fix standard
deviations. With a working sensor a gate rejection has a probability below
1e-8 per measurement, so fault-free runs never trip it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from jet_mj.belief.localization import FixSchedule, LocalizationParams, RobotLocalizer
from jet_mj.belief.tracked import TrackFilterParams, world_measurement
from jet_mj.belief.tracks import TrackConfirmed, TrackLost, TrackManager, TrackManagerParams
from jet_mj.belief.untracked import UntrackedBelief
from jet_mj.gaussians import GaussianMixture
from jet_mj.scenario import Scenario
from jet_mj.sensing.detector import DetectionModel
from jet_mj.sensing.field_of_view import in_field_of_view


@dataclass(frozen=True, kw_only=True)
class Measurement:
    """One camera detection as the estimators receive it (no ground truth).

    Attributes
    ----------
    robot : index of the robot that made it.
    z_rel_m : (2,) position in that robot's frame, m.
    cov_rel_m2 : (2, 2) its covariance in the robot frame, m^2.
    """

    robot: int
    z_rel_m: np.ndarray
    cov_rel_m2: np.ndarray


@dataclass(frozen=True, kw_only=True)
class BeliefStep:
    """What one :meth:`TeamBelief.update` changed.

    Attributes
    ----------
    confirmed : tracks confirmed this step (new OIs in the tracked set).
    lost : tracks lost this step (handed back to the untracked belief).
    gated_out : detections discarded by the gates this step.
    untracked_ms : wall time of the untracked-belief update, ms.
    """

    confirmed: tuple[TrackConfirmed, ...]
    lost: tuple[TrackLost, ...]
    gated_out: int
    untracked_ms: float


def localization_params(scenario: Scenario) -> LocalizationParams:
    """The localisation EKF's parameters for the scenario's robots and ``[estimation]``."""
    est = scenario.estimation
    return LocalizationParams(
        wheel_radius_m=scenario.robots.wheel_radius_m,
        track_width_m=scenario.robots.track_width_m,
        wheel_speed_noise_std_rad_s=est.wheel_speed_noise_std_rad_s,
        fix_std_m=est.fix_std_m, fix_rate_hz=est.fix_rate_hz,
        slip_noise_xy_m2_s=est.slip_noise_xy_m2_s,
        slip_noise_theta_rad2_s=est.slip_noise_theta_rad2_s)


def build_prior(scenario: Scenario) -> GaussianMixture:
    """The untracked-OI prior of the scenario's ``[prior]`` section."""
    p = scenario.prior
    bounds = scenario.arena.bounds
    parts_w, parts_mu, parts_s = [], [], []
    if p.kind == "uniform":
        starts = np.asarray(scenario.robots.poses, dtype=float).reshape(-1, 3)[:, :2]
        uniform = UntrackedBelief.uniform_prior(
            bounds, exclude_points=starts if p.exclusion_radius_m > 0 else None,
            exclusion_radius_m=max(p.exclusion_radius_m, 1e-9))
        share = p.uniform_weight if p.components else 1.0
        parts_w.append(share * uniform.weights)
        parts_mu.append(uniform.means)
        parts_s.append(uniform.covs)
        rest = 1.0 - share
    else:
        rest = 1.0
    if p.components:
        w = np.array([c.weight for c in p.components], dtype=float)
        parts_w.append(rest * w / w.sum())
        parts_mu.append(np.array([c.mean_m for c in p.components], dtype=float))
        parts_s.append(np.array([c.cov_m2 for c in p.components], dtype=float))
    return GaussianMixture(np.concatenate(parts_w), np.concatenate(parts_mu),
                           np.concatenate(parts_s))


class TeamBelief:
    """Robot localisers, tracked-OI filters and the untracked-OI mixture.

    Parameters
    ----------
    scenario : a resolved scenario (start poses known).
    detector : the detection model the cameras draw from.
    initial_poses : (n, 3) the localisers' initial estimates; by default the
        true start poses. An episode passes the start poses plus a draw from
        the EKF's initial covariance, so that the filters start consistent.
    """

    def __init__(self, scenario: Scenario, detector: DetectionModel,
                 initial_poses: np.ndarray | None = None) -> None:
        self.scenario = scenario
        self.detector = detector
        est = scenario.estimation
        self.localization_params = localization_params(scenario)
        starts = np.asarray(scenario.robots.poses, dtype=float).reshape(-1, 3)
        if initial_poses is not None:
            starts = np.asarray(initial_poses, dtype=float).reshape(starts.shape)
        self.localizers = [RobotLocalizer(self.localization_params, pose) for pose in starts]
        # The robots start at rest; odometry keeps the latest measured rates.
        self.wheel_speeds_rad_s = np.zeros((len(self.localizers), 2))
        self._fixes = FixSchedule(est.fix_rate_hz)
        box = None
        if est.track_walls:
            r = scenario.targets.radius_m
            xmin, xmax, ymin, ymax = scenario.arena.bounds
            box = (xmin + r, xmax - r, ymin + r, ymax - r)
        self.tracks = TrackManager(TrackManagerParams(
            filter=TrackFilterParams(accel_noise_q=scenario.targets.accel_noise_q,
                                     wall_box_m=box),
            clutter=scenario.sensor.clutter_rate > 0,
            loss_threshold_m2=est.loss_threshold_m2, loss_timeout_s=est.loss_timeout_s))
        self.untracked = UntrackedBelief(
            build_prior(scenario), detector, scenario.arena.bounds,
            max_components=est.untracked_max_components,
            diffusion_m2_s=est.untracked_diffusion_m2_s,
            obstacles=[(*ob.center_m, *ob.half_size_m) for ob in scenario.obstacles])
        count = scenario.prior.expected_count
        self.expected_untracked = float(scenario.targets.count if count < 0 else count)
        self._initial_tracks(scenario)
        self._time_s = 0.0
        self.rejected_detections = 0
        self.rejected_fixes = 0
        sen = scenario.sensor
        reach_m = min(sen.range_m, float(np.hypot(*scenario.arena.size_m)))
        self._max_range_m = reach_m + 6.0 * (sen.noise_range_m + sen.noise_range_per_m * reach_m)
        self._fix_margin_m = 6.0 * est.fix_std_m

    def _initial_tracks(self, scenario: Scenario) -> None:
        """Study 1's OIs start tracked: one exact detection of each at time 0."""
        if not scenario.targets.initially_tracked:
            return
        states = np.asarray(scenario.targets.states, dtype=float).reshape(-1, 4)
        std = scenario.estimation.fix_std_m
        z = states[:, :2]
        covs = np.repeat((std**2 * np.eye(2))[None], len(z), axis=0)
        res = self.tracks.step(0.0, z, covs)
        self.expected_untracked = max(self.expected_untracked - len(res.first_detections), 0.0)

    # -- verbs --------------------------------------------------------------------

    def predict_odometry(self, wheel_speeds_rad_s: np.ndarray, dt_s: float) -> None:
        """Advance every localiser by ``dt_s`` on measured wheel speeds (n, 2), rad/s."""
        self.wheel_speeds_rad_s = np.array(wheel_speeds_rad_s, dtype=float).reshape(-1, 2)
        for loc, (w_l, w_r) in zip(self.localizers, np.asarray(wheel_speeds_rad_s),
                                   strict=True):
            loc.predict(float(w_l), float(w_r), dt_s)

    def fix_due(self, time_s: float) -> bool:
        """Whether the position fixes of this step are due."""
        return self._fixes.due(time_s)

    @property
    def rejected_measurements(self) -> int:
        """Detections and position fixes the input gate has rejected so far."""
        return self.rejected_detections + self.rejected_fixes

    def _fix_ok(self, z: np.ndarray) -> bool:
        return bool(z.shape == (2,) and np.all(np.isfinite(z))
                    and self.scenario.arena.contains(z, -self._fix_margin_m))

    def _detection_ok(self, meas: Measurement) -> bool:
        z = np.asarray(meas.z_rel_m, dtype=float)
        r = np.asarray(meas.cov_rel_m2, dtype=float)
        if not (isinstance(meas.robot, int | np.integer) and 0 <= meas.robot < len(self.localizers)
                and z.shape == (2,) and r.shape == (2, 2)):
            return False
        if not (np.all(np.isfinite(z)) and np.all(np.isfinite(r))):
            return False
        if abs(r[0, 1] - r[1, 0]) > 1e-9 * max(abs(r[0, 0]), abs(r[1, 1]), 1e-300):
            return False
        if not (r[0, 0] > 0 and r[0, 0] * r[1, 1] - r[0, 1] * r[1, 0] > 0):
            return False
        return bool(np.hypot(z[0], z[1]) <= self._max_range_m)

    def update_fixes(self, fixes_xy_m: np.ndarray, available: np.ndarray | None = None) -> None:
        """Fuse one position fix (n, 2) per robot.

        ``available`` (n,) bool marks the robots whose fix arrived (default:
        all). A fix the input gate rejects is counted and not fused.
        """
        fixes = np.asarray(fixes_xy_m, dtype=float)
        if len(fixes) != len(self.localizers):
            raise ValueError(f"{len(fixes)} fixes for {len(self.localizers)} robots")
        for i, (loc, z) in enumerate(zip(self.localizers, fixes, strict=True)):
            if available is not None and not available[i]:
                continue
            if not self._fix_ok(z):
                self.rejected_fixes += 1
                continue
            loc.update_fix(z)

    def update(self, time_s: float, measurements: list[Measurement],
               sensing: np.ndarray | None = None) -> BeliefStep:
        """Fuse one scan of every robot's camera and move the beliefs to ``time_s``.

        ``sensing`` (n,) bool marks the robots that scanned (default: all). A
        robot that did not scan (a sensor dropout) makes no negative update and
        cannot miss a track. Measurements the input gate rejects are counted
        and dropped.
        """
        poses = self.robot_poses()
        covs = self.robot_covs()
        z_world, r_world, sensor = [], [], []
        for meas in measurements:
            if not self._detection_ok(meas):
                self.rejected_detections += 1
                continue
            z, r = world_measurement(meas.z_rel_m, meas.cov_rel_m2, poses[meas.robot],
                                     covs[meas.robot])
            z_world.append(z)
            r_world.append(r)
            sensor.append(meas.robot)
        live = self.tracks.tracks
        looking = poses if sensing is None else poses[np.asarray(sensing, dtype=bool)]
        if live and len(looking):
            seen = in_field_of_view(looking, np.array([t.position_mean() for t in live]),
                                    self.detector).any(axis=0)
            in_view = {t.id: bool(v) for t, v in zip(live, seen, strict=True)}
        else:
            in_view = {t.id: False for t in live}
        res = self.tracks.step(time_s, np.array(z_world).reshape(-1, 2),
                               np.array(r_world).reshape(-1, 2, 2),
                               sensor_ids=np.array(sensor, dtype=int), in_view=in_view)

        start = time.perf_counter()
        self.untracked.predict(time_s - self._time_s)
        if len(looking):
            self.untracked.update_negative(looking)
        self.expected_untracked = max(self.expected_untracked - len(res.first_detections), 0.0)
        for lost in res.lost:
            weight = 1.0 / (self.expected_untracked + 1.0)
            self.untracked.absorb(lost.position_mean_m, lost.position_cov_m2, weight)
            self.expected_untracked += 1.0
        untracked_ms = 1e3 * (time.perf_counter() - start)
        self._time_s = time_s
        return BeliefStep(confirmed=res.first_detections, lost=res.lost,
                          gated_out=res.gated_out, untracked_ms=untracked_ms)

    # -- reading --------------------------------------------------------------------

    def robot_poses(self) -> np.ndarray:
        """(n, 3) estimated poses x_bar_i."""
        return np.array([loc.mean for loc in self.localizers])

    def robot_covs(self) -> np.ndarray:
        """(n, 3, 3) pose covariances Sigma_i."""
        return np.array([loc.cov for loc in self.localizers])
