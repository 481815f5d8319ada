"""One episode: physics, OI motion, planning and control, step by step.

The loop runs at three rates (all multiples of the MuJoCo step):

- every ``planner.dt_s`` (10 Hz): OI velocity commands are drawn; every
  camera scans from its robot's true pose; position fixes that are due and
  the detections are fused (:class:`~jet_mj.belief.team_belief.TeamBelief`);
  the planner is asked for references, given the estimates only;
- every ``physics.control_dt_s`` (50 Hz): the trajectory tracker turns each
  robot's reference and *estimated* pose into wheel-speed commands, and the
  localisers integrate the measured (noisy) wheel speeds;
- every ``physics.sim_dt_s`` (500 Hz): ``mj_step``.

Randomness: the root seed's :class:`numpy.random.SeedSequence` is split into
named child streams (:data:`STREAMS`), so adding a consumer to one stream
never shifts the numbers another one draws.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from controllers import DiffDriveLimits, KanayamaTracker, unicycle_to_wheels
from controllers.collision_guard import CollisionGuard, GuardParams
from jet_mj.belief.localization import measure_position_fix
from jet_mj.belief.team_belief import Measurement, TeamBelief, localization_params
from jet_mj.faults import ActiveFaults, FaultSchedule, world_scenario
from jet_mj.metrics import SCHEMA_VERSION, WALL_STAGES, EpisodeMetrics, RoleSwitch
from jet_mj.planning import registry
from jet_mj.planning.base import Plan, Planner, PlanningInfo, TrackInfo
from jet_mj.record.snapshot import DetectionRecord, Recorder, StepSnapshot
from jet_mj.scenario import Scenario, resolve
from jet_mj.sensing.camera import Camera
from jet_mj.targets import TargetDriver
from jet_mj.world import World

# Append new streams at the end: each stream is a child of the root seed by position.
STREAMS = ("scenario", "targets", "sensing", "localization", "planner", "faults")


def spawn_rngs(seed: int) -> dict[str, np.random.Generator]:
    """One independent generator per named stream, from the root ``seed``."""
    children = np.random.SeedSequence(seed).spawn(len(STREAMS))
    return {name: np.random.default_rng(child) for name, child in
            zip(STREAMS, children, strict=True)}


def make_planner(scenario: Scenario, *, path_workers: int = 1) -> Planner:
    """The planner the scenario's spec names (:func:`jet_mj.planning.registry.make_planner`)."""
    return registry.make_planner(scenario, path_workers=path_workers)


def _track_infos(belief: TeamBelief) -> tuple[TrackInfo, ...]:
    """The confirmed tracks as the planner and the recorders see them."""
    return tuple(TrackInfo(id=t.id, mean=t.mean, cov=t.cov)
                 for t in belief.tracks.confirmed_tracks)


def _snapshot(world: World, belief: TeamBelief, plan: Plan, detections: list,
              tracking_error_m: np.ndarray, active_faults: tuple[str, ...] = ()
              ) -> StepSnapshot:
    """The recorders' view of this planning step."""
    est = belief.robot_poses()
    records = []
    for d in detections:
        c, s = np.cos(est[d.robot, 2]), np.sin(est[d.robot, 2])
        xy = est[d.robot, :2] + np.array([[c, -s], [s, c]]) @ d.z_rel_m
        records.append(DetectionRecord(robot=d.robot, xy_m=xy, source=d.source))
    return StepSnapshot(
        t_s=world.time_s, robot_poses_true=world.robot_poses(), robot_poses_est=est,
        robot_covs=belief.robot_covs(),
        target_states_true=np.hstack([world.target_positions(), world.target_velocities()]),
        tracks=_track_infos(belief),
        untracked=belief.untracked.mixture, untracked_scale=belief.untracked.mixture_scale,
        expected_untracked=belief.expected_untracked, references=plan.references,
        roles=plan.roles, nbv_goals=plan.nbv_goals, assignment=dict(plan.assignment),
        detections=tuple(records), tracking_error_m=np.asarray(tracking_error_m),
        stats=dict(plan.stats), active_faults=tuple(active_faults))


def initial_estimates(scenario: Scenario, true_poses: np.ndarray,
                      rng: np.random.Generator) -> np.ndarray:
    """Start estimates: the true poses plus a draw from the EKF's initial covariance."""
    p0 = localization_params(scenario).initial_cov
    return true_poses + rng.multivariate_normal(np.zeros(3), p0, size=len(true_poses))


