"""paper-single shows the paper's Fig. SingleRobot behaviour (issue 4's acceptance).

The paper (Sec. V-A and V-B): "the robot strays away from the expected OI path
to explore the surrounding area", and "the robotic agent's path crosses the
OI's expected path approximately at each time horizon T". Both are qualitative;
this test makes them checkable with definitions fixed before looking at the
run, not fitted to it:

- *leaves the path*: for at least 10 % of the episode the robot is more than
  0.3 m (half the detector's 0.6 m standard deviation) from the OI's path;
- *crosses about once per horizon*: the number of side changes across the OI's
  path (``oi_path_crossings``, 5 cm hysteresis) per horizon lies in [0.5, 1.5].

The OI moves deterministically (``targets.deterministic``), so its realised
path is its expected path. Measured on the bundled scenario (seed 0, 30 s,
15 horizons): 90th percentile of the distance 0.59 m, 8 crossings (0.53 per
horizon), horizon detection 10 of 14.
"""

from __future__ import annotations

import numpy as np
import pytest

from jet_mj.episode import run_episode
from jet_mj.experiments.studies import oi_path_crossings, point_to_polyline_distance
from jet_mj.scenario import load_scenario


@pytest.mark.slow
def test_paper_single_robot_explores_and_crosses_the_oi_path() -> None:
    result = run_episode(load_scenario("paper-single"))
    robot = result.robot_poses[:, 0, :2]
    oi = result.target_states[:, 0, :2]
    horizons = result.times_s[-1] / result.scenario.planner.horizon_s
    to_path = point_to_polyline_distance(robot, oi)
    crossings = oi_path_crossings(robot, oi)
    summary = (f"p90 distance {np.percentile(to_path, 90):.2f} m, {crossings} crossings in "
               f"{horizons:.0f} horizons")
    assert np.mean(to_path > 0.3) >= 0.10, summary
    assert 0.5 <= crossings / horizons <= 1.5, summary
    assert result.metrics["solver_failures"] == 0, summary
