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
MuJoCo, no collision guard or path keep-out for it. Measured (twelfth session,
30 s): seeds 0 to 4 cross 7 to 10 times in 15 horizons, 0.57 per horizon
pooled, and are beyond 0.3 m 27 to 32 % of the time (30 % pooled). With a
diagnostic script outside the project: the robot passes within 0.02 to 0.09 m
of its OI's centre, the horizon detection rates are 0.57 to 0.71 against
1 - alpha = 0.65, and seeds 5 to 9 give 0.60 crossings per horizon and 34 to
47 % beyond 0.3 m.

**Solid bodies (``--set targets.solid=true``): not reproduced, a strict
expected failure.** Everything below is about them; it is why the scenario
models the paper's point bodies.

With solid bodies the first criterion counts distance beyond the 0.4 m
keep-out: the robot may not come closer than that to its OI, so "more than
0.3 m from the path" held at every seed even for a robot riding beside its OI,
and could not fail.

Measured with solid bodies (30 s, 15 horizons per seed; the sessions before
point bodies, when this was the scenario as shipped): on seed 0, 8 crossings (0.53 per
horizon) and a 90th-percentile distance of 0.59 m; on seeds 1 to 9, 0 to 4
crossings (0.00 to 0.27 per horizon; 0 on six of them) and 90th
percentiles of 0.38 to 0.48 m (seeds 5 to 9, and the variants below, measured
with a script outside the project): the robot rides beside its OI at the
keep-out distance and does not leave to explore. Seed 0, the only one the
earlier version of this test ran, is the exception. The keep-out is not
what holds it: with the keep-out off (``JetParams(keepout_margin_m=-1)``)
seeds 0 to 4 cross 0 times and stay closer still (90th percentiles 0.20 to
0.25 m). A horizon of 4 s or a detector std of 0.3 m makes the constraint
infeasible at almost every solve, and the robot pursues (0 to 2
crossings). Study 1 (control authority, ``tests/test_studies.py``) is the
same scenario at three speeds.

What holds the robot (fifth session, seed 1, measured with diagnostic
scripts outside the project that wrap ``JetPlanner.plan`` and
``PathOptimizer.solve``): at every horizon
start from 4 to 26 s the robot is 0.16-0.33 m behind its OI and 0.29-0.37 m
to one side; the NBV puts its goal 0.45-0.50 m *ahead* of the OI's predicted
position (the untracked mass lies ahead), mostly just across its path, 1.14-1.39
m from the robot against a path budget of 1.8 m (0.9 x 1 m/s x 2 s). To get
there the robot must overtake its OI around the 0.4 m keep-out disc, inside
the collision guard's slow-down zone (it starts at a 0.25 m gap, 0.6 m
centre to centre). It never does: at ``t0 + T - dt`` it is 0.58-1.04 m short
of the goal and 0.36-0.47 m from its OI, and 201-215 of the 280 path solves
of seeds 1 to 4 end "retargeted" (goal out of reach), against 76 on seed 0,
the seed that crosses. 9 of the 12 horizon-start goals lie across the
OI's path from the robot, so most plans do cross it; the robot cannot fly
them, and the excursion budget goes into a chase it loses. With the
collision guard off (``robots.collision_guard=false``) the
crossings on seeds 0 to 4 rise from 9 to 28 in 75 horizons (0.37 per
horizon) and the time beyond 0.7 m stays at 2-11 %. The NBV's reachable
disc ignores the detour around the OI's body; the paper's point robots
pass through their OI at no cost.

Ninth session (seed 1 traced; seeds 0 to 4 pooled, 30 s; diagnostic scripts
outside the project). The mechanism is the same, and two further things hold:

- *Where the NBV puts the goal.* The robot's own non-detections sweep the side
  of the OI it rides on, so the unswept mass the NBV wants lies across the OI's
  body. Behind its OI (as from the default start), every goal is 0.45-0.50 m
  ahead of the OI's predicted position; started 1 m *ahead* of the OI (pose
  ``(-2.0, 1.5, -0.46)``), its first goals are 0.42-0.47 m *behind* it. Either
  way each horizon asks for a pass around the body.
- *Why the pass is not flown.* In the horizon from 12 to 14 s the plans need
  0.68-0.90 m/s (length over time left) and the robot makes 0.12-0.40 m/s,
  0.41-0.45 m from its OI (centre to centre): the path hugs the 0.40 m keep-out,
  where the guard allows no speed towards the body (0.35 m of bodies + its 0.05
  m clearance). With the guard off the robot touches its OI (0.35 m) and still
  misses its goal by 0.55-0.82 m at 7 of the 8 traced horizon ends from 12 s.
- *Reachable goals alone do not give the behaviour.* With the NBV barred from
  goals ahead of and across the OI (two small obstacles added to the NBV
  problem in a diagnostic), the robot leads its OI and reaches its goals
  (0.01-0.10 m short at the horizon end, against 0.56-1.02 m), but it does not
  use the slack: its plans are 0.24-1.30 m long against 1.8 m, and the pooled
  figures are 0.45 crossings per horizon and 3.7 % of the time beyond 0.7 m
  (against 0.12 and 2.5 % unchanged).
- *Why it does not use the slack: nothing is left within reach.* The untracked
  density 0.5 m ahead of the OI, on the robot's side, at the horizon starts of
  8, 12, 16 and 20 s (seed 1, default planner), as a share of the prior's
  uniform level (0.7 / 144 m^2): 4-6 % on the OI's path, 6-23 % at 1 m to the
  side, 21-49 % at 1.5 m, 53-97 % at 2 m. The ring sensor (sigma 0.6 m, range
  1.8 m) has swept a swath some 1.5 m wide on each side of the robot's own
  track. At 1 m to the *other* side it is 43-49 %: this is why the goals lie
  across the OI. An excursion to unswept ground, 2 m out and back, needs about
  3.6 m of path in a 2 s horizon, twice what the planner's 0.9 m/s allows.
  So at this scenario's speed and sensor, staying near the OI is what the
  objective asks for, and the test's 10 % beyond 0.7 m is not in reach by
  planning better; it would take a longer horizon or a shorter-ranged sensor.
- Two single knobs, also pooled over seeds 0 to 4: guard clearance 0 gives
  0.35 crossings per horizon and 5.9 % beyond; a keep-out margin of 0.12 m,
  0.13 and 4.9 %.

The paper's wording itself differs from this test's: Sec. V-A says of Fig.
SingleRobot that the robot "stays to the left of the true object
trajectory" (on the prior peak's side), and the "crosses ... approximately
at each time horizon T" sentence is Sec. V-B's, about the robots of study 2.
On seeds 1, 3 and 4 the robot stays on the peak's side 100 % of the time
(seed 2: 91 % on the other side; seed 0: 44 / 51 %). The test keeps the
issue's criterion.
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
