"""One episode: physics, OI motion, planning and control, step by step.

:class:`Episode` is the loop as an object (``reset``, ``step``, ``done``,
``result``, ``close``); :func:`run_episode` steps one to its end. The loop
runs at three rates (all multiples of the MuJoCo step):

- every ``planner.dt_s`` (10 Hz), one :meth:`Episode.step`: OI velocity
  commands are drawn; every camera scans from its robot's true pose (sensing);
  position fixes that are due and the detections are fused
  (:class:`~jet_mj.belief.team_belief.TeamBelief`, estimation); the planner is
  asked for references, given the estimates only (planning);
- every ``physics.control_dt_s`` (50 Hz): the trajectory tracker turns each
  robot's reference and *estimated* pose into wheel-speed commands (control),
  and the localisers integrate the measured (noisy) wheel speeds;
- every ``physics.sim_dt_s`` (500 Hz): ``mj_step`` (physics).

Faults act at named points of the step (:mod:`jet_mj.fault_injection`).

Randomness: the root seed's :class:`numpy.random.SeedSequence` is split into
named child streams (:data:`STREAMS`), so adding a consumer to one stream
never shifts the numbers another one draws.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import TracebackType

import numpy as np

from controllers import DiffDriveLimits, KanayamaTracker, unicycle_to_wheels
from controllers.collision_guard import CollisionGuard, GuardParams
from jet_mj import interrupts
from jet_mj.belief.localization import measure_position_fix
from jet_mj.belief.team_belief import BeliefStep, Measurement, TeamBelief, localization_params
from jet_mj.belief.track_info import TrackInfo
from jet_mj.fault_injection import FaultInjector, fault_injector
from jet_mj.metrics import SCHEMA_VERSION, WALL_STAGES, EpisodeMetrics, RoleSwitch
from jet_mj.planning import registry
from jet_mj.planning.base import Plan, Planner, PlanningInfo
from jet_mj.record.snapshot import DetectionRecord, Recorder, StepSnapshot
from jet_mj.scenario import Scenario, resolve
from jet_mj.sensing.camera import Camera, Detection
from jet_mj.sensing.detector import DetectionModel
from jet_mj.targets import TargetDriver
from jet_mj.tracking_metrics import TrackingStep
from jet_mj.world import World

# Append new streams at the end: each stream is a child of the root seed by position.
STREAMS = ("scenario", "targets", "sensing", "localization", "planner", "faults")

PlannerFactory = Callable[[Scenario], Planner]
"""Builds a planner from the resolved scenario (called at every :meth:`Episode.reset`)."""

BeliefFactory = Callable[[Scenario, DetectionModel, np.ndarray], TeamBelief]
"""Builds the team belief from the resolved scenario, the cameras' detection model
and the (n, 3) initial pose estimates (called at every :meth:`Episode.reset`)."""


def spawn_rngs(seed: int) -> dict[str, np.random.Generator]:
    """One independent generator per named stream, from the root ``seed``."""
    children = np.random.SeedSequence(seed).spawn(len(STREAMS))
    return {name: np.random.default_rng(child) for name, child in
            zip(STREAMS, children, strict=True)}


def make_planner(scenario: Scenario, *, path_workers: int = 1) -> Planner:
    """The planner the scenario's spec names (:func:`jet_mj.planning.registry.make_planner`)."""
    return registry.make_planner(scenario, path_workers=path_workers)


def default_belief(scenario: Scenario, detector: DetectionModel,
                   initial_poses: np.ndarray) -> TeamBelief:
    """The team belief an episode builds when it is given none (a :data:`BeliefFactory`)."""
    return TeamBelief(scenario, detector, initial_poses=initial_poses)


def _track_infos(belief: TeamBelief) -> tuple[TrackInfo, ...]:
    """The confirmed tracks as the planner and the recorders see them."""
    return tuple(TrackInfo(id=t.id, mean=t.mean, cov=t.cov)
                 for t in belief.tracks.confirmed_tracks)


