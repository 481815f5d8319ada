"""Gymnasium and PettingZoo front ends of an :class:`~jet_mj.episode.Episode`.

- :class:`~jet_mj.envs.team.TeamEnv`, a :class:`gymnasium.Env` for centralised
  control of the whole team, registered as ``jet_mj/PaperMulti-v0`` and
  ``jet_mj/PaperSingle-v0`` when this package is imported;
- :class:`~jet_mj.envs.parallel.TeamParallelEnv`, a PettingZoo
  :class:`~pettingzoo.ParallelEnv` with one agent per robot.

Both step one planning step (``planner.dt_s``) at a time; the action is a target
point per robot (:mod:`jet_mj.envs.action`), the observation what the team
knows (:mod:`jet_mj.envs.observation`), the reward a weighted count of events
(:mod:`jet_mj.envs.reward`). They need the ``envs`` extra
(``pip install "jet-mj[envs]"``). docs/testbed.md describes them.
"""

from __future__ import annotations

try:
    import gymnasium
    import pettingzoo  # noqa: F401
except ImportError as exc:  # pragma: no cover - exercised without the extra
    raise ImportError(
        f"jet_mj.envs needs Gymnasium and PettingZoo ({exc.name} is missing): "
        'pip install "jet-mj[envs]"') from exc

from jet_mj.envs.action import ActionParams, point_references
from jet_mj.envs.observation import ObservationParams
from jet_mj.envs.parallel import TeamParallelEnv
from jet_mj.envs.reward import RewardWeights
from jet_mj.envs.team import TeamEnv

ENV_IDS = {"jet_mj/PaperMulti-v0": "paper-multi", "jet_mj/PaperSingle-v0": "paper-single"}

for _env_id, _scenario in ENV_IDS.items():
    if _env_id not in gymnasium.registry:
        gymnasium.register(_env_id, entry_point="jet_mj.envs.team:TeamEnv",
                           kwargs={"scenario": _scenario})

__all__ = ["ENV_IDS", "ActionParams", "ObservationParams", "RewardWeights", "TeamEnv",
           "TeamParallelEnv", "point_references"]