def planning_info(belief: TeamBelief, t_s: float, new_track: bool,
                  faults: ActiveFaults | None = None) -> PlanningInfo:
    """What the planner may use at ``t_s``: the team's estimates, never the truth.

    ``faults`` adds what the team is told about its own faults: which robots
    can move, and which solvers must fail.
    """
    told = {}
    if faults is not None:
        told = {"forced_solver_failures": faults.forced_solver_failures}
        if not faults.motors.all():
            told["robot_active"] = tuple(bool(a) for a in faults.motors)
    return PlanningInfo(**told,
        t_s=t_s, robot_poses=belief.robot_poses(), robot_covs=belief.robot_covs(),
        tracks=_track_infos(belief), untracked=belief.untracked.mixture,
        untracked_scale=belief.untracked.mixture_scale,
        expected_untracked=belief.expected_untracked, new_track=new_track,
        detector=belief.detector, scenario=belief.scenario,
        wheel_speeds_rad_s=belief.wheel_speeds_rad_s.copy())


def _apply_target_faults(world: World, driver: TargetDriver, schedule: FaultSchedule,
                         active: ActiveFaults) -> None:
    """Move extra OIs in or out, and command the OIs with any burst applied.

    The driver draws exactly what it would without faults; a burst multiplies
    the OI's drawn velocity (then reflected at walls for the faster speed),
    and parked extra OIs are held still.
    """
    enter, leave = schedule.changes(active)
    for j in leave:
        world.place_target(j, schedule.parking_state(j))
    for j in enter:
        others = np.delete(world.target_positions(), j, axis=0)[
            np.delete(active.present, j)]
        world.place_target(j, schedule.entry_state(world.robot_poses()[:, :2], others))
    if not active.moves_targets:
        driver.drive(world)
        return
    xy = world.target_positions()
    v = driver.next_velocities(xy, world.target_velocities())
    v = driver.reflect(xy, v * active.speed_factor[:, None])
    v[~active.present] = 0.0
    world.set_target_velocity_commands(v)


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


