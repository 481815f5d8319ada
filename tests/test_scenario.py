"""Scenario files: loading, validation messages, resolution and round trip."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from jet_mj.scenario import (
    ScenarioError,
    bundled_scenarios,
    dump_scenario,
    load_scenario,
    resolve,
    scenario_from_dict,
)


def test_bundled_scenarios_exist_and_validate() -> None:
    names = set(bundled_scenarios())
    assert {"paper-single", "paper-multi"} <= names
    multi = load_scenario("paper-multi")
    assert (multi.robots.count, multi.targets.count) == (5, 3)
    assert multi.arena.size_m == (12.0, 12.0)
    assert multi.planner.horizon_s == 2.0
    assert multi.planner.alpha == pytest.approx(0.35)  # 1 - alpha = 0.65
    single = load_scenario("paper-single")
    assert single.robots.count == 1 and single.targets.initially_tracked


@pytest.mark.parametrize("name", ["paper-single", "paper-multi"])
def test_resolved_scenario_round_trips_through_toml(name: str) -> None:
    resolved = resolve(load_scenario(name), np.random.default_rng(3))
    again = scenario_from_dict(tomllib.loads(dump_scenario(resolved)))
    assert again == resolved


def test_resolution_is_seeded() -> None:
    s = load_scenario("paper-multi")
    a = resolve(s, np.random.default_rng(1))
    b = resolve(s, np.random.default_rng(1))
    c = resolve(s, np.random.default_rng(2))
    assert a.targets.states == b.targets.states
    assert a.targets.states != c.targets.states


def test_drawn_poses_respect_spacing_and_arena() -> None:
    s = scenario_from_dict({"robots": {"count": 6, "min_spacing_m": 1.5},
                            "targets": {"count": 4}, "obstacles": [
                                {"center_m": [0.0, 0.0], "half_size_m": [1.0, 1.0]}]})
    r = resolve(s, np.random.default_rng(0))
    poses = np.asarray(r.robots.poses)
    d = np.hypot(*(poses[:, None, :2] - poses[None, :, :2]).transpose(2, 0, 1))
    assert np.all(d[np.triu_indices(6, 1)] >= 1.5)
    assert not np.any(r.obstacles[0].contains(poses[:, :2], r.robots.footprint_radius_m))
    states = np.asarray(r.targets.states)
    dist = np.hypot(*(states[:, None, :2] - poses[None, :, :2]).transpose(2, 0, 1))
    assert np.all(dist >= r.targets.min_robot_distance_m)
    speeds = np.hypot(states[:, 2], states[:, 3])
    assert np.all((speeds >= 0.3) & (speeds <= 0.5))


def test_impossible_spacing_is_a_scenario_error() -> None:
    s = scenario_from_dict({"arena": {"size_m": [3.0, 3.0]},
                            "robots": {"count": 9, "min_spacing_m": 2.0}})
    with pytest.raises(ScenarioError, match="robots.min_spacing_m"):
        resolve(s, np.random.default_rng(0), max_tries=2000)


def test_override_changes_one_field() -> None:
    s = load_scenario("paper-multi", ["planner.alpha=0.25", "robots.max_speed_m_s=1.5"])
    assert s.planner.alpha == 0.25 and s.robots.max_speed_m_s == 1.5
    assert s.robots.count == 5


def test_max_wheel_speed_follows_top_speed() -> None:
    s = load_scenario("paper-multi")
    assert s.robots.max_wheel_speed_rad_s == pytest.approx(1.0 / 0.05)


def test_path_acceleration_limits_reach_the_path_ocp() -> None:
    from jet_mj.planning.jet import JetPlanner

    plain = JetPlanner(load_scenario("paper-single"))
    assert plain.paths[0].params.wheel_accel_max_rad_s2 is None
    assert plain.paths[0].params.lateral_accel_max_m_s2 is None
    s = load_scenario("paper-single", ["planner.path_accel_limit_m_s2=2.8",
                                       "planner.path_lateral_accel_limit_m_s2=4"])
    limited = JetPlanner(s).paths[0].params
    assert limited.wheel_accel_max_rad_s2 == pytest.approx(2.8 / 0.05)  # at the rim
    assert limited.lateral_accel_max_m_s2 == 4.0
    for key in ("planner.path_accel_limit_m_s2", "planner.path_lateral_accel_limit_m_s2"):
        with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
            load_scenario("paper-single", [f"{key}=-1"])


@pytest.mark.parametrize("solid", [True, False])
def test_only_solid_targets_get_a_path_keep_out(solid: bool) -> None:
    from jet_mj.planning.base import PlanningInfo, TrackInfo
    from jet_mj.planning.jet import JetPlanner

    planner = JetPlanner(load_scenario("paper-single", [f"targets.solid={str(solid).lower()}"]))
    track = TrackInfo(id=0, mean=np.array([1.0, 2.0, 0.2, 0.0]), cov=0.01 * np.eye(4))
    info = PlanningInfo(t_s=0.0, robot_poses=np.zeros((1, 3)), robot_covs=np.zeros((1, 3, 3)),
                        tracks=(track,))
    keepout = planner._keepout(info)
    if solid:  # footprint 0.2 m + OI radius 0.15 m + the 0.05 m margin
        np.testing.assert_allclose(keepout, [[1.0, 2.0, 0.2, 0.0, 0.4]])
    else:
        assert keepout is None


def test_track_walls_reaches_the_track_filters() -> None:
    """``estimation.track_walls`` gives the tracks the arena shrunk by the OI radius."""
    from jet_mj.belief.team_belief import TeamBelief
    from jet_mj.sensing.detector import DetectionModel

    for flag, box in (("false", None), ("true", (-5.85, 5.85, -5.85, 5.85))):
        s = load_scenario("paper-single", [f"estimation.track_walls={flag}"])
        s = resolve(s, np.random.default_rng(0))
        belief = TeamBelief(s, DetectionModel.from_config(s.sensor))
        assert belief.tracks.params.filter.wall_box_m == box
        (track,) = belief.tracks.tracks  # paper-single's OI starts tracked
        assert track.filter.params.wall_box_m == box
    assert load_scenario("paper-multi").estimation.track_walls is True
    with pytest.raises(ScenarioError, match=r"estimation\.track_walls"):
        load_scenario("paper-multi", ["estimation.track_walls=2"])


def test_assignment_cost_reaches_the_planner() -> None:
    from jet_mj.planning.jet import JetPlanner

    assert JetPlanner(load_scenario("paper-multi")).params.assignment_cost == "euclidean"
    s = load_scenario("paper-multi", ["planner.assignment_cost=detection"])
    assert JetPlanner(s).params.assignment_cost == "detection"
    assert JetPlanner(s, greedy=True).params.assignment_cost == "detection"
    with pytest.raises(ScenarioError, match=r"planner\.assignment_cost = 'distance'"):
        load_scenario("paper-multi", ["planner.assignment_cost=distance"])
