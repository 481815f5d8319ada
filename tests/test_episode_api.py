"""jet_mj.Episode: the loop as an object, stepped to the end the same as run_episode."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import jet_mj
from jet_mj.episode import Episode, default_belief, make_planner, run_episode, spawn_rngs
from jet_mj.fault_injection import FaultInjector, ScheduledFaults
from jet_mj.planning.base import Plan, stay_reference
from jet_mj.record.snapshot import StepSnapshot
from jet_mj.scenario import load_scenario, resolve


def _paper_multi(duration: float = 2.0, *extra: str):
    return load_scenario("paper-multi", [f"duration_s={duration}", "seed=0", *extra])


def _faults_demo_compressed():
    """faults-demo with every fault five times sooner and shorter: all kinds within 12 s."""
    s = load_scenario("faults-demo", ["duration_s=12.0", "seed=0"])
    faults = tuple(dataclasses.replace(f, start_s=f.start_s / 5, duration_s=f.duration_s / 5)
                   for f in s.faults)
    return dataclasses.replace(s, faults=faults)


def _stepped(scenario, **kwargs):
    with Episode(scenario, **kwargs) as ep:
        ep.reset()
        while not ep.done:
            ep.step()
        return ep.result()


@pytest.mark.parametrize("make", [lambda: _paper_multi(3.0), _faults_demo_compressed],
                         ids=["paper-multi", "faults-demo"])
def test_stepping_an_episode_to_the_end_is_run_episode(make) -> None:
    scenario = make()
    stepped = _stepped(scenario)
    ran = run_episode(scenario)
    assert stepped.metrics["digest"] == ran.metrics["digest"]
    for name in ("times_s", "robot_poses", "estimated_poses", "estimated_covs",
                 "target_states", "reference_positions"):
        assert np.array_equal(getattr(stepped, name), getattr(ran, name)), name
    assert stepped.role_switches == ran.role_switches


def test_every_fault_kind_acts_in_the_compressed_faults_demo() -> None:
    scenario = _faults_demo_compressed()
    with Episode(scenario) as ep:
        ep.reset()
        assert isinstance(ep.faults, ScheduledFaults)
        labels = set()
        while not ep.done:
            labels.update(label.split(" ")[0] for label in ep.step().active_faults)
        faults = ep.result().metrics["faults"]
    assert labels == {f.kind for f in scenario.faults}
    assert all(entry["active_steps"] > 0 for entry in faults)


def test_reset_step_done_result() -> None:
    scenario = _paper_multi(0.5)
    seen: list[StepSnapshot] = []
    ep = Episode(scenario, observers=[seen.append])
    assert not ep.done and ep.t_s == 0.0
    with pytest.raises(RuntimeError, match="reset"):
        ep.step()
    with pytest.raises(RuntimeError, match="reset"):
        _ = ep.world
    first = ep.reset()
    assert first.t_s == 0.0 and first.references == () and first.assignment == {}
    assert first.robot_poses_true.shape == (scenario.robots.count, 3)
    assert ep.n_steps == 5 and ep.step_index == 0 and ep.world.time_s == 0.0
    with pytest.raises(RuntimeError, match="result"):
        ep.result()
    snaps = []
    while not ep.done:
        snaps.append(ep.step())
        assert ep.t_s == pytest.approx(ep.step_index * ep.dt_s)
    assert [s.t_s for s in snaps] == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4])
    assert len(seen) == len(snaps) and all(  # the observers got each step's snapshot
        a is b for a, b in zip(seen, snaps, strict=True))
    assert all(len(s.references) == scenario.robots.count for s in snaps)
    with pytest.raises(RuntimeError, match="done"):
        ep.step()
    result = ep.result()
    assert result is ep.result() and result.metrics["duration_s"] == pytest.approx(0.5)
    ep.close()
    ep.close()  # idempotent
    # A second reset starts the same episode over; another seed, another one.
    again = ep.reset()
    assert np.array_equal(again.robot_poses_true, first.robot_poses_true)
    while not ep.done:
        ep.step()
    assert ep.result().metrics["digest"] == result.metrics["digest"]
    other = ep.reset(seed=1)
    assert ep.scenario.seed == 1
    assert not np.array_equal(other.target_states_true, first.target_states_true)
    ep.close()


def test_the_package_exports_episode() -> None:
    assert jet_mj.Episode is Episode and jet_mj.run_episode is run_episode
    assert isinstance(Episode(_paper_multi()).faults, FaultInjector)


class _CountingPlanner:
    """A planner passed in: counts the calls of the scenario's planner it wraps."""

    def __init__(self, planner) -> None:
        self.inner, self.calls, self.closed = planner, 0, False
        self.name = planner.name

    def plan(self, info):
        self.calls += 1
        return self.inner.plan(info)

    def summary(self):
        return self.inner.summary()

    def close(self):
        self.closed = True


def test_injected_planner_and_belief_are_the_ones_used() -> None:
    scenario = _paper_multi(0.5, 'planner.name="placeholder"')
    made = []

    def belief(s, detector, poses):
        made.append(default_belief(s, detector, poses))
        return made[-1]

    planner = _CountingPlanner(make_planner(resolve(scenario, spawn_rngs(0)["scenario"])))
    with Episode(scenario, planner=planner, belief=belief) as ep:
        ep.reset()
        assert ep.planner is planner and ep.belief is made[0]
        while not ep.done:
            ep.step()
        injected = ep.result()
    assert planner.calls == 5
    assert not planner.closed  # a planner passed as an object is the caller's to close
    assert injected.metrics["digest"] == run_episode(scenario).metrics["digest"]


def test_a_given_plan_replaces_the_planner_for_its_step() -> None:
    scenario = _paper_multi(0.3, 'planner.name="placeholder"')
    factory_calls = []

    def factory(s):
        factory_calls.append(_CountingPlanner(make_planner(s)))
        return factory_calls[-1]

    with Episode(scenario, planner=factory) as ep:
        ep.reset()
        planner = factory_calls[0]
        ep.step()
        assert planner.calls == 1
        poses = ep.world.robot_poses()
        hold = Plan(references=tuple(stay_reference(p, ep.t_s) for p in poses),
                    roles=("hold",) * len(poses))
        snap = ep.step(hold)
        assert planner.calls == 1 and snap.roles == hold.roles and ep.last_plan is hold
        with pytest.raises(ValueError, match="references"):
            ep.step(Plan(references=hold.references[:1], roles=("hold",)))
    assert planner.closed  # one the episode built is closed with it


def test_path_workers_stop_when_the_episode_fails() -> None:
    scenario = _paper_multi(1.0)
    with pytest.raises(RuntimeError, match="boom"):
        with Episode(scenario, path_workers=2) as ep:
            ep.reset()
            procs = list(ep.planner.path_pool.processes)
            assert procs and all(p.poll() is None for p in procs)
            ep.step()
            raise RuntimeError("boom")
    assert all(p.poll() is not None for p in procs)


def test_run_episode_stops_path_workers_when_a_recorder_fails() -> None:
    procs = []

    class Failing:
        def log_step(self, snapshot: StepSnapshot) -> None:
            raise RuntimeError("recorder failed")

        def on_tick(self, world, t_s: float) -> None: ...

    def planner(s):
        p = make_planner(s, path_workers=2)
        procs.extend(p.path_pool.processes)
        return p

    with pytest.raises(RuntimeError, match="recorder failed"):
        run_episode(_paper_multi(1.0), recorders=[Failing()], planner=planner)
    assert procs and all(p.poll() is not None for p in procs)
