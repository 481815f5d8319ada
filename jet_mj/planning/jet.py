"""JET, Algorithm 1 of the paper, as a :class:`~jet_mj.planning.base.Planner`.

Every ``dt`` the episode has already updated the beliefs (line 5) and the
track set (lines 6-7). Then :meth:`JetPlanner.plan`:

1. if ``t`` is a multiple of ``T`` (``t >= t0 + T``), starts a new horizon,
   ``t0 = t`` (line 9); ``t0`` is only ever reset there;
2. if a horizon started or a new OI was confirmed (line 8), solves the
   assignment (line 10, :func:`~jet_mj.planning.assignment.assign`, Hungarian
   with dummy columns, edges only inside each robot's reachable set) and the
   Next-Best-View problem (line 11, :class:`~jet_mj.planning.nbv.NBVSolver`)
   for the terminal instant ``t0 + T``, after the feasibility check of every
   assigned pair;
3. for every robot solves the low-level path OCP from its estimated pose to
   its NBV point at ``t0 + T`` (line 13, :class:`~jet_mj.planning.path.PathOptimizer`,
   warm-started, re-solved every ``dt``).

A robot whose pair fails the feasibility check (the paper's Sec. VI) switches
to the hybrid behaviour: pure pursuit of its OI, ignoring exploration, until
the check passes at a later NBV solve. Solver failures fall back inside the
solvers (previous solution, then a straight line) and are counted.

``greedy-nbv`` is the same planner with ``T = dt``: the myopic limit the
paper discusses (NBV and assignment every step, no look-ahead).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from controllers import DiffDriveLimits, Reference
from jet_mj.motion_model import ConstantVelocityModel
from jet_mj.planning.assignment import CostKind, assign, predict_tracks
from jet_mj.planning.base import Plan, PlanningInfo, stay_reference
from jet_mj.planning.nbv import NBVParams, NBVProblem, NBVSolution, NBVSolver
from jet_mj.planning.path import PathOptimizer, PathParams, PathStats
from jet_mj.planning.path_pool import PathSolverPool
from jet_mj.planning.pursuit import PursuitParams, pursuit_reference
from jet_mj.planning.reachability import reachable_disc, reachable_discs
from jet_mj.scenario import Scenario
from jet_mj.sensing.detector import DetectionModel

_EPS_S = 1e-9


@dataclass(frozen=True, kw_only=True)
class JetParams:
    """Parameters of the JET planner beyond the scenario's ``[planner]`` section.

    Attributes
    ----------
    assignment_cost : ``euclidean`` (the paper) or ``detection`` (-ln of the
        best achievable detection probability, which accounts for robot and
        OI uncertainty).
    path : the low-level OCP's parameters. Paths use at most 90 % of the wheel
        rate limit, so the tracker keeps authority to correct errors (planned at
        the limit, the controller RMSE in paper-multi was 0.2 m).
    nbv_speed_fraction : the NBV's reachable sets assume this fraction of the top
        speed, so the path OCP, which may use all of it, can still reach the NBV
        point after the robot has lagged its reference or the plan was re-solved
        mid-horizon (measured: at 1.0, a third of the path solves found their goal
        out of reach).
    startup_s : the robots start at rest and need this long to reach top speed
        (0.34 s to 95 % of 1 m/s measured in MuJoCo, models/diff_drive/README.md);
        the first horizon's reachable sets are computed for ``T - startup_s``.
    pursuit_lead_s : a pursuing robot aims where its OI will be this much later, s.
    pursuit_standoff_m : and stops this far short of it (centre to centre), m: the
        footprints (0.2 m + 0.15 m) plus a margin, the baselines' chase distance too.
    keepout_margin_m : paths keep the robot's footprint this far from every nearby
        tracked OI's body (predicted mean), m; negative disables the keep-out, and so
        do OIs that are not solid (``targets.solid = false``).
    """

    assignment_cost: CostKind = "euclidean"
    path: PathParams = field(default_factory=lambda: PathParams(wheel_speed_fraction=0.9))
    nbv_speed_fraction: float = 0.85
    startup_s: float = 0.4
    pursuit_lead_s: float = 0.5
    pursuit_standoff_m: float = 0.5
    keepout_margin_m: float = 0.05


class JetPlanner:
    """Algorithm 1: assignment + NBV every ``T`` or on detection, a path OCP every ``dt``.

    Parameters
    ----------
    scenario : the resolved scenario.
    greedy : ``True`` runs ``greedy-nbv`` (``T = dt``).
    params : planner parameters; without them, the defaults with the scenario's
        ``planner.assignment_cost``.
    path_workers : processes for the robots' path solves (this one included); 1
        solves them in turn here. More changes the wall time, never a plan
        (:mod:`jet_mj.planning.path_pool`). Call :meth:`close` when done.
    """

    def __init__(self, scenario: Scenario, *, greedy: bool = False,
                 params: JetParams | None = None, path_workers: int = 1) -> None:
        if isinstance(path_workers, bool) or not isinstance(path_workers, int) \
                or path_workers < 1:
            raise ValueError(f"path_workers = {path_workers!r}: must be an integer >= 1")
        self.name = "greedy-nbv" if greedy else "jet"
        self.scenario = scenario
        self.params = params or JetParams(assignment_cost=scenario.planner.assignment_cost)
        pc = scenario.planner
        self.dt_s = pc.dt_s
        self.horizon_s = pc.dt_s if greedy else pc.horizon_s
        self.limits = DiffDriveLimits.from_robots_config(scenario.robots)
        self.detector = DetectionModel.from_config(scenario.sensor)
        self.model = ConstantVelocityModel.from_scenario(scenario)
        # After pruning a robot rarely keeps more than 64 terms; larger counts get
        # their own (cached) NLP, a power of two.
        # The NBV plans at 1 - alpha + margin (constraint tightening), below 1.
        self.nbv = NBVSolver(self.detector, NBVParams.from_config(
            pc, min_terms=64, alpha=pc.alpha - min(pc.chance_margin, 0.5 * pc.alpha)))
        n = scenario.robots.count
        # Every NBV shape the team's mixture can reach, built now rather than when a
        # robot's term count first crosses a power of two: the mixture holds at most
        # ``untracked_max_components`` primaries, each with up to three mirror
        # images (one per nearby wall and the corner), so 4x the cap bounds it
        # (paper-multi: 64, 128 and 256 slots, 29 MB, 0.6 s). Larger counts (a
        # component wider than the arena) still get their NLP when they occur.
        self.nbv.prebuild(n, len(scenario.obstacles),
                          4 * scenario.estimation.untracked_max_components)
        path_params = replace(self.params.path, solver=pc.path_solver)
        if pc.path_accel_limit_m_s2 > 0:
            path_params = replace(path_params, wheel_accel_max_rad_s2=(
                pc.path_accel_limit_m_s2 / self.limits.wheel_radius_m))
        if pc.path_lateral_accel_limit_m_s2 > 0:
            path_params = replace(path_params,
                                  lateral_accel_max_m_s2=pc.path_lateral_accel_limit_m_s2)
        # Serial: every robot's optimiser is here. Pooled: they are spread over processes.
        self.path_pool: PathSolverPool | None = None
        self.paths: list[PathOptimizer] = []
        if path_workers > 1 and n > 1:
            self.path_pool = PathSolverPool(path_params, self.limits, self.detector,
                                            n_robots=n, workers=path_workers)
        else:
            self.paths = [PathOptimizer(path_params, self.limits, self.detector)
                          for _ in range(n)]
        self._pursue = PursuitParams(stop_distance_m=self.params.pursuit_standoff_m)
        self._t0: float | None = None
        self._nbv: NBVSolution | None = None
        self._track_of_robot: tuple[int, ...] = (-1,) * n
        self._active: tuple[bool, ...] = (True,) * n  # robot_active at the last NBV solve
        self._nbv_forced = 0
        self._counts = {"nbv_solves": 0, "nbv_failures": 0, "hybrid_fallbacks": 0,
                        "infeasible_pairs": 0, "unreachable_tracks": 0}

    # -- the two levels ---------------------------------------------------------

    def _solve_high_level(self, info: PlanningInfo, time_left_s: float) -> NBVSolution:
        s = self.scenario
        poses = np.asarray(info.robot_poses, dtype=float)
        frac = self.params.nbv_speed_fraction
        reach_s = time_left_s
        if self._nbv is None:  # first solve: the team is at rest
            reach_s = max(time_left_s - self.params.startup_s, 0.0)
        # A heading-dependent camera needs discs that allow every terminal heading.
        discs = reachable_discs(poses, reach_s,
                                max_speed_m_s=frac * self.limits.max_speed_m_s,
                                max_turn_rate_rad_s=frac * self.limits.max_turn_rate_rad_s,
                                any_heading=not self.nbv.invariant)
        active = info.active_mask()
        # A failed robot reaches only where it is (radius 0: the NBV fixes it there).
        discs = tuple(d if active[i] else reachable_disc(poses[i], 0.0, max_speed_m_s=1.0,
                                                         max_turn_rate_rad_s=1.0,
                                                         any_heading=not self.nbv.invariant)
                      for i, d in enumerate(discs))
        targets = predict_tracks(info.tracks, self.model, time_left_s)
        assignment = assign(discs, targets, cost=self.params.assignment_cost,
                            detector=self.detector, robot_covs=info.robot_covs,
                            active=active)
        previous = None if self._nbv is None else self._nbv.goals
        diffusion = s.estimation.untracked_diffusion_m2_s
        problem = NBVProblem(
            discs=discs, robot_covs=info.robot_covs, bounds=s.arena.bounds,
            obstacles=s.obstacles, targets=targets, assignment=assignment,
            untracked=info.untracked, untracked_scale=info.untracked_scale,
            process_cov=diffusion * time_left_s * np.eye(2), previous_goals=previous)
        forced = "nbv" in info.forced_solver_failures
        solution = self.nbv.solve(problem, force_failure=forced)
        self._nbv_forced += int(forced)
        self._counts["nbv_solves"] += 1
        self._counts["nbv_failures"] += int(not solution.success)
        self._counts["infeasible_pairs"] += len(solution.infeasible_pairs)
        self._counts["unreachable_tracks"] += len(assignment.unreachable)
        self._track_of_robot = assignment.track_of_robot
        return solution

    def _keepout(self, info: PlanningInfo) -> np.ndarray | None:
        """(k, 5) keep-out discs for the paths: every tracked OI's mean and velocity, m."""
        margin = self.params.keepout_margin_m
        if margin < 0 or not info.tracks or not self.scenario.targets.solid:
            return None
        radius = (self.scenario.robots.footprint_radius_m + self.scenario.targets.radius_m
                  + margin)
        return np.array([[*t.mean[:4], radius] for t in info.tracks], dtype=float)

    def plan(self, info: PlanningInfo) -> Plan:
        """One planning step of Algorithm 1 (lines 8-15)."""
        t = float(info.t_s)
        stats: dict[str, float] = {}
        new_horizon = self._t0 is None or t >= self._t0 + self.horizon_s - _EPS_S
        if new_horizon:
            self._t0 = t
        time_left = self._t0 + self.horizon_s - t
        active = tuple(bool(a) for a in info.active_mask())
        if new_horizon or info.new_track or self._nbv is None or active != self._active:
            self._active = active  # a robot failed or recovered: re-assign now
            tic = time.perf_counter()
            self._nbv = self._solve_high_level(info, time_left)
            stats["nbv_ms"] = 1e3 * (time.perf_counter() - tic)
            if self._nbv.pair_slack:
                stats["constraint_slack_min"] = float(min(self._nbv.pair_slack.values()))
        sol = self._nbv
        by_id = {t_.id: t_ for t_ in info.tracks}
        keepout = self._keepout(info)

        tic = time.perf_counter()
        refs: dict[int, Reference] = {}
        roles: dict[int, str] = {}
        requests: dict[int, dict] = {}
        poses = np.asarray(info.robot_poses, dtype=float)
        covs_xy = np.asarray(info.robot_covs)[:, :2, :2]  # converted once per step, not per robot
        wheels = info.wheel_speeds_rad_s
        for i, pose in enumerate(poses):
            if not active[i]:
                refs[i] = stay_reference(pose, t)
                roles[i] = "failed"
                continue
            tid = self._track_of_robot[i]
            if sol.roles[i] == "pursuit" and tid in by_id:
                # Hybrid behaviour: chase the OI, ignore exploration.
                mean = by_id[tid].mean
                goal = mean[:2] + self.params.pursuit_lead_s * mean[2:]
                refs[i] = pursuit_reference(pose, goal, t0_s=t, duration_s=time_left,
                                            limits=self.limits, params=self._pursue,
                                            dt_out_s=self.dt_s)
                roles[i] = f"pursuit {tid}"
                self._counts["hybrid_fallbacks"] += 1
                continue
            # An NBV point the robot can no longer reach (it was blocked, or lagged its
            # reference) is left to the path OCP: it ends at the closest reachable point
            # and keeps the goal fixed, so the warm start survives (status "retargeted").
            requests[i] = dict(
                t0_s=t, start_pose=pose, start_cov_xy=covs_xy[i],
                goal_xy=sol.goals[i], time_to_go_s=time_left, mixture=info.untracked,
                mixture_scale=info.untracked_scale, dt_out_s=self.dt_s,
                arena_bounds_m=self.scenario.arena.bounds,
                force_failure="path" in info.forced_solver_failures, keepout=keepout,
                start_wheel_rates_rad_s=None if wheels is None else wheels[i])
            roles[i] = f"tracking {tid}" if tid >= 0 else "exploring"
        if self.path_pool is not None:
            paths = self.path_pool.solve(requests)
        else:
            paths = {i: self.paths[i].solve(**kwargs) for i, kwargs in requests.items()}
        path_failures = sum(p.status.startswith("fallback") for p in paths.values())
        refs.update({i: p.reference for i, p in paths.items()})
        stats["path_ms"] = 1e3 * (time.perf_counter() - tic)
        stats["path_failures"] = float(path_failures)
        stats["time_left_s"] = time_left
        assignment = {i: int(tid) for i, tid in enumerate(self._track_of_robot) if tid >= 0}
        n = len(poses)
        return Plan(references=tuple(refs[i] for i in range(n)),
                    roles=tuple(roles[i] for i in range(n)), nbv_goals=sol.goals.copy(),
                    assignment=assignment, stats=stats)

    def path_stats(self) -> list[PathStats]:
        """Each robot's path counters, wherever its optimiser lives."""
        if self.path_pool is None:
            return [p.stats for p in self.paths]
        return [self.path_pool.stats(i) for i in range(self.scenario.robots.count)]

    def close(self) -> None:
        """Stop the path workers, if any (the planner cannot plan afterwards)."""
        if self.path_pool is not None:
            self.path_pool.close()

    def summary(self) -> dict[str, float]:
        """Solver and fallback counters over the episode."""
        path_stats = self.path_stats()
        path_solves = sum(p.solves for p in path_stats)
        path_failures = sum(p.failures for p in path_stats)
        return {
            "solver_solves": float(self._counts["nbv_solves"] + path_solves),
            "solver_failures": float(self._counts["nbv_failures"] + path_failures),
            "hybrid_fallbacks": float(self._counts["hybrid_fallbacks"]),
            "infeasible_pairs": float(self._counts["infeasible_pairs"]),
            "goal_retargets": float(sum(p.retargeted for p in path_stats)),
            "keepout_dropped": float(sum(p.keepout_dropped for p in path_stats)),
            "limits_dropped": float(sum(p.limits_dropped for p in path_stats)),
            "path_solves": float(path_solves),
            "path_rti_steps": float(sum(p.rti_steps for p in path_stats)),
            "path_rti_fallbacks": float(sum(p.rti_fallbacks for p in path_stats)),
            "forced_failures": float(self._nbv_forced
                                     + sum(p.forced_failures for p in path_stats)),
        }