def run_episode(
    scenario: Scenario,
    *,
    progress: Callable[[float], None] | None = None,
    recorders: Sequence[Recorder] = (),
    path_workers: int = 1,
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
    """
    rngs = spawn_rngs(scenario.seed)
    scenario = resolve(scenario, rngs["scenario"])
    robot_poses0 = np.asarray(scenario.robots.poses, dtype=float).reshape(-1, 3)
    target_states0 = np.asarray(scenario.targets.states, dtype=float).reshape(-1, 4)
    schedule = FaultSchedule(scenario, rngs["faults"]) if scenario.faults else None
    # The physics holds the extra OIs of extra_targets; the team is not told of them.
    physical = world_scenario(scenario, schedule) if schedule is not None else scenario
    target_states0 = np.asarray(physical.targets.states, dtype=float).reshape(-1, 4)
    world = World.from_scenario(physical, robot_poses0, target_states0)
    driver = TargetDriver.from_scenario(scenario, rngs["targets"],
                                        initial_velocities=target_states0[:, 2:])
    if schedule is not None:
        for f in scenario.faults:
            if f.kind == "target_burst":
                world.set_target_speed_limit(f.target, f.factor * scenario.targets.max_speed_m_s)
        for j in range(schedule.m, schedule.m_total):
            world.place_target(j, schedule.parking_state(j))
    camera = Camera.from_config(world, scenario.sensor)
    corrupt_cov = camera.noise.covariance(np.array([1.0, 0.0]))
    rng_sense, rng_loc = rngs["sensing"], rngs["localization"]
    belief = TeamBelief(scenario, camera.detector, initial_poses=initial_estimates(
        scenario, robot_poses0, rng_loc))
    planner = make_planner(scenario, path_workers=path_workers)
    limits = DiffDriveLimits.from_robots_config(scenario.robots)
    tracker = KanayamaTracker()
    guard = CollisionGuard(
        GuardParams(clearance_m=scenario.robots.guard_clearance_m,
                    braking_distance_m=scenario.robots.guard_braking_distance_m,
                    enabled=scenario.robots.collision_guard),
        robot_radius_m=scenario.robots.footprint_radius_m, max_speed_m_s=limits.max_speed_m_s)
    loc = belief.localization_params

    dt = scenario.planner.dt_s
    control_dt = scenario.physics.control_dt_s
    sims_per_control = int(round(control_dt / scenario.physics.sim_dt_s))
    controls_per_step = int(round(dt / control_dt))
    n_steps = int(round(scenario.duration_s / dt))
    n, m = world.n_robots, world.n_targets
    acc = EpisodeMetrics(n_robots=n, n_targets=m, dt_s=dt, horizon_s=scenario.planner.horizon_s,
                         initially_tracked=scenario.targets.initially_tracked)
    for track in belief.tracks.confirmed_tracks:
        acc.confirmed(0.0, track.id, track.position_mean(), world.target_positions())

    times = np.zeros(n_steps + 1)
    poses_log = np.zeros((n_steps + 1, n, 3))
    est_log = np.zeros((n_steps + 1, n, 3))
    est_cov_log = np.zeros((n_steps + 1, n, 3, 3))
    targets_log = np.zeros((n_steps + 1, m, 4))
    ref_log = np.zeros((n_steps + 1, n, 2))

    def log(k: int, refs_xy: np.ndarray) -> None:
        times[k] = world.time_s
        poses_log[k] = world.robot_poses()
        est_log[k] = belief.robot_poses()
        est_cov_log[k] = belief.robot_covs()
        targets_log[k] = np.hstack([world.target_positions(), world.target_velocities()])
        ref_log[k] = refs_xy

    plan = None
    clock = time.perf_counter
    stage = dict.fromkeys(WALL_STAGES[:-1], 0.0)  # wall seconds per stage (metrics)
    wall_start = clock()
    for k in range(n_steps):
        t_step = round(k * dt, 9)  # 4.8, not 4.800000000000001, in the metrics
        fa = schedule.at(t_step) if schedule is not None else None
        if fa is not None:
            _apply_target_faults(world, driver, schedule, fa)
        else:
            driver.drive(world)
        truth_xy = world.target_positions()

        # Sensing and estimation, at the true state of this instant.
        tic = clock()
        detections, _ = camera.sense(rng_sense)
        stage["sensing"] += clock() - tic
        if fa is not None and not fa.sensing.all():  # sensor dropout: those scans are lost
            for d in detections:
                if not fa.sensing[d.robot]:
                    schedule.count("sensor_dropout", "detections_dropped", 1, t_s=t_step,
                                   robots=np.arange(n) == d.robot)
            detections = [d for d in detections if fa.sensing[d.robot]]
        acc.sensing([d.source for d in detections])
        acc.horizon_step(k, {(d.robot, d.source) for d in detections})
        tic = clock()
        if belief.fix_due(t_step):
            fixes = np.array([measure_position_fix(xy, loc, rng_loc)
                              for xy in world.robot_poses()[:, :2]])
            if fa is None:
                belief.update_fixes(fixes)
            else:
                for i in np.flatnonzero(~fa.fixes):
                    schedule.count("fix_loss", "fixes_dropped", 1, t_s=t_step,
                                   robots=np.arange(n) == i)
                belief.update_fixes(schedule.corrupt_fixes(fa, fixes), available=fa.fixes)
        measurements = [Measurement(robot=d.robot, z_rel_m=d.z_rel_m, cov_rel_m2=d.cov_rel_m2)
                        for d in detections]
        if fa is not None:
            measurements += [Measurement(robot=i, z_rel_m=z, cov_rel_m2=r) for i, z, r in
                             schedule.corrupt_detections(fa, corrupt_cov)]
        step = belief.update(t_step, measurements,
                             sensing=None if fa is None else fa.sensing)
        stage["estimation"] += clock() - tic
        acc.belief(step.untracked_ms, belief.untracked.n_components)
        for event in step.confirmed:
            acc.confirmed(t_step, event.track_id, event.position_mean_m, truth_xy)
        for lost in step.lost:
            acc.lost(t_step, lost.track_id)
        confirmed = belief.tracks.confirmed_tracks
        acc.tracks([t.id for t in confirmed],
                   np.array([t.position_mean() for t in confirmed]).reshape(-1, 2),
                   np.array([t.position_cov() for t in confirmed]).reshape(-1, 2, 2), truth_xy)
        err_pose = belief.robot_poses() - world.robot_poses()
        err_pose[:, 2] = (err_pose[:, 2] + np.pi) % (2 * np.pi) - np.pi
        acc.localization(err_pose, belief.robot_covs())
        if fa is not None:
            schedule.localization_error(t_step, np.hypot(err_pose[:, 0], err_pose[:, 1]))

        oi_means = np.array([t.mean for t in confirmed]).reshape(-1, 4)
        plan_start = time.perf_counter()
        forced_before = planner.summary().get("forced_failures", 0) if fa else 0
        previous = plan.assignment if plan is not None else None
        plan = planner.plan(planning_info(belief, t_step, new_track=bool(step.confirmed),
                                          faults=fa))
        plan_s = time.perf_counter() - plan_start
        stage["planning"] += plan_s
        acc.plan(t_step, plan.assignment, 1e3 * plan_s, plan.stats, plan.roles)
        acc.unassigned([t.id for t in confirmed], plan.assignment)
        if fa is not None:
            schedule.count("solver_failure", "forced_failures", int(
                planner.summary().get("forced_failures", 0) - forced_before), t_s=t_step)
            schedule.reassignment(t_step, previous, plan.assignment, {t.id for t in confirmed})

        for c in range(controls_per_step):
            t_ctrl = t_step + c * control_dt
            tic = clock()
            ref_states = np.stack([ref.sample(t_ctrl) for ref in plan.references])
            err = np.hypot(*(world.robot_poses()[:, :2] - ref_states[:, :2]).T)
            stage["control"] += clock() - tic
            if c == 0:
                log(k, ref_states[:, :2])
                if recorders:
                    tic = clock()
                    snap = _snapshot(world, belief, plan, detections, err,
                                     fa.labels if fa is not None else ())
                    for rec in recorders:
                        rec.log_step(snap)
                    stage["recorders"] += clock() - tic
            acc.control_tick(err)
            # The controller acts on what the robot believes about itself, and the guard
            # on where the team believes its members and the tracked OIs are.
            tic = clock()
            est = belief.robot_poses()
            oi_xy = oi_means[:, :2] + (t_ctrl - t_step) * oi_means[:, 2:]
            if not scenario.targets.solid:  # nothing to brake for
                oi_xy = oi_xy[:0]
            vw, slowed = guard.command(est, tracker.command(est, ref_states), oi_xy,
                                       np.full(len(oi_xy), scenario.targets.radius_m))
            wheels = unicycle_to_wheels(vw[:, 0], vw[:, 1], limits)
            if fa is not None and not fa.motors.all():  # robot failure: the motors stop
                wheels = np.where(fa.motors[:, None], wheels, 0.0)
            world.set_wheel_commands(wheels)
            tac = clock()
            stage["control"] += tac - tic
            world.step(sims_per_control)
            tic = clock()
            stage["physics"] += tic - tac
            acc.contacts(slowed, *world.body_contacts(), control_dt)
            measured = world.wheel_speeds() + rng_loc.normal(
                0.0, loc.wheel_speed_noise_std_rad_s, size=(n, 2))
            if fa is not None:
                measured = measured + fa.wheel_bias_rad_s  # odometry bias
            tac = clock()
            belief.predict_odometry(measured, control_dt)
            tic = clock()
            stage["estimation"] += tic - tac
            if recorders:
                for rec in recorders:
                    rec.on_tick(world, world.time_s)
                stage["recorders"] += clock() - tic
        if progress is not None:
            progress(world.time_s)
    if hasattr(planner, "close"):  # path workers; on an exception, garbage collection stops them
        planner.close()
    final_refs = np.stack([ref.sample(n_steps * dt)[:2] for ref in plan.references]) \
        if plan is not None else np.zeros((n, 2))
    log(n_steps, final_refs)
    wall = time.perf_counter() - wall_start
    faults_report = []
    if schedule is not None:
        schedule.burst_outcome(acc.oi_events)
        faults_report = schedule.report()

    metrics = acc.finish(
        header={"schema_version": SCHEMA_VERSION, "scenario": scenario.name,
                "seed": scenario.seed, "planner": planner.name, "duration_s": n_steps * dt,
                "n_robots": n, "n_targets": m},
        track_counters=belief.tracks.counters, planner_summary=planner.summary(),
        mujoco_warnings=int(sum(world.warnings().values())), wall_time_s=wall,
        rejected_measurements=belief.rejected_measurements, faults=faults_report,
        stage_wall_s=stage)
    return EpisodeResult(scenario=scenario, metrics=metrics, times_s=times,
                         robot_poses=poses_log, estimated_poses=est_log,
                         estimated_covs=est_cov_log,
                         target_states=targets_log,
                         reference_positions=ref_log,
                         role_switches=tuple(acc.role_switches))
