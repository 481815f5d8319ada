"""A PettingZoo ParallelEnv: one agent per robot."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from jet_mj.envs.action import ActionParams, hold_actions
from jet_mj.envs.driver import EpisodeDriver, checked_render_mode, env_config
from jet_mj.envs.observation import ObservationParams, Observer, agent_space, team_space
from jet_mj.envs.reward import RewardWeights
from jet_mj.envs.team import SEED_BOUND
from jet_mj.scenario import Scenario


class TeamParallelEnv(ParallelEnv):
    """One episode of a jet-mj scenario with one agent, ``robot_i``, per robot.

    Parameters are those of :class:`~jet_mj.envs.team.TeamEnv`.

    Notes
    -----
    Each agent's action is ``Box(-1, 1, (2,), float32)``, its target point in
    normalised arena coordinates (:mod:`jet_mj.envs.action`); an agent left out
    of the actions holds its normalised position (its own estimate). Its
    observation is what the team knows (:func:`~jet_mj.envs.observation.agent_space`).
    Every agent gets the team reward. At the episode's end every agent is
    truncated (none terminates) and :attr:`agents` empties. ``reset(seed=s)``
    runs the episode of root seed ``s``; ``reset()`` draws the next one.
    """

    metadata = {"name": "jet_mj_team_v0", "render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, scenario: str | Scenario = "paper-multi", *,
                 overrides: Sequence[str] = (), duration_s: float | None = None,
                 observation: ObservationParams | None = None,
                 reward: RewardWeights | None = None,
                 action: ActionParams | None = None, render_mode: str | None = None,
                 render_size: tuple[int, int] = (640, 360)) -> None:
        self.render_mode = checked_render_mode(render_mode, self.metadata["render_modes"])
        config = env_config(scenario, overrides=overrides, duration_s=duration_s,
                            observation=observation, reward=reward, action=action,
                            render_size=render_size)
        observation, reward = config.observation, config.reward
        self._driver = EpisodeDriver(config)
        n = self._driver.n_robots
        self.metadata = {**self.metadata, "render_fps": self._driver.fps}
        self.possible_agents = [f"robot_{i}" for i in range(n)]
        self.agents: list[str] = []
        self.reward_weights = reward
        # One space object per agent, the same at every call (each can be seeded alone).
        self._obs_spaces = {a: agent_space(n, observation) for a in self.possible_agents}
        self._act_spaces = {a: spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
                            for a in self.possible_agents}
        self._team_space = team_space(n, observation)
        self._rng = np.random.default_rng()

    def observation_space(self, agent: str) -> spaces.Space:
        """The agent's observation space."""
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        """The agent's action space."""
        return self._act_spaces[agent]

    @property
    def episode(self) -> Any:
        """The :class:`~jet_mj.episode.Episode` behind the env (read it, do not step it)."""
        return self._driver.episode

    def _observations(self, team: dict[str, np.ndarray]) -> dict[str, dict[str, np.ndarray]]:
        return {agent: Observer.agent(team, i) for i, agent in enumerate(self.possible_agents)
                if agent in self.agents}

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
        """Start an episode; every agent's observation at t = 0, and infos."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        root = int(seed) if seed is not None else int(self._rng.integers(SEED_BOUND))
        team = self._driver.reset(root)
        self.agents = list(self.possible_agents)
        return self._observations(team), {a: {"seed": root, "t_s": 0.0} for a in self.agents}

    def _hold(self, i: int) -> np.ndarray:
        """The action that keeps robot ``i`` where it believes it is."""
        xy = self.episode.belief.robot_poses()[i, :2]
        return hold_actions(self._driver.scenario, xy, self._driver.config.action)[0]

    def step(self, actions: dict[str, np.ndarray]) -> tuple[dict, dict, dict, dict, dict]:
        """One planning step with every agent's target point."""
        if not self.agents:
            raise RuntimeError("TeamParallelEnv: the episode is over; reset() starts another")
        a = np.stack([np.asarray(actions[agent], dtype=float).reshape(2) if agent in actions
                      else self._hold(i) for i, agent in enumerate(self.possible_agents)])
        team, events, done, info = self._driver.step(a)
        obs = self._observations(team)
        reward = events.reward(self.reward_weights)
        rewards = dict.fromkeys(self.agents, reward)
        terminations = dict.fromkeys(self.agents, False)
        truncations = dict.fromkeys(self.agents, done)
        infos = {agent: dict(info) for agent in self.agents}
        if done:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def render(self) -> np.ndarray | None:
        """The frame now (``rgb_array``), or None without a render mode."""
        if self.render_mode is None:
            return None
        return self._driver.render()

    def state(self) -> np.ndarray:
        """The team observation flattened (the centralised critic's input)."""
        team = self._driver.observe()
        return spaces.flatten(self._team_space, team).astype(np.float32)

    def close(self) -> None:
        """Release the renderer and the episode; closing twice is allowed."""
        self._driver.close()
