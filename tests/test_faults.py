"""Fault injection ([[faults]]): one seeded episode per kind, asserting its documented outcome.

Every episode is short (5-12 s simulated) and small (1-3 robots, 6-8 m arena).
The outcomes asserted here are the ones README.md ("Fault injection") states.
"""

from __future__ import annotations

import copy
import math
import tomllib
from typing import Any

import numpy as np
import pytest

from jet_mj.belief.team_belief import Measurement, TeamBelief
from jet_mj.episode import STREAMS, EpisodeResult, run_episode, spawn_rngs
from jet_mj.faults import FaultSchedule
from jet_mj.metrics import deterministic_part
from jet_mj.record.snapshot import StepSnapshot
from jet_mj.scenario import (
    Scenario,
    ScenarioError,
    bundled_scenarios,
    dump_scenario,
    load_scenario,
    resolve,
    scenario_from_dict,
)
from jet_mj.sensing.detector import DetectionModel


class _Keep:
    """A recorder that keeps every snapshot."""

    def __init__(self) -> None:
        self.snaps: list[StepSnapshot] = []

    def log_step(self, snapshot: StepSnapshot) -> None:
        self.snaps.append(snapshot)

    def on_tick(self, world: Any, t_s: float) -> None:
        pass

    def close(self) -> None:
        pass

    def abort(self) -> None:
        pass


def _run(table: dict[str, Any]) -> tuple[EpisodeResult, list[StepSnapshot]]:
    rec = _Keep()
    res = run_episode(scenario_from_dict(table), recorders=[rec])
    return res, rec.snaps


def _window(snaps: list[StepSnapshot], start_s: float, end_s: float) -> list[StepSnapshot]:
    return [s for s in snaps if start_s - 1e-9 <= s.t_s < end_s - 1e-9]


