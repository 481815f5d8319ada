"""The episode behind both envs: actions in, observation, reward and frames out."""

from __future__ import annotations

import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from jet_mj.envs.action import ActionParams, action_plan
from jet_mj.envs.observation import ObservationParams, Observer
from jet_mj.envs.reward import EventCounter, RewardWeights, StepEvents
from jet_mj.episode import Episode
from jet_mj.planning.base import Plan, PlanningInfo
from jet_mj.record.snapshot import StepSnapshot
from jet_mj.record.video import VideoParams, VideoRecorder
from jet_mj.scenario import Scenario, load_scenario


class PolicyPlanner:
    """The planner of an env's episode: it turns the policy's actions into the step's plan.

    The env sets :attr:`actions` before each step; :meth:`plan` is then called by
    the episode after the step's sensing and estimation, so the references start
    from the freshest pose estimates, as a planner's do.

    Parameters
    ----------
    params : how a target point becomes a reference.
    """

    name = "policy"

    def __init__(self, params: ActionParams) -> None:
        self.params = params
        self.actions: np.ndarray | None = None

    def plan(self, info: PlanningInfo) -> Plan:
        """The straight-line references to the target points of :attr:`actions`."""
        if self.actions is None:
            raise RuntimeError("PolicyPlanner: no actions for this step")
        actions, self.actions = self.actions, None
        return action_plan(info.scenario, info.robot_poses, actions, info.t_s, self.params)

    def summary(self) -> dict[str, float]:
        """No solver: nothing to count."""
        return {}


@dataclass(frozen=True, kw_only=True)
class EnvConfig:
    """What an env runs.

    Attributes
    ----------
    scenario : a bundled scenario name, a TOML path or a :class:`Scenario`.
    overrides : ``KEY=VALUE`` scenario overrides (as ``jet-mj run --set``).
    duration_s : episode length, s (default: the scenario's).
    observation : the observation's fixed sizes.
    reward : the reward's weights.
    action : how a target point becomes a reference.
    render_size : (width, height) of ``rgb_array`` frames, pixels (even).
    """

    scenario: str | Scenario = "paper-multi"
    overrides: Sequence[str] = ()
    duration_s: float | None = None
    observation: ObservationParams = ObservationParams()
    reward: RewardWeights = RewardWeights()
    action: ActionParams = ActionParams()
    render_size: tuple[int, int] = (640, 360)

    def load(self) -> Scenario:
        """The scenario with the overrides and the duration applied."""
        extra = [] if self.duration_s is None else [f"duration_s={float(self.duration_s)!r}"]
        if isinstance(self.scenario, Scenario):
            if self.overrides or extra:
                raise ValueError("EnvConfig: overrides and duration_s need a scenario name "
                                 "or path, not a Scenario (use dataclasses.replace)")
            return self.scenario
        return load_scenario(self.scenario, [*self.overrides, *extra])


def checked_render_mode(render_mode: str | None, modes: Sequence[str]) -> str | None:
    """``render_mode`` when it is one of ``modes`` or None; raises ``ValueError`` otherwise."""
    if render_mode is not None and render_mode not in modes:
        raise ValueError(f"render_mode = {render_mode!r}: choose from {list(modes)} or None")
    return render_mode


def env_config(scenario: str | Scenario, *, overrides: Sequence[str] = (),
               duration_s: float | None = None, observation: ObservationParams | None = None,
               reward: RewardWeights | None = None, action: ActionParams | None = None,
               render_size: tuple[int, int] = (640, 360)) -> EnvConfig:
    """The :class:`EnvConfig` of an env's constructor arguments (None: the defaults)."""
    return EnvConfig(scenario=scenario, overrides=tuple(overrides), duration_s=duration_s,
                     observation=observation or ObservationParams(),
                     reward=reward or RewardWeights(), action=action or ActionParams(),
                     render_size=render_size)


class EpisodeDriver:
    """An :class:`~jet_mj.episode.Episode` driven by target-point actions.

    Parameters
    ----------
    config : the scenario, sizes, weights and frame size.
    """

    def __init__(self, config: EnvConfig) -> None:
        self.config = config
        scenario = config.load()
        self.n_robots = scenario.robots.count
        self.observer = Observer(scenario, config.observation)
        control_dt = scenario.physics.control_dt_s
        self.counter = EventCounter(scenario.planner.horizon_steps, control_dt)
        self.planner = PolicyPlanner(config.action)
        self.episode = Episode(scenario, planner=self.planner, recorders=(self.counter,))
        self.fps = int(round(1.0 / scenario.planner.dt_s))
        self._video: VideoRecorder | None = None
        self._snap: StepSnapshot | None = None

    @property
    def scenario(self) -> Scenario:
        """The resolved scenario of the current episode."""
        return self.episode.scenario

    def reset(self, seed: int) -> dict[str, np.ndarray]:
        """Start the episode of root seed ``seed``; its team observation at t = 0."""
        self._close_video()
        self._snap = self.episode.reset(seed=seed)
        self.counter.reset()
        self.counter.start(self._snap)
        return self.observe()

    def observe(self) -> dict[str, np.ndarray]:
        """The team observation now."""
        return self.observer.team(self.episode.belief, self.episode.t_s)

    def step(self, actions: np.ndarray) -> tuple[dict[str, np.ndarray], StepEvents, bool,
                                                 dict[str, Any]]:
        """One planning step towards the target points of ``actions`` (n, 2) in [-1, 1].

        Returns
        -------
        (team observation after the step, the step's events, whether the episode
        is over, info). ``info`` holds the events, ``t_s``, and at the end the
        episode's ``metrics`` (:mod:`jet_mj.metrics`).
        """
        ep = self.episode
        a = np.asarray(actions, dtype=float).reshape(self.n_robots, 2)
        if not np.all(np.isfinite(a)):
            raise ValueError("actions: must be finite")
        self.planner.actions = a
        self._snap = ep.step()
        events = self.counter.count(self._snap)
        if self._video is not None:
            self._video.log_step(self._snap)
        info: dict[str, Any] = {"t_s": ep.t_s, "checks_met": events.checks_met,
                                "discoveries": events.discoveries, "losses": events.losses,
                                "contact_s": events.contact_s}
        if ep.done:
            info["metrics"] = ep.result().metrics
        return self.observe(), events, ep.done, info

    def render(self) -> np.ndarray:
        """The overhead frame now through the video renderer, (H, W, 3) uint8."""
        if self._video is None:
            width, height = self.config.render_size
            self._video = VideoRecorder(
                Path(tempfile.gettempdir()) / "jet-mj-env-frames.mp4", self.scenario,
                VideoParams(width=width, height=height, render_thread=False, progress=False,
                            heatmap_every=1), announce=False)
            if self._snap is not None and self._snap.roles:  # t = 0 has no plan to draw
                self._video.log_step(self._snap)
        return self._video.render_frame(self.episode.world)

    def _close_video(self) -> None:
        video, self._video = self._video, None
        if video is not None:
            video.abort()

    def close(self) -> None:
        """Release the renderer and the episode (idempotent)."""
        try:
            self._close_video()
        finally:
            self.episode.close()