def _snapshot(world: World, belief: TeamBelief, plan: Plan | None, detections: list,
              tracking_error_m: np.ndarray, active_faults: tuple[str, ...] = (),
              tracking: TrackingStep | None = None) -> StepSnapshot:
    """The recorders' view of this planning step (``plan`` None: before the first one)."""
    est = belief.robot_poses()
    records = []
    for d in detections:
        c, s = np.cos(est[d.robot, 2]), np.sin(est[d.robot, 2])
        xy = est[d.robot, :2] + np.array([[c, -s], [s, c]]) @ d.z_rel_m
        records.append(DetectionRecord(robot=d.robot, xy_m=xy, source=d.source))
    if plan is None:
        plan = Plan(references=(), roles=())
    return StepSnapshot(
        t_s=world.time_s, robot_poses_true=world.robot_poses(), robot_poses_est=est,
        robot_covs=belief.robot_covs(),
        target_states_true=np.hstack([world.target_positions(), world.target_velocities()]),
        tracks=_track_infos(belief),
        untracked=belief.untracked.mixture, untracked_scale=belief.untracked.mixture_scale,
        expected_untracked=belief.expected_untracked, references=plan.references,
        roles=plan.roles, nbv_goals=plan.nbv_goals, assignment=dict(plan.assignment),
        detections=tuple(records), tracking_error_m=np.asarray(tracking_error_m),
        stats=dict(plan.stats), active_faults=tuple(active_faults), tracking=tracking)


def initial_estimates(scenario: Scenario, true_poses: np.ndarray,
                      rng: np.random.Generator) -> np.ndarray:
    """Start estimates: the true poses plus a draw from the EKF's initial covariance."""
    p0 = localization_params(scenario).initial_cov
    return true_poses + rng.multivariate_normal(np.zeros(3), p0, size=len(true_poses))


def planning_info(belief: TeamBelief, t_s: float, new_track: bool) -> PlanningInfo:
    """What the planner may use at ``t_s``: the team's estimates, never the truth.

    What the team is told about its own faults is added by the episode's
    fault injector (:meth:`~jet_mj.fault_injection.FaultInjector.planning`).
    """
    return PlanningInfo(
        t_s=t_s, robot_poses=belief.robot_poses(), robot_covs=belief.robot_covs(),
        tracks=_track_infos(belief), untracked=belief.untracked.mixture,
        untracked_scale=belief.untracked.mixture_scale,
        expected_untracked=belief.expected_untracked, new_track=new_track,
        detector=belief.detector, scenario=belief.scenario,
        wheel_speeds_rad_s=belief.wheel_speeds_rad_s.copy())


@dataclass(frozen=True, kw_only=True)
class EpisodeResult:
    """What an episode leaves behind.

    Attributes
    ----------
    scenario : the resolved scenario (poses and OI states filled in).
    metrics : the values named in :mod:`jet_mj.metrics`.
    times_s : (K,) sample times, one per ``planner.dt_s``.
    robot_poses : (K, n, 3) true robot poses.
    estimated_poses : (K, n, 3) the localisers' estimates.
    estimated_covs : (K, n, 3, 3) their covariances.
    target_states : (K, m, 4) true OI states.
    reference_positions : (K, n, 2) where each robot's reference was.
    role_switches : every change of a robot's assignment, in time order.
    """

    scenario: Scenario
    metrics: dict
    times_s: np.ndarray
    robot_poses: np.ndarray
    estimated_poses: np.ndarray
    estimated_covs: np.ndarray
    target_states: np.ndarray
    reference_positions: np.ndarray
    role_switches: tuple[RoleSwitch, ...] = ()


class _Logs:
    """The episode's preallocated per-step logs (one row per planning step, and the end)."""

    def __init__(self, n_steps: int, n: int, m: int) -> None:
        self.times = np.zeros(n_steps + 1)
        self.poses = np.zeros((n_steps + 1, n, 3))
        self.est = np.zeros((n_steps + 1, n, 3))
        self.est_cov = np.zeros((n_steps + 1, n, 3, 3))
        self.targets = np.zeros((n_steps + 1, m, 4))
        self.refs = np.zeros((n_steps + 1, n, 2))

    def write(self, k: int, world: World, belief: TeamBelief, refs_xy: np.ndarray) -> None:
        """Row ``k``: the world and the belief now, and the references' positions."""
        self.times[k] = world.time_s
        self.poses[k] = world.robot_poses()
        self.est[k] = belief.robot_poses()
        self.est_cov[k] = belief.robot_covs()
        self.targets[k] = np.hstack([world.target_positions(), world.target_velocities()])
        self.refs[k] = refs_xy


