"""jet_mj.envs: the libraries' own checkers, seeding, the reward, frames, a random policy."""

from __future__ import annotations

import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")
pytest.importorskip("pettingzoo")

from gymnasium.utils.env_checker import check_env  # noqa: E402
from pettingzoo.test import parallel_api_test  # noqa: E402

from jet_mj.envs import ENV_IDS, RewardWeights, TeamEnv, TeamParallelEnv  # noqa: E402
from jet_mj.envs.reward import EventCounter, StepEvents  # noqa: E402


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_gymnasium_check_env_passes(env_id: str) -> None:
    env = gymnasium.make(env_id, duration_s=1.0, render_mode="rgb_array")
    try:
        check_env(env.unwrapped)
    finally:
        env.close()


@pytest.mark.parametrize("scenario", sorted(ENV_IDS.values()))
def test_pettingzoo_parallel_api_test_passes(scenario: str) -> None:
    env = TeamParallelEnv(scenario, duration_s=1.0)
    try:
        parallel_api_test(env, num_cycles=100)
    finally:
        env.close()


def _rollout(env: TeamEnv, seed: int, actions: np.ndarray) -> list:
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out.append((obs, reward, terminated, truncated,
                    {k: v for k, v in info.items() if k != "metrics"}))
    return out


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, tuple | list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and np.array_equal(a, b)
    return a == b


def test_same_seed_and_actions_give_identical_rollouts() -> None:
    env = TeamEnv("paper-multi", duration_s=3.0)
    other = TeamEnv("paper-multi", duration_s=3.0)
    try:
        env.action_space.seed(5)
        actions = np.stack([env.action_space.sample() for _ in range(30)])
        first = _rollout(env, 11, actions)
        assert _same(first, _rollout(other, 11, actions))  # another env
        assert _same(first, _rollout(env, 11, actions))  # the same env, reset again
        assert not _same(first, _rollout(env, 12, actions))  # another seed
        assert first[-1][3] is True  # truncated at duration_s
    finally:
        env.close()
        other.close()


def test_parallel_env_rollouts_repeat_for_a_seed() -> None:
    env = TeamParallelEnv("paper-multi", duration_s=1.0)
    try:
        runs = []
        for _ in range(2):
            obs, _ = env.reset(seed=4)
            steps = [obs]
            k = 0
            while env.agents:
                act = {a: np.array([np.sin(k + i), np.cos(k * i)], dtype=np.float32)
                       for i, a in enumerate(env.agents)}
                obs, rew, _, trunc, _ = env.step(act)
                steps.append((obs, rew, trunc))
                k += 1
            runs.append(steps)
        assert k == 10 and _same(runs[0], runs[1])
    finally:
        env.close()


def test_reward_is_the_weighted_count_of_the_step_events() -> None:
    events = StepEvents(checks_met=3, discoveries=2, losses=1, contact_s=0.5)
    assert events.reward(RewardWeights()) == pytest.approx(3 + 2 - 1 - 0.5)
    w = RewardWeights(horizon_check=2.0, discovery=0.0, track_loss=4.0, contact=0.1)
    assert events.reward(w) == pytest.approx(6 - 4 - 0.05)
    with pytest.raises(ValueError, match="RewardWeights.contact"):
        RewardWeights(contact=-1.0)


def test_the_events_are_counted_from_the_snapshots_and_ticks() -> None:
    truth = np.array([[0.0, 0.0, 0.1, 0.0], [5.0, 5.0, 0.0, 0.0]])

    def snap(tracks, sources=()):
        return SimpleNamespace(
            target_states_true=truth, detections=[SimpleNamespace(source=j) for j in sources],
            tracks=[SimpleNamespace(id=i, mean=np.array([x, y, 0.0, 0.0]))
                    for i, x, y in tracks])

    world = SimpleNamespace(body_contacts=lambda: (np.array([True, False]),
                                                   np.array([True, True])))
    counter = EventCounter(horizon_steps=2, control_dt_s=0.02)
    counter.start(snap([]))
    assert counter.count(snap([])) == StepEvents()
    counter.on_tick(world, 0.12)
    assert counter.count(snap([(7, 0.1, 0.0)])) == StepEvents(discoveries=1, contact_s=0.04)
    # k = 2, a horizon instant: track 7 is gone (a loss), track 8 is on OI 0 again (no
    # discovery) and OI 0 is detected (a check met); OI 1 is detected but untracked.
    assert counter.count(snap([(8, 0.2, 0.0)], sources=(0, 1, -1))) == StepEvents(
        checks_met=1, losses=1)
    assert counter.count(snap([(8, 0.2, 0.0), (9, 5.0, 5.1)])) == StepEvents(discoveries=1)


def test_random_policy_runs_20_s_of_paper_multi() -> None:
    env = gymnasium.make("jet_mj/PaperMulti-v0", duration_s=20.0, render_mode="rgb_array")
    try:
        env.action_space.seed(0)
        obs, info = env.reset(seed=0)
        steps, total, terms = 0, 0.0, {"checks_met": 0, "discoveries": 0, "losses": 0,
                                       "contact_s": 0.0}
        truncated = False
        while not truncated:
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            assert obs in env.observation_space and not terminated and np.isfinite(reward)
            for key in terms:
                terms[key] += info[key]
            total += reward
            steps += 1
        assert steps == 200 and info["metrics"]["duration_s"] == pytest.approx(20.0)
        assert total == pytest.approx(StepEvents(**terms).reward(RewardWeights()))
        frame = env.render()
        assert frame.shape == (360, 640, 3) and frame.dtype == np.uint8 and frame.std() > 0
        print(f"random policy, 20 s of paper-multi: reward {total:.2f}, events {terms}, "
              f"tracks confirmed {info['metrics']['tracks_confirmed']}")
    finally:
        env.close()


def test_without_the_extra_the_import_error_says_what_to_install() -> None:
    code = ("import sys; sys.modules['pettingzoo'] = None\n"
            "try:\n    import jet_mj.envs\nexcept ImportError as e:\n    print(e)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True).stdout
    assert "jet-mj[envs]" in out and "pettingzoo" in out, out
