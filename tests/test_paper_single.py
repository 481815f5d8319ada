"""paper-single and the paper's Fig. SingleRobot behaviour (issue 4's acceptance).

The paper (Sec. V-A and V-B): "the robot strays away from the expected OI path
to explore the surrounding area", and "the robotic agent's path crosses the
OI's expected path approximately at each time horizon T". Both are qualitative;
this test makes them checkable:

- *leaves the path*: for at least 10 % of the time the robot is more than
  0.3 m (half the detector's 0.6 m standard deviation) farther from the OI's
  path than the closest it may come to the OI: 0 for point bodies, and for
  solid ones the keep-out radius (robot footprint + OI radius + the path
  keep-out margin, 0.4 m), i.e. beyond 0.7 m;
- *crosses about once per horizon*: the side changes across the OI's path
  (``oi_path_crossings``, 5 cm hysteresis) per horizon lie in [0.5, 1.5].

Both are pooled over seeds 0 to 4 of the bundled scenario (the OI moves
deterministically, so its realised path is its expected path; the seed moves
the sensing and localisation noise).

**Point bodies, as the paper's (the scenario as shipped, ``targets.solid =
false``): reproduced.** The robot may drive through its OI: no contact in
MuJoCo, no collision guard or path keep-out for it. Over 30 s, seeds 0 to 4
cross 7 to 10 times in 15 horizons (0.57 per horizon pooled) and are beyond
0.3 m 27 to 32 % of the time (30 % pooled); the test prints the per-seed
figures.

**Solid bodies (``--set targets.solid=true``): not reproduced, a strict
expected failure.** The first criterion then counts distance beyond the 0.4 m
keep-out, the closest the robot may come. On seeds 1 to 9 the robot crosses
0 to 4 times in 15 horizons and rides beside its OI at the keep-out distance;
seed 0 (8 crossings) is the exception. The NBV puts each goal across the OI's
body from the robot, where its own non-detections have not swept, so every
horizon asks for a pass around the body inside the collision guard's
slow-down zone, and the robot does not complete it. The NBV's reachable disc
ignores that detour; the paper's point robots pass through their OI at no
cost. docs/studies.md ("paper-single") gives the mechanism in full.

The paper's wording differs from this test's: Sec. V-A says of Fig.
SingleRobot that the robot "stays to the left of the true object
trajectory" (on the prior peak's side), and "crosses ... approximately at
each time horizon T" is Sec. V-B's, about the robots of study 2. The test
keeps the issue's criterion.
"""

from __future__ import annotations

import numpy as np
import pytest

from jet_mj.episode import run_episode
from jet_mj.experiments.studies import oi_path_crossings, point_to_polyline_distance
from jet_mj.planning.jet import JetParams
from jet_mj.scenario import load_scenario

SEEDS = range(5)


def _runs(overrides: list[str]) -> list[dict]:
    out = []
    for seed in SEEDS:
        result = run_episode(load_scenario("paper-single", [f"seed={seed}", *overrides]))
        s = result.scenario
        robot = result.robot_poses[:, 0, :2]
        oi = result.target_states[:, 0, :2]
        closest = (s.robots.footprint_radius_m + s.targets.radius_m
                   + JetParams().keepout_margin_m) if s.targets.solid else 0.0
        out.append({"seed": seed, "to_path": point_to_polyline_distance(robot, oi),
                    "closest_m": closest, "crossings": oi_path_crossings(robot, oi),
                    "horizons": result.times_s[-1] / s.planner.horizon_s,
                    "failures": result.metrics["solver_failures"]})
    for r in out:
        beyond = r["closest_m"] + 0.3
        print(f"seed {r['seed']}: {r['crossings']} crossings in {r['horizons']:.0f} horizons, "
              f"p90 distance {np.percentile(r['to_path'], 90):.2f} m, beyond "
              f"{beyond:.2f} m {np.mean(r['to_path'] > beyond):.0%}")
    return out


@pytest.fixture(scope="module")
def runs() -> list[dict]:
    return _runs([])


@pytest.fixture(scope="module")
def solid_runs() -> list[dict]:
    return _runs(["targets.solid=true"])


def _behaviour(runs: list[dict]) -> tuple[float, float, str]:
    away = np.mean(np.concatenate([r["to_path"] > r["closest_m"] + 0.3 for r in runs]))
    per_horizon = sum(r["crossings"] for r in runs) / sum(r["horizons"] for r in runs)
    summary = (f"time beyond the closest approach + 0.3 m {away:.0%}, "
               f"{per_horizon:.2f} crossings/horizon")
    return away, per_horizon, summary


def test_paper_single_is_the_papers_point_bodies() -> None:
    assert load_scenario("paper-single").targets.solid is False


@pytest.mark.slow
def test_paper_single_solves_without_failures(runs: list[dict],
                                              solid_runs: list[dict]) -> None:
    assert all(r["failures"] == 0 for r in runs + solid_runs), \
        [r["failures"] for r in runs + solid_runs]


@pytest.mark.slow
def test_paper_single_robot_explores_and_crosses_the_oi_path(runs: list[dict]) -> None:
    away, per_horizon, summary = _behaviour(runs)
    assert away >= 0.10, summary
    assert 0.5 <= per_horizon <= 1.5, summary


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=(
    "with solid bodies paper-single does not show Fig. SingleRobot: on seeds 1-9 the robot "
    "rides beside its OI at the keep-out distance (0-4 crossings in 15 horizons); see the "
    "module docstring"))
def test_with_solid_bodies_the_robot_rides_beside_its_oi(solid_runs: list[dict]) -> None:
    away, per_horizon, summary = _behaviour(solid_runs)
    assert away >= 0.10, summary
    assert 0.5 <= per_horizon <= 1.5, summary
