"""The process-wide cache of built NLPs (jet_mj.planning.build_cache).

Sharing built problems between robots and between episodes is a speed change
only, so the checks are of identity: an episode run on a cold cache and again
after another episode has filled it gives the same metrics digest, and the
episodes really did share (the cache counted hits). The keys must separate
what changes the build, here the codegen switch.
"""

from __future__ import annotations

import numpy as np
import pytest

from jet_mj.episode import run_episode
from jet_mj.planning import nbv, path
from jet_mj.planning.build_cache import BuildCache, array_key
from jet_mj.planning.jet import JetPlanner
from jet_mj.scenario import load_scenario


def test_least_recently_used_is_evicted_and_hits_are_counted() -> None:
    cache: BuildCache[str] = BuildCache(size=2)
    built: list[str] = []

    def build(name: str):
        return lambda: built.append(name) or name

    assert cache.get("a", build("a")) == "a"
    assert cache.get("b", build("b")) == "b"
    assert cache.get("a", build("a")) == "a"  # hit: "b" is now the oldest
    cache.get("c", build("c"))
    assert len(cache) == 2 and (cache.hits, cache.builds) == (1, 3)
    cache.get("b", build("b"))  # evicted, so built again
    assert built == ["a", "b", "c", "b"]
    with pytest.raises(ValueError, match="size"):
        BuildCache(size=0)


def test_array_key_is_exact() -> None:
    a = np.array([1.0, 2.0])
    assert array_key(a) == array_key(a.copy())
    assert array_key(a) != array_key(np.nextafter(a, 3.0))
    assert array_key(a) != array_key(a.reshape(2, 1))


def test_robots_share_one_build_and_the_codegen_switch_separates_builds(
        monkeypatch: pytest.MonkeyPatch) -> None:
    scenario = load_scenario("paper-multi")
    first = JetPlanner(scenario).paths
    assert len({id(p._solver_warm) for p in first}) == 1
    assert JetPlanner(scenario).paths[0]._solver_warm is first[0]._solver_warm
    monkeypatch.setenv("JET_MJ_CODEGEN", "0")
    off = JetPlanner(scenario).paths[0]
    assert off._solver_warm is not first[0]._solver_warm
    assert off.codegen == "JET_MJ_CODEGEN is off"


@pytest.mark.slow
def test_a_warm_cache_gives_the_cold_cache_digest() -> None:
    multi = load_scenario("paper-multi", ["duration_s=3", "seed=4"])
    path.BUILT_PATH_NLPS.clear()
    nbv.BUILT_NBV_NLPS.clear()
    cold = run_episode(multi).metrics["digest"]
    run_episode(load_scenario("paper-single", ["duration_s=2"]))
    hits = path.BUILT_PATH_NLPS.hits, nbv.BUILT_NBV_NLPS.hits
    warm = run_episode(multi).metrics["digest"]
    assert path.BUILT_PATH_NLPS.hits > hits[0] and nbv.BUILT_NBV_NLPS.hits > hits[1]
    assert warm == cold
