"""A Gymnasium env for centralised control of the whole team."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from jet_mj.envs.action import ActionParams
from jet_mj.envs.driver import EpisodeDriver, checked_render_mode, env_config
from jet_mj.envs.observation import ObservationParams, team_space
from jet_mj.envs.reward import RewardWeights
from jet_mj.scenario import Scenario

SEED_BOUND = 2**31  # episode seeds drawn by an unseeded reset lie in [0, SEED_BOUND)


class TeamEnv(gymnasium.Env):
    """One episode of a jet-mj scenario, one planning step (``planner.dt_s``) per step.

    Parameters
    ----------
    scenario : a bundled scenario name, a TOML path or a :class:`Scenario`.
    overrides : ``KEY=VALUE`` scenario overrides (``jet-mj run --set``).
    duration_s : episode length, s (default: the scenario's); the episode is
        truncated there (it never terminates).
    observation : the observation's fixed sizes (:mod:`jet_mj.envs.observation`).
    reward : the reward's weights (:mod:`jet_mj.envs.reward`).
    action : how a target point becomes a reference (:mod:`jet_mj.envs.action`).
    render_mode : ``None`` or ``"rgb_array"`` (frames of the video renderer).
    render_size : (width, height) of a frame, pixels.

    Notes
    -----
    Action: ``Box(-1, 1, (n, 2), float32)``, each robot's target point in
    normalised arena coordinates. Observation: the team's ``Dict``
    (:func:`~jet_mj.envs.observation.team_space`). Seeding: ``reset(seed=s)``
    runs the episode of root seed ``s`` (the start states and random streams of
    ``jet-mj run --seed s``); ``reset()`` draws the next root seed from the
    env's ``np_random``. Identical seeds and actions give identical rollouts.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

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
        self.action_space = spaces.Box(-1.0, 1.0, shape=(n, 2), dtype=np.float32)
        self.observation_space = team_space(n, observation)
        self.reward_weights = reward

    @property
    def episode(self) -> Any:
        """The :class:`~jet_mj.episode.Episode` behind the env (read it, do not step it)."""
        return self._driver.episode

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start an episode; returns the team observation at t = 0 and ``{"seed": root}``."""
        super().reset(seed=seed)
        root = int(seed) if seed is not None else int(self.np_random.integers(SEED_BOUND))
        obs = self._driver.reset(root)
        return obs, {"seed": root, "t_s": 0.0}

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool,
                                                dict[str, Any]]:
        """One planning step; the reward is the team's (:mod:`jet_mj.envs.reward`)."""
        obs, events, done, info = self._driver.step(action)
        return obs, events.reward(self.reward_weights), False, done, info

    def render(self) -> np.ndarray | None:
        """The frame now (``rgb_array``), or None without a render mode."""
        if self.render_mode is None:
            return None
        return self._driver.render()

    def close(self) -> None:
        """Release the renderer and the episode; closing twice is allowed."""
        self._driver.close()