class Episode:
    """One episode of a scenario, stepped one planning step (``planner.dt_s``) at a time.

    Parameters
    ----------
    scenario : a scenario; what it leaves open is drawn from its seed at :meth:`reset`.
    planner : the planner: any object satisfying :class:`~jet_mj.planning.base.Planner`,
        or a :data:`PlannerFactory` called with the resolved scenario at every
        :meth:`reset`. By default the one the scenario names (:func:`make_planner`).
        A planner passed as an object is used as it is at every reset, and is the
        caller's to close; one the episode builds is closed by :meth:`close`.
    belief : the team belief: a :class:`~jet_mj.belief.team_belief.TeamBelief` (or
        an object with its interface) used as it is, or a :data:`BeliefFactory`
        called at every reset. By default :func:`default_belief`. The initial pose
        estimates are drawn from the ``localization`` stream either way.
    recorders : each gets the step's :class:`StepSnapshot` every planning step and the
        live world at every control tick; the caller closes them.
    observers : each is called with the step's snapshot every planning step.
    path_workers : processes for JET's path solves when the episode builds the
        planner (1: this one); a speed setting, the metrics are the same
        (:mod:`jet_mj.planning.path_pool`).

    Examples
    --------
    >>> with Episode(load_scenario("paper-multi")) as ep:  # doctest: +SKIP
    ...     snap = ep.reset(seed=0)
    ...     while not ep.done:
    ...         snap = ep.step()
    ...     metrics = ep.result().metrics
    """

    def __init__(self, scenario: Scenario, *, planner: Planner | PlannerFactory | None = None,
                 belief: TeamBelief | BeliefFactory | None = None,
                 recorders: Sequence[Recorder] = (),
                 observers: Sequence[Callable[[StepSnapshot], None]] = (),
                 path_workers: int = 1) -> None:
        self._given = scenario
        self._planner_arg = planner
        self._belief_arg = belief
        self.recorders = tuple(recorders)
        self.observers = tuple(observers)
        self.path_workers = path_workers
        self._scenario = scenario
        self._world: World | None = None
        self._camera: Camera | None = None
        self._belief: TeamBelief | None = None
        self._planner: Planner | None = None
        self._owns_planner = False
        self._faults: FaultInjector = FaultInjector()
        self._plan: Plan | None = None
        self._k = 0
        self._n_steps = 0
        self._result: EpisodeResult | None = None

    # -- read-only views -----------------------------------------------------------

    @property
    def scenario(self) -> Scenario:
        """The resolved scenario after :meth:`reset` (the given one before)."""
        return self._scenario

    @property
    def world(self) -> World:
        """The MuJoCo world (after :meth:`reset`)."""
        return self._started()._world

    @property
    def belief(self) -> TeamBelief:
        """What the team believes (after :meth:`reset`)."""
        return self._started()._belief

    @property
    def planner(self) -> Planner:
        """The planner in use (after :meth:`reset`)."""
        return self._started()._planner

    @property
    def faults(self) -> FaultInjector:
        """The fault injector (a no-op one for a scenario without faults)."""
        return self._faults

    @property
    def t_s(self) -> float:
        """Simulated time, s (0 before :meth:`reset`)."""
        return self._world.time_s if self._world is not None else 0.0

    @property
    def dt_s(self) -> float:
        """The planning step, s."""
        return self._scenario.planner.dt_s

    @property
    def step_index(self) -> int:
        """How many steps have run since :meth:`reset`."""
        return self._k

    @property
    def n_steps(self) -> int:
        """Steps in the episode: ``duration_s / dt_s``."""
        return self._n_steps

    @property
    def last_plan(self) -> Plan | None:
        """The plan of the latest step (None before the first one)."""
        return self._plan

    @property
    def done(self) -> bool:
        """Whether ``duration_s`` has been simulated (False before :meth:`reset`)."""
        return self._world is not None and self._k >= self._n_steps

    def _started(self) -> Episode:
        if self._world is None:
            raise RuntimeError("Episode: call reset() first")
        return self

    # -- set-up --------------------------------------------------------------------

    def reset(self, seed: int | None = None) -> StepSnapshot:
        """Build the world, the random streams, the belief and the planner.

        Parameters
        ----------
        seed : the root seed; by default the scenario's.

        Returns
        -------
        The snapshot at t = 0, before the first planning step (no plan yet:
        empty references, roles and assignment). Recorders do not get it.
        """
        self._release()
        scenario = self._given if seed is None else dataclasses.replace(self._given, seed=seed)
        rngs = spawn_rngs(scenario.seed)
        scenario = resolve(scenario, rngs["scenario"])
        self._scenario = scenario
        robot_poses0 = np.asarray(scenario.robots.poses, dtype=float).reshape(-1, 3)
        self._faults = fault_injector(scenario, rngs["faults"])
        # The physics holds the extra OIs of extra_targets; the team is not told of them.
        physical = self._faults.physical_scenario(scenario)
        target_states0 = np.asarray(physical.targets.states, dtype=float).reshape(-1, 4)
        world = World.from_scenario(physical, robot_poses0, target_states0)
        self._world = world
        self._driver = TargetDriver.from_scenario(scenario, rngs["targets"],
                                                  initial_velocities=target_states0[:, 2:])
        self._faults.prepare_world(world)
        self._camera = Camera.from_config(world, scenario.sensor)
        self._corrupt_cov = self._camera.noise.covariance(np.array([1.0, 0.0]))
        self._rng_sense, self._rng_loc = rngs["sensing"], rngs["localization"]
        initial = initial_estimates(scenario, robot_poses0, self._rng_loc)
        self._belief = self._build_belief(scenario, self._camera.detector, initial)
        self._planner = self._build_planner(scenario)
        self._build_control(scenario)

        dt = scenario.planner.dt_s
        self._control_dt = scenario.physics.control_dt_s
        self._sims_per_control = int(round(self._control_dt / scenario.physics.sim_dt_s))
        self._controls_per_step = int(round(dt / self._control_dt))
        self._n_steps = int(round(scenario.duration_s / dt))
        self._k = 0
        self._plan = None
        self._result = None
        n, m = world.n_robots, world.n_targets
        self._acc = EpisodeMetrics(n_robots=n, n_targets=m, dt_s=dt,
                                   horizon_s=scenario.planner.horizon_s,
                                   initially_tracked=scenario.targets.initially_tracked,
                                   tracking=scenario.metrics)
        for track in self._belief.tracks.confirmed_tracks:
            self._acc.confirmed(0.0, track.id, track.position_mean(), world.target_positions())
        self._logs = _Logs(self._n_steps, n, m)
        self._stage = dict.fromkeys(WALL_STAGES[:-1], 0.0)  # wall seconds per stage
        snapshot = _snapshot(world, self._belief, None, [], np.zeros(n))
        self._wall_start = time.perf_counter()
        return snapshot

    def _build_belief(self, scenario: Scenario, detector: DetectionModel,
                      initial_poses: np.ndarray) -> TeamBelief:
        arg = self._belief_arg
        if arg is None:
            return default_belief(scenario, detector, initial_poses)
        if callable(arg) and not hasattr(arg, "update"):
            return arg(scenario, detector, initial_poses)
        return arg

    def _build_planner(self, scenario: Scenario) -> Planner:
        arg = self._planner_arg
        self._owns_planner = not hasattr(arg, "plan")
        if arg is None:
            return make_planner(scenario, path_workers=self.path_workers)
        if self._owns_planner:
            return arg(scenario)
        return arg

    def _build_control(self, scenario: Scenario) -> None:
        robots = scenario.robots
        self._limits = DiffDriveLimits.from_robots_config(robots)
        self._tracker = KanayamaTracker()
        self._guard = CollisionGuard(
            GuardParams(clearance_m=robots.guard_clearance_m,
                        braking_distance_m=robots.guard_braking_distance_m,
                        enabled=robots.collision_guard),
            robot_radius_m=robots.footprint_radius_m, max_speed_m_s=self._limits.max_speed_m_s)

    # -- one step ------------------------------------------------------------------

    def step(self, plan: Plan | None = None) -> StepSnapshot:
        """One planning step of ``dt_s``: sensing, estimation, planning, control, physics.

        Parameters
        ----------
        plan : when given, the team follows it for this step instead of asking the
            planner (which is not called): one reference per robot, sampled from
            the step's start time ``t_s`` on. Its assignment and roles are
            recorded as the planner's would be.

        Returns
        -------
        The step's snapshot: what the team knew and what was planned, at the
        step's start (``snapshot.t_s``); :attr:`t_s` is then ``dt_s`` later.
        """
        if self._started().done:
            raise RuntimeError("Episode: the episode is done; reset() starts another")
        interrupts.pending()  # a signal a solver's library caught still ends the run
        t_s = round(self._k * self.dt_s, 9)  # 4.8, not 4.800000000000001, in the metrics
        self._faults.begin(t_s)
        self._move_targets()
        detections = self._sense(t_s)
        belief_step = self._estimate(t_s, detections)
        self._plan = self._planning(t_s, belief_step, plan)
        snapshot = self._control_ticks(t_s, detections)
        self._k += 1
        return snapshot

    def _move_targets(self) -> None:
        """The OIs' velocity commands for this step (with any target faults)."""
        self._faults.targets(self._world, self._driver)
        self._truth_xy = self._world.target_positions()

    def _sense(self, t_s: float) -> list[Detection]:
        """Every camera scans from its robot's true pose; lost scans are dropped."""
        tic = time.perf_counter()
        detections, _ = self._camera.sense(self._rng_sense)
        self._stage["sensing"] += time.perf_counter() - tic
        detections = self._faults.sensing(detections, t_s)
        self._acc.sensing([d.source for d in detections])
        self._acc.horizon_step(self._k, {(d.robot, d.source) for d in detections})
        return detections

    def _estimate(self, t_s: float, detections: list[Detection]) -> BeliefStep:
        """Fuse the due position fixes and the detections; score the belief."""
        belief, faults = self._belief, self._faults
        tic = time.perf_counter()
        if belief.fix_due(t_s):
            fixes = np.array([measure_position_fix(xy, belief.localization_params,
                                                   self._rng_loc)
                              for xy in self._world.robot_poses()[:, :2]])
            fixes, available = faults.fixes(fixes, t_s)
            if available is None:
                belief.update_fixes(fixes)
            else:
                belief.update_fixes(fixes, available=available)
        measurements = faults.measurements(
            [Measurement(robot=d.robot, z_rel_m=d.z_rel_m, cov_rel_m2=d.cov_rel_m2)
             for d in detections], self._corrupt_cov)
        step = belief.update(t_s, measurements, sensing=faults.sensing_mask)
        self._stage["estimation"] += time.perf_counter() - tic
        self._score_estimates(t_s, step)
        return step

    def _score_estimates(self, t_s: float, step: BeliefStep) -> None:
        """The estimation metrics of this step, against the truth."""
        belief, acc = self._belief, self._acc
        acc.belief(step.untracked_ms, belief.untracked.n_components)
        for event in step.confirmed:
            acc.confirmed(t_s, event.track_id, event.position_mean_m, self._truth_xy)
        for lost in step.lost:
            acc.lost(t_s, lost.track_id)
        confirmed = belief.tracks.confirmed_tracks
        acc.tracks([t.id for t in confirmed],
                   np.array([t.position_mean() for t in confirmed]).reshape(-1, 2),
                   np.array([t.position_cov() for t in confirmed]).reshape(-1, 2, 2),
                   self._truth_xy, self._faults.targets_present)
        err_pose = belief.robot_poses() - self._world.robot_poses()
        err_pose[:, 2] = (err_pose[:, 2] + np.pi) % (2 * np.pi) - np.pi
        acc.localization(err_pose, belief.robot_covs())
        self._faults.estimated(t_s, np.hypot(err_pose[:, 0], err_pose[:, 1]))
        self._track_ids = [t.id for t in confirmed]
        self._oi_means = np.array([t.mean for t in confirmed]).reshape(-1, 4)

    def _planning(self, t_s: float, belief_step: BeliefStep, given: Plan | None) -> Plan:
        """The planner's references from the estimates (or the ``given`` plan)."""
        planner, faults = self._planner, self._faults
        tic = time.perf_counter()
        faults.before_planning(planner)
        previous = self._plan.assignment if self._plan is not None else None
        if given is None:
            plan = planner.plan(faults.planning(planning_info(
                self._belief, t_s, new_track=bool(belief_step.confirmed))))
        else:
            plan = given
            if len(plan.references) != self._world.n_robots:
                raise ValueError(f"plan: {len(plan.references)} references for "
                                 f"{self._world.n_robots} robots")
        plan_s = time.perf_counter() - tic
        self._stage["planning"] += plan_s
        self._acc.plan(t_s, plan.assignment, 1e3 * plan_s, plan.stats, plan.roles)
        self._acc.unassigned(self._track_ids, plan.assignment)
        faults.planned(planner, t_s, previous, plan, set(self._track_ids))
        return plan

    def _control_ticks(self, t_s: float, detections: list[Detection]) -> StepSnapshot:
        """The control ticks of the step, each followed by its physics and odometry."""
        snapshot = None
        for c in range(self._controls_per_step):
            t_ctrl = t_s + c * self._control_dt
            tic = time.perf_counter()
            ref_states = np.stack([ref.sample(t_ctrl) for ref in self._plan.references])
            err = np.hypot(*(self._world.robot_poses()[:, :2] - ref_states[:, :2]).T)
            self._stage["control"] += time.perf_counter() - tic
            if c == 0:
                snapshot = self._record_step(ref_states, detections, err)
            self._acc.control_tick(err)
            self._control(t_s, t_ctrl, ref_states)
            self._physics()
        return snapshot

    def _record_step(self, ref_states: np.ndarray, detections: list[Detection],
                     err: np.ndarray) -> StepSnapshot:
        """Log the step's row, build its snapshot and hand it to recorders and observers."""
        self._logs.write(self._k, self._world, self._belief, ref_states[:, :2])
        tic = time.perf_counter()
        snapshot = _snapshot(self._world, self._belief, self._plan, detections, err,
                             self._faults.labels, self._acc.last_tracking)
        for rec in self.recorders:
            rec.log_step(snapshot)
        for observe in self.observers:
            observe(snapshot)
        if self.recorders or self.observers:
            self._stage["recorders"] += time.perf_counter() - tic
        return snapshot

    def _control(self, t_s: float, t_ctrl: float, ref_states: np.ndarray) -> None:
        """Wheel commands from the references and the estimates.

        The controller acts on what the robot believes about itself, and the guard
        on where the team believes its members and the tracked OIs are.
        """
        tic = time.perf_counter()
        targets = self._scenario.targets
        est = self._belief.robot_poses()
        oi_xy = self._oi_means[:, :2] + (t_ctrl - t_s) * self._oi_means[:, 2:]
        if not targets.solid:  # nothing to brake for
            oi_xy = oi_xy[:0]
        vw, self._slowed = self._guard.command(est, self._tracker.command(est, ref_states),
                                               oi_xy, np.full(len(oi_xy), targets.radius_m))
        wheels = unicycle_to_wheels(vw[:, 0], vw[:, 1], self._limits)
        self._world.set_wheel_commands(self._faults.motors(wheels))
        self._stage["control"] += time.perf_counter() - tic

    def _physics(self) -> None:
        """MuJoCo's steps of one control tick, then the odometry the robots measure."""
        world = self._world
        tic = time.perf_counter()
        world.step(self._sims_per_control)
        tac = time.perf_counter()
        self._stage["physics"] += tac - tic
        self._acc.contacts(self._slowed, *world.body_contacts(), self._control_dt)
        loc = self._belief.localization_params
        measured = world.wheel_speeds() + self._rng_loc.normal(
            0.0, loc.wheel_speed_noise_std_rad_s, size=(world.n_robots, 2))
        measured = self._faults.odometry(measured)
        tic = time.perf_counter()
        self._belief.predict_odometry(measured, self._control_dt)
        tac = time.perf_counter()
        self._stage["estimation"] += tac - tic
        if self.recorders:
            for rec in self.recorders:
                rec.on_tick(world, world.time_s)
            self._stage["recorders"] += time.perf_counter() - tac

    # -- the end -------------------------------------------------------------------

    def result(self) -> EpisodeResult:
        """The episode's logs and metrics (once :attr:`done`; the same object after)."""
        if not self.done:
            raise RuntimeError(f"Episode: result() after the last step "
                               f"({self._k} of {self._n_steps} done)")
        if self._result is not None:
            return self._result
        scenario, world, belief, planner = (self._scenario, self._world, self._belief,
                                            self._planner)
        n, m = world.n_robots, world.n_targets
        end_s = self._n_steps * self.dt_s
        final_refs = (np.stack([ref.sample(end_s)[:2] for ref in self._plan.references])
                      if self._plan is not None else np.zeros((n, 2)))
        self._logs.write(self._n_steps, world, belief, final_refs)
        wall = time.perf_counter() - self._wall_start
        faults_report = self._faults.report(self._acc.oi_events)
        metrics = self._acc.finish(
            header={"schema_version": SCHEMA_VERSION, "scenario": scenario.name,
                    "seed": scenario.seed, "planner": planner.name, "duration_s": end_s,
                    "n_robots": n, "n_targets": m},
            track_counters=belief.tracks.counters, planner_summary=planner.summary(),
            mujoco_warnings=int(sum(world.warnings().values())), wall_time_s=wall,
            rejected_measurements=belief.rejected_measurements, faults=faults_report,
            stage_wall_s=self._stage)
        logs = self._logs
        self._result = EpisodeResult(
            scenario=scenario, metrics=metrics, times_s=logs.times, robot_poses=logs.poses,
            estimated_poses=logs.est, estimated_covs=logs.est_cov,
            target_states=logs.targets, reference_positions=logs.refs,
            role_switches=tuple(self._acc.role_switches))
        return self._result

    def _release(self) -> None:
        """Stop what the episode started: the planner it built (path workers), the cameras."""
        planner, owned = self._planner, self._owns_planner
        camera, self._camera = self._camera, None
        self._owns_planner = False
        try:
            if owned and hasattr(planner, "close"):
                planner.close()
        finally:
            if camera is not None:
                camera.close()

    def close(self) -> None:
        """Stop the path workers of a planner the episode built, release the cameras.

        Idempotent; the views (:attr:`world`, :attr:`belief`, ...) and :meth:`result`
        stay readable.
        """
        self._release()

    def __enter__(self) -> Episode:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def run_episode(
    scenario: Scenario,
    *,
    progress: Callable[[float], None] | None = None,
    recorders: Sequence[Recorder] = (),
    path_workers: int = 1,
    planner: Planner | PlannerFactory | None = None,
    belief: TeamBelief | BeliefFactory | None = None,
) -> EpisodeResult:
    """Run ``scenario`` for ``scenario.duration_s`` of simulated time.

    Parameters
    ----------
    scenario : a scenario; what it leaves open is drawn from its seed.
    progress : called with the simulated time after every planning step.
    recorders : each gets a :class:`StepSnapshot` every planning step and the
        live world at every control tick.
    path_workers : processes for JET's path solves (1: this one); a speed setting,
        the metrics are the same (:mod:`jet_mj.planning.path_pool`).
    planner, belief : as for :class:`Episode`.
    """
    with Episode(scenario, planner=planner, belief=belief, recorders=recorders,
                 path_workers=path_workers) as episode:
        episode.reset()
        while not episode.done:
            episode.step()
            if progress is not None:
                progress(episode.t_s)
        return episode.result()