# One robot following one OI that starts tracked, in an 8 m arena.
ONE_ROBOT: dict[str, Any] = {
    "name": "fault-test", "seed": 0, "duration_s": 10.0, "arena": {"size_m": [8.0, 8.0]},
    "robots": {"count": 1, "poses": [[-2.0, 0.0, 0.0]]},
    "targets": {"count": 1, "states": [[-1.0, 0.0, 0.2, 0.1]], "initially_tracked": True},
}
THREE_ROBOTS: dict[str, Any] = {
    "name": "fault-test", "seed": 0, "duration_s": 6.0, "arena": {"size_m": [8.0, 8.0]},
    "robots": {"count": 3, "poses": [[-2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [2.0, -2.0, 3.14]]},
    "targets": {"count": 1, "states": [[-1.0, 0.0, 0.2, 0.1]], "initially_tracked": True},
}


def _with(base: dict[str, Any], *faults: dict[str, Any], **top: Any) -> dict[str, Any]:
    table = copy.deepcopy(base)
    table["faults"] = [dict(f) for f in faults]
    table.update(top)
    return table


# ---------------------------------------------------------------------------
# Schema and schedule (no physics)
# ---------------------------------------------------------------------------


def test_faults_stream_is_appended_last() -> None:
    """Adding the faults stream did not change the draws of the existing ones."""
    assert STREAMS[-1] == "faults"
    old = np.random.SeedSequence(7).spawn(5)
    rngs = spawn_rngs(7)
    for name, child in zip(STREAMS[:5], old, strict=True):
        assert rngs[name].random() == np.random.default_rng(child).random()


def test_faults_round_trip_through_the_resolved_toml() -> None:
    table = _with(THREE_ROBOTS,
                  {"kind": "sensor_dropout", "robot": 1, "start_s": 1.0, "duration_s": 2.0},
                  {"kind": "odometry_bias", "robot": 0, "start_s": 0.5, "duration_s": 1.0,
                   "bias_rad_s": [0.5, -0.5]},
                  {"kind": "target_burst", "target": 0, "factor": 2.5, "start_s": 3.0,
                   "duration_s": 1.0})
    resolved = resolve(scenario_from_dict(table), np.random.default_rng(0))
    again = scenario_from_dict(tomllib.loads(dump_scenario(resolved)))
    assert again == resolved
    assert len(again.faults) == 3


@pytest.mark.parametrize(("fault", "needle"), [
    ({"kind": "robot_failure", "robot": -1}, "faults[0].robot = -1"),
    ({"kind": "robot_failure", "robot": 3}, "faults[0].robot = 3"),
    ({"kind": "target_burst", "target": 1, "factor": 2.0}, "faults[0].target = 1"),
    ({"kind": "sensor_dropout", "robot": 0, "target": 0}, "faults[0].target = 0"),
    ({"kind": "solver_failure", "solver": "lqr"}, "faults[0].solver = 'lqr'"),
    ({"kind": "odometry_bias", "robot": 0}, "faults[0].bias_rad_s"),
    ({"kind": "extra_targets", "count": 0}, "faults[0].count = 0"),
])
def test_malformed_faults_name_the_field(fault: dict[str, Any], needle: str) -> None:
    with pytest.raises(ScenarioError, match=None) as err:
        scenario_from_dict(_with(THREE_ROBOTS, {"start_s": 1.0, "duration_s": 1.0, **fault}))
    assert needle in str(err.value)
    assert "\n" not in str(err.value)


def test_schedule_windows_are_half_open() -> None:
    s = scenario_from_dict(_with(
        THREE_ROBOTS,
        {"kind": "sensor_dropout", "robot": 1, "start_s": 1.0, "duration_s": 0.5},
        {"kind": "fix_loss", "robot": -1, "start_s": 1.2, "duration_s": 1.0},
        {"kind": "solver_failure", "solver": "nbv", "start_s": 0.0, "duration_s": 1.0}))
    sched = FaultSchedule(s, np.random.default_rng(0))
    a = sched.at(0.9)
    assert a.sensing.all() and a.fixes.all() and a.forced_solver_failures == {"nbv"}
    b = sched.at(1.0)
    assert b.sensing.tolist() == [True, False, True] and b.fixes.all()
    assert not b.forced_solver_failures
    c = sched.at(1.4)
    assert not c.sensing[1] and not c.fixes.any()
    d = sched.at(1.5)
    assert d.sensing.all() and not d.fixes.any()
    assert sched.counters[0]["active_steps"] == 2  # 1.0 and 1.4 of the calls above
    assert [len(x.labels) for x in (a, b, c, d)] == [1, 1, 2, 1]


# ---------------------------------------------------------------------------
# The input gate (no physics)
# ---------------------------------------------------------------------------


def _belief() -> TeamBelief:
    s = resolve(scenario_from_dict(copy.deepcopy(THREE_ROBOTS)), np.random.default_rng(0))
    return TeamBelief(s, DetectionModel.from_config(s.sensor))


def test_gate_rejects_and_counts_bad_detections_before_any_filter() -> None:
    belief = _belief()
    good_r = 0.01 * np.eye(2)
    tracks_before = [(t.id, t.mean.copy(), t.cov.copy()) for t in belief.tracks.tracks]
    bad = [
        Measurement(robot=0, z_rel_m=np.array([math.nan, 0.5]), cov_rel_m2=good_r),
        Measurement(robot=0, z_rel_m=np.array([0.5, math.inf]), cov_rel_m2=good_r),
        Measurement(robot=1, z_rel_m=np.array([0.5, 0.5]),
                    cov_rel_m2=np.array([[math.nan, 0.0], [0.0, 0.01]])),
        Measurement(robot=1, z_rel_m=np.array([0.5, 0.5]),
                    cov_rel_m2=np.array([[0.01, 0.02], [0.02, 0.01]])),  # not PD
        Measurement(robot=2, z_rel_m=np.array([1e4, 0.0]), cov_rel_m2=good_r),  # out of reach
        Measurement(robot=5, z_rel_m=np.array([0.5, 0.0]), cov_rel_m2=good_r),  # no robot 5
    ]
    step = belief.update(0.1, bad)
    assert belief.rejected_detections == len(bad)
    assert belief.tracks.counters.rejected_nonfinite == 0  # the filters never saw them
    assert not step.confirmed and step.gated_out == 0
    for (tid, _, _), t in zip(tracks_before, belief.tracks.tracks, strict=True):
        assert t.id == tid and np.all(np.isfinite(t.cov))
    fixes = belief.robot_poses()[:, :2].copy()
    fixes[0] = [math.nan, 0.0]
    fixes[1] = [1e5, 0.0]
    before = belief.robot_poses()
    belief.update_fixes(fixes)
    assert belief.rejected_fixes == 2 and belief.rejected_measurements == len(bad) + 2
    assert np.array_equal(belief.robot_poses()[:2], before[:2])
    assert np.all(np.isfinite(belief.robot_covs()))


# ---------------------------------------------------------------------------
# One seeded episode per kind
# ---------------------------------------------------------------------------


def test_sensor_dropout_covariance_grows_track_returns_to_untracked_and_is_refound() -> None:
    start, end = 3.0, 7.0
    res, snaps = _run(_with(ONE_ROBOT, {"kind": "sensor_dropout", "robot": 0,
                                        "start_s": start, "duration_s": end - start}))
    window = _window(snaps, start, end)
    assert all(not s.detections for s in window)  # robot 0 saw nothing
    # While the track lives in the window its covariance grows at every step.
    alive = [s for s in window if s.tracks]
    traces = [float(np.trace(s.tracks[0].cov[:2, :2])) for s in alive]
    assert len(traces) >= 10 and np.all(np.diff(traces) > 0)
    # It is lost inside the window and handed back to the untracked belief: the
    # expected number of untracked OIs goes up by one and the belief gains mass there.
    k = next(i for i, s in enumerate(snaps) if s.t_s >= start and not s.tracks)
    before, after = snaps[k - 1], snaps[k]
    assert start <= after.t_s < end
    lost_xy = before.tracks[0].mean[:2]
    assert after.expected_untracked == pytest.approx(before.expected_untracked + 1.0)
    density = [s.untracked_scale * float(s.untracked.pdf(lost_xy[None])[0])
               for s in (before, after)]
    assert density[1] > 2.0 * density[0]
    m = res.metrics
    assert m["track_losses"] == 1
    assert m["faults"][0]["detections_dropped"] > 0
    assert m["faults"][0]["active_steps"] == 40
    # After the window the OI is found again through the untracked belief.
    assert any(s.tracks for s in snaps if s.t_s >= end)
    assert m["tracked_at_end"] == [True]


@pytest.mark.parametrize("planner", ["jet", "lawnmower"])
def test_robot_failure_stops_the_robot_and_its_track_is_reassigned(planner: str) -> None:
    start = 3.0
    horizon = THREE_ROBOTS.get("planner", {}).get("horizon_s", 2.0)
    # A fault-free run is identical up to the fault: fail the robot serving the track then.
    _, free = _run(_with(THREE_ROBOTS, planner={"name": planner}))
    serving = free[int(round(start / 0.1)) - 1].assignment
    assert serving, "no track is served at the fault's start: pick another scenario"
    robot = min(serving)
    res, snaps = _run(_with(THREE_ROBOTS, {"kind": "robot_failure", "robot": robot,
                                           "start_s": start, "duration_s": 10.0},
                            planner={"name": planner}))
    fault = res.metrics["faults"][0]
    # The robot was serving the only track when it failed; another robot has it within T.
    assert snaps[int(round(start / 0.1)) - 1].assignment.get(robot) is not None
    assert fault["tracks_orphaned"] == 1 and fault["tracks_reassigned"] == 1
    assert fault["reassign_delay_s_max"] <= horizon
    window = _window(snaps, start, 10.0)
    assert all(robot not in s.assignment for s in window)
    assert all(s.roles[robot] == "failed" for s in window)
    # Its motors stop: after 0.5 s of braking it does not move (an obstacle).
    k0 = int(round((start + 0.5) / 0.1))
    drift = np.hypot(*(res.robot_poses[k0:, robot, :2] - res.robot_poses[k0, robot, :2]).T)
    assert drift.max() < 0.01


def test_solver_failure_engages_the_fallbacks_and_the_run_finishes() -> None:
    start, end = 2.0, 5.0
    two = copy.deepcopy(THREE_ROBOTS)
    two["robots"] = {"count": 2, "poses": [[-2.0, 0.0, 0.0], [2.0, 2.0, 0.0]]}
    res, snaps = _run(_with(two, {"kind": "solver_failure", "solver": "both",
                                  "start_s": start, "duration_s": end - start},
                            duration_s=7.0))
    window = _window(snaps, start, end)

    def path_robots(s: StepSnapshot) -> int:  # robots that ran a path solve
        return sum(1 for r in s.roles if not r.startswith(("pursuit", "failed")))

    # Every path solve in the window failed (forced) and fell back ...
    assert all(s.stats["path_failures"] == path_robots(s) for s in window)
    nbv_solves = sum(1 for s in window if "nbv_ms" in s.stats)
    forced = sum(path_robots(s) for s in window) + nbv_solves
    fault = res.metrics["faults"][0]
    assert nbv_solves >= 1 and fault["forced_failures"] == forced
    assert res.metrics["solver_failures"] >= forced
    # ... the NBV fallback holds the exploring robot's previous goal (not re-optimised) ...
    before = snaps[int(round(start / 0.1)) - 1].nbv_goals[1]
    assert all(np.allclose(s.nbv_goals[1], before, atol=1e-9) for s in window)
    # ... and after the window the solvers succeed again.
    after = [s for s in snaps if s.t_s >= end + 0.5]
    assert any(s.stats["path_failures"] < path_robots(s) for s in after)
    assert np.all(np.isfinite(res.robot_poses))


@pytest.fixture(scope="module")
def fix_loss_run() -> EpisodeResult:
    """The corruption window with every fix lost instead of corrupted."""
    return _run(_with(THREE_ROBOTS, {"kind": "fix_loss", "robot": -1, "start_s": 1.0,
                                     "duration_s": 3.0}, duration_s=5.0))[0]


@pytest.mark.parametrize("mode", ["nan", "inf", "outlier"])
def test_measurement_corruption_is_rejected_counted_and_changes_nothing(
        mode: str, fix_loss_run: EpisodeResult) -> None:
    res, snaps = _run(_with(THREE_ROBOTS, {"kind": "measurement_corruption", "mode": mode,
                                           "channel": "both", "start_s": 1.0,
                                           "duration_s": 3.0}, duration_s=5.0))
    m = res.metrics
    fault = m["faults"][0]
    # One corrupt detection per robot and step (3 x 30), one per robot and due fix (3 x 15).
    assert fault["injected_detections"] == 90 and fault["injected_fixes"] == 45
    assert m["rejected_measurements"] == 90 + 45
    # Nothing non-finite anywhere ...
    assert np.all(np.isfinite(res.estimated_poses)) and np.all(np.isfinite(res.estimated_covs))
    assert all(np.all(np.isfinite(t.cov)) and np.all(np.isfinite(t.mean))
               for s in snaps for t in s.tracks)
    # ... and, since the gate dropped every one, the run is the one in which the same
    # fixes were lost and no corrupt detection was made.
    clean = deterministic_part(fix_loss_run.metrics)
    faulty = deterministic_part(m)
    for key in ("faults", "rejected_measurements", "digest"):
        clean.pop(key, None)
        faulty.pop(key, None)
    assert faulty == clean


def test_target_burst_loses_the_track_and_refinds_it_through_the_untracked_belief() -> None:
    start, end, factor = 2.0, 5.0, 4.0
    table = copy.deepcopy(ONE_ROBOT)
    table["targets"]["states"] = [[-1.0, 0.0, 0.3, 0.2]]
    res, snaps = _run(_with(table, {"kind": "target_burst", "target": 0,
                                        "factor": factor, "start_s": start,
                                        "duration_s": end - start}))
    # The OI runs at factor x its modelled (capped) speed: 2 m/s, twice the robot's top speed.
    speed = np.hypot(*res.target_states[:, 0, 2:].T)
    k0, k1 = int(round(start / 0.1)) + 2, int(round(end / 0.1))
    assert np.median(speed[k0:k1]) == pytest.approx(factor * 0.5, rel=0.05)
    assert speed[int(round(end / 0.1)) + 3:].max() <= 0.5 + 1e-3
    fault = res.metrics["faults"][0]
    # Seed 0: the track is lost at 4.3 s, during the burst ...
    assert start <= fault["track_lost_s"] < end
    k = int(round(fault["track_lost_s"] / 0.1))
    assert snaps[k].expected_untracked == pytest.approx(snaps[k - 1].expected_untracked + 1)
    # ... and the OI is confirmed again later (5.5 s), tracked at the end.
    assert fault["refound_s"] is not None and fault["refound_s"] > fault["track_lost_s"]
    assert res.metrics["tracked_at_end"] == [True]


def test_extra_targets_more_ois_than_robots_no_crash_time_sharing() -> None:
    start, end = 1.0, 11.0
    table = {"name": "fault-test", "seed": 0, "duration_s": 12.0,
             "arena": {"size_m": [6.0, 6.0]},
             "robots": {"count": 2, "poses": [[-1.5, 0.0, 0.0], [1.5, 0.0, 3.14]]},
             "targets": {"count": 2, "min_robot_distance_m": 1.0},
             "faults": [{"kind": "extra_targets", "count": 2, "start_s": start,
                         "duration_s": end - start}]}
    res, snaps = _run(table)
    m = res.metrics
    assert m["n_robots"] == 2 and m["n_targets"] == 4
    # The extra OIs are outside the arena before and after their window, inside during it.
    inside = np.all(np.abs(res.target_states[:, 2:, :2]) < 3.0, axis=-1)  # (K, 2)
    t = res.times_s
    during = (t >= start + 0.05) & (t < end - 0.05)
    assert inside[during].all() and not inside[(t < start - 0.05) | (t > end + 0.05)].any()
    # More tracks than robots were kept ...
    assert max(len(s.tracks) for s in snaps) > 2
    # ... the excess was counted ...
    expected = sum(0.1 * sum(1 for tr in s.tracks if tr.id not in s.assignment.values())
                   for s in snaps)
    assert m["unassigned_track_seconds"] == pytest.approx(expected, abs=1e-6)
    assert m["unassigned_track_seconds"] > 1.0
    # ... and served by time-sharing: every track was assigned at some step (seed 0).
    ids = {tr.id for s in snaps for tr in s.tracks}
    served = {tid for s in snaps for tid in s.assignment.values()}
    assert len(ids) >= 3 and ids <= served
    assert m["faults"][0]["entered_s"] == start and m["faults"][0]["left_s"] == end


LOCALISATION: dict[str, Any] = {
    "name": "fault-test", "seed": 0, "duration_s": 7.0, "arena": {"size_m": [6.0, 6.0]},
    "robots": {"count": 1, "poses": [[-1.5, 0.0, 0.5]]},
    "targets": {"count": 1, "states": [[2.5, 2.5, 0.0, 0.0]], "deterministic": True},
}


def _localisation_run(fix_loss: bool) -> EpisodeResult:
    # A stopped robot (robot_failure) whose odometry reads 2 rad/s on both wheels.
    faults = [{"kind": "robot_failure", "robot": 0, "start_s": 1.0, "duration_s": 4.0},
              {"kind": "odometry_bias", "robot": 0, "bias_rad_s": [2.0, 2.0],
               "start_s": 1.0, "duration_s": 4.0}]
    if fix_loss:
        faults.append({"kind": "fix_loss", "robot": 0, "start_s": 1.0, "duration_s": 4.0})
    return _run(_with(LOCALISATION, *faults))[0]


def test_fix_loss_and_odometry_bias_drift_is_the_bias_dead_reckoned() -> None:
    res = _localisation_run(fix_loss=True)
    s: Scenario = res.scenario
    fault = {f["kind"]: f for f in res.metrics["faults"]}
    assert fault["fix_loss"]["fixes_dropped"] == 20  # 5 Hz for 4 s
    # Without fixes the position covariance grows at every step of the window ...
    trace = np.trace(res.estimated_covs[:, 0, :2, :2], axis1=1, axis2=2)
    assert np.all(np.diff(trace[10:50]) > 0)  # t = 1.0 ... 4.9 s
    # ... and falls at the first fix after it (t = 5.0 s).
    assert trace[50] < trace[49]
    # The stopped robot's estimate moves by the bias dead-reckoned: r b t along its heading.
    # Wheel-speed noise adds 0.002 m (std) over 3.4 s, so 0.01 m is five standard deviations.
    ka, kb = 15, 49  # 1.5 s (braked) to 4.9 s, the last step before the fix at 5.0 s
    est = res.estimated_poses[kb, 0, :2] - res.estimated_poses[ka, 0, :2]
    true = res.robot_poses[kb, 0, :2] - res.robot_poses[ka, 0, :2]
    drift_m = s.robots.wheel_radius_m * 2.0 * (kb - ka) * 0.1
    assert np.hypot(*(est - true)) == pytest.approx(drift_m, abs=0.01)
    heading = res.estimated_poses[ka, 0, 2]
    assert np.dot(est, [math.cos(heading), math.sin(heading)]) > 0.95 * drift_m
    # With fixes the same bias leaves a smaller error (the EKF pulls it back).
    with_fixes = _localisation_run(fix_loss=False)
    lost = fault["odometry_bias"]["localization_error_max_m"]
    kept = with_fixes.metrics["faults"][1]["localization_error_max_m"]
    assert kept < lost


def test_bundled_faults_demo_lists_and_validates() -> None:
    assert "faults-demo" in bundled_scenarios()
    demo = load_scenario("faults-demo")
    kinds = {f.kind for f in demo.faults}
    assert kinds == {"sensor_dropout", "robot_failure", "solver_failure",
                     "measurement_corruption", "target_burst", "extra_targets", "fix_loss",
                     "odometry_bias"}
