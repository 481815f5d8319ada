"""The tracking metrics (jet_mj.tracking_metrics): their properties, and Stone Soup's numbers.

- Properties: GOSPA and OSPA are 0 when the tracks sit on the truth; each missed
  OI or false track adds ``c^p / alpha`` to GOSPA^p; the parts sum to GOSPA^p;
  both are symmetric and obey the triangle inequality; the association keeps its
  pairs, ranks duplicates and spurious tracks as documented; identity switches
  and fragmentations count what their definitions say.
- Agreement with Stone Soup (``stonesoup``, the ``dev`` extra), to 1e-9, on three
  recorded runs:

  1. a real paper-multi episode of 1 s, which confirms no track;
  2. a real paper-multi episode of 10 s with ``sensor.clutter_rate = 1`` (and the
     IPOPT path solver, whose episode this is), whose clutter confirms false tracks,
     and where OI 2's associated track changes id; every association in it lasts at
     least two steps, which Stone Soup's ``TimeRangeAssociation`` needs;
  3. a run built by hand as ``trajectory.npz`` arrays (:func:`crossing_run`): two
     OIs cross, a track follows OI 0 through the crossing and then OI 1, a
     duplicate track, a false track far off, an interrupted association, and an
     extra OI present only for a part of the run.

  GOSPA (``GOSPAMetric``, ``switching_penalty = 0``) and OSPA (``OSPAMetric``) are
  Stone Soup's own computation from the positions. SIAP (``SIAPMetrics``) is given
  the project's association as an ``AssociationSet`` (one ``TimeRangeAssociation``
  per stretch of consecutive steps a track is associated with an OI), because
  Stone Soup's associators use another rule (``TrackToTruth``: a track-truth
  distance under a threshold for a number of consecutive steps); what is checked
  is that completeness, ambiguity, spuriousness and positional accuracy follow
  Stone Soup's definitions from that association. Where the project reports null
  (nothing to count), Stone Soup reports 0 or 1, as the module notes say.
"""

from __future__ import annotations

import datetime
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jet_mj.scenario import ScenarioError, load_scenario, scenario_from_dict
from jet_mj.tracking_metrics import (
    NO_TRACK,
    MetricsConfig,
    TrackingScore,
    associate,
    fragmentations,
    gospa,
    identity_switches,
    ospa,
)

TOL = 1e-9
CONFIG = MetricsConfig()
T0 = datetime.datetime(2000, 1, 1)


# ---------------------------------------------------------------------------
# Properties
# ---------------------------------------------------------------------------

points = st.lists(st.tuples(st.floats(-6, 6), st.floats(-6, 6)), max_size=5).map(
    lambda xs: np.array(xs, dtype=float).reshape(-1, 2))


def test_zero_when_the_tracks_are_the_truth() -> None:
    x = np.array([[0.0, 0.0], [3.0, 1.0], [-2.0, 4.0]])
    g = gospa(x, x[::-1], c_m=2.0, p=2)
    assert (g.distance_m, g.localisation, g.missed, g.false) == (0.0, 0.0, 0.0, 0.0)
    assert ospa(x, x[::-1], c_m=2.0, p=1) == 0.0
    assert gospa([], [], c_m=2.0, p=2).distance_m == 0.0 and ospa([], [], c_m=2.0, p=1) == 0.0


@pytest.mark.parametrize(("c", "p", "alpha"), [(2.0, 2, 2), (1.0, 1, 2), (3.0, 2, 1.0)])
def test_each_missed_oi_and_false_track_costs_c_p_over_alpha(c: float, p: float,
                                                             alpha: float) -> None:
    truth = np.array([[0.0, 0.0], [5.0, 5.0], [-5.0, 5.0]])
    on = truth[:1] + [[0.1, 0.0]]
    missed = gospa(truth, on, c_m=c, p=p, alpha=alpha)
    assert missed.missed == pytest.approx(2 * c**p / alpha, abs=1e-12)
    assert missed.false == 0.0 and missed.localisation == pytest.approx(0.1**p, abs=1e-15)
    false = gospa(on, truth, c_m=c, p=p, alpha=alpha)
    assert false.false == pytest.approx(2 * c**p / alpha) and false.missed == 0.0
    # A pair beyond the cut-off is one missed OI and one false track (c^p / 2 each).
    far = gospa([[0.0, 0.0]], [[0.0, 10.0]], c_m=c, p=p, alpha=alpha)
    assert (far.missed, far.false, far.localisation) == (c**p / 2, c**p / 2, 0.0)
    assert ospa(truth, [], c_m=c, p=p) == c


@settings(max_examples=60, deadline=None)
@given(points, points, points)
def test_gospa_and_ospa_are_metrics(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> None:
    for p in (1, 2):
        g = gospa(x, y, c_m=2.0, p=p)
        assert g.localisation + g.missed + g.false == pytest.approx(g.distance_m**p, abs=1e-9)
        swapped = gospa(y, x, c_m=2.0, p=p)
        assert swapped.distance_m == pytest.approx(g.distance_m, abs=1e-12)
        assert (swapped.missed, swapped.false) == pytest.approx((g.false, g.missed))

        def d(a: np.ndarray, b: np.ndarray, p: int = p) -> float:
            return gospa(a, b, c_m=2.0, p=p).distance_m

        assert d(x, z) <= d(x, y) + d(y, z) + 1e-9
        o = ospa(x, y, c_m=2.0, p=p)
        assert 0.0 <= o <= 2.0 + 1e-12 and o == pytest.approx(ospa(y, x, c_m=2.0, p=p))
        assert ospa(x, z, c_m=2.0, p=p) <= o + ospa(y, z, c_m=2.0, p=p) + 1e-9


def test_ospa_minimises_the_sum_of_d_to_the_p() -> None:
    # Track 0 on OI 0 and track 1 1.9 m from OI 1 give the smaller sum of distances
    # (0 + 1.9 < 1 + 1); the crossed pairs, 1 m each, the smaller sum of squares
    # (2 < 3.61), which OSPA of order 2 minimises: sqrt(2 / 2) = 1 m. Stone Soup's
    # OSPAMetric minimises the sum of distances and gives sqrt(3.61 / 2) here; the
    # recorded runs below use p = 1, where both minimise the same sum.
    cos = 1.0 - 1.9**2 / 2.0
    truth = np.array([[0.0, 0.0], [1.0, 0.0]])
    tracks = np.array([[0.0, 0.0], [cos, math.sqrt(1.0 - cos**2)]])
    assert ospa(truth, tracks, c_m=5.0, p=2) == pytest.approx(1.0, abs=1e-12)
    assert ospa(truth, tracks, c_m=5.0, p=1) == pytest.approx(1.9 / 2, abs=1e-12)
    assert gospa(truth, tracks, c_m=5.0, p=2).distance_m == pytest.approx(math.sqrt(2.0))


def test_the_association_keeps_its_pairs_and_ranks_duplicates() -> None:
    truth = np.array([[0.0, 0.0], [4.0, 0.0]])
    tracks = np.array([[0.3, 0.0], [0.1, 0.0], [4.0, 0.5], [9.0, 9.0]])
    first = associate(truth, tracks, distance_m=1.0)
    assert first.oi_track.tolist() == [1, 2]  # the closest track of OI 0 is its primary
    assert first.track_oi.tolist() == [0, 0, 1, NO_TRACK]  # a duplicate, and a spurious one
    np.testing.assert_allclose(first.track_error_m[:3], [0.3, 0.1, 0.5])
    kept = associate(truth, tracks, distance_m=1.0, keep=[(0, 0)])
    assert kept.oi_track.tolist() == [0, 2] and kept.track_oi.tolist() == [0, 0, 1, NO_TRACK]
    # A kept pair farther apart than the distance is not kept.
    gone = associate(truth, tracks, distance_m=0.2, keep=[(0, 0)])
    assert gone.oi_track.tolist() == [1, NO_TRACK]
    assert gone.track_oi.tolist() == [NO_TRACK, 0, NO_TRACK, NO_TRACK]


def test_identity_switches_and_fragmentations() -> None:
    ids = np.array([[5, -1], [5, -1], [-1, 7], [5, 7], [8, -1], [-1, -1], [8, 7]])
    present = np.ones(ids.shape, dtype=bool)
    present[5, 1] = False  # OI 1 is absent at step 5: skipped, not an interruption
    assert identity_switches(ids, present) == [1, 0]
    # OI 0: 5 5 - 5 8 - 8: two interruptions; OI 1: - - 7 7 - (absent) 7: one.
    assert fragmentations(ids, present) == [2, 1]
    assert identity_switches(np.array([[3], [4], [3]])) == [2]
    assert fragmentations(np.zeros((0, 2), dtype=np.int64)) == [0, 0]


def test_the_metrics_section_is_checked_by_the_shared_range_check() -> None:
    assert load_scenario("paper-multi").metrics == MetricsConfig()
    for field, value in (("gospa_c_m", 0.0), ("gospa_p", 0.5), ("gospa_alpha", 2.5),
                         ("ospa_c_m", -1.0), ("ospa_p", 11.0), ("siap_association_m", 60.0)):
        with pytest.raises(ScenarioError, match=rf"^metrics\.{field} = "):
            scenario_from_dict({"metrics": {field: value}})
    custom = load_scenario("paper-multi", ["metrics.gospa_c_m=3", "metrics.ospa_p=2"])
    assert (custom.metrics.gospa_c_m, custom.metrics.ospa_p) == (3.0, 2.0)


# ---------------------------------------------------------------------------
# Recorded runs
# ---------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class Recorded:
    """A run as trajectory.npz holds it, with the metrics the project reported."""

    truth: np.ndarray  # (K, m, 4) true OI states
    present: np.ndarray  # (K, m)
    track_step: np.ndarray  # (N,)
    track_id: np.ndarray  # (N,)
    track_state: np.ndarray  # (N, 4)
    per_step: dict[str, np.ndarray]  # gospa_m, gospa_localisation, ..., ospa_m: (K,)
    oi_track: np.ndarray  # (K, m)
    track_oi: np.ndarray  # (N,)
    metrics: dict[str, Any]
    config: MetricsConfig


SERIES = ("gospa_m", "gospa_localisation", "gospa_missed", "gospa_false", "ospa_m")


def _real_run(tmp: Path, overrides: list[str]) -> Recorded:
    from jet_mj.episode import run_episode, spawn_rngs
    from jet_mj.record.trajectory import TrajectoryRecorder, load_trajectory
    from jet_mj.scenario import resolve

    s = load_scenario("paper-multi", overrides)
    s = resolve(s, spawn_rngs(s.seed)["scenario"])
    rec = TrajectoryRecorder(tmp / "trajectory.npz", s)
    metrics = run_episode(s, recorders=[rec]).metrics
    rec.close()
    traj = load_trajectory(tmp)
    return Recorded(truth=traj.target_state, present=traj.oi_present,
                    track_step=traj.track_step, track_id=traj.track_id,
                    track_state=traj.track_mean,
                    per_step={k: getattr(traj, k) for k in SERIES},
                    oi_track=traj.oi_track, track_oi=traj.track_oi, metrics=metrics,
                    config=s.metrics)


def crossing_run() -> Recorded:
    """Trajectory-like arrays built by hand, scored by :class:`TrackingScore`.

    40 steps. OI 0 moves right along y = 0, OI 1 left along y = 0.2: they cross at
    step 20. Track 1 follows OI 0 to the crossing, then OI 1 (it switches OIs);
    track 2 picks up OI 0 after the crossing. Track 3 sits on OI 1 until step 15
    and is lost; track 4 is a duplicate of OI 0 (steps 5 to 12); track 5 is a false
    track far off (steps 8 to 30). OI 2 is present only from step 10 to 29, and its
    track 6 (steps 12 to 17 and, after a gap, 22 to 27) is interrupted.
    """
    k_steps, config = 40, CONFIG
    t = np.arange(k_steps)
    truth = np.zeros((k_steps, 3, 4))
    truth[:, 0, 0], truth[:, 0, 2] = -4.0 + 0.2 * t, 0.2
    truth[:, 1, 0], truth[:, 1, 1], truth[:, 1, 2] = 4.0 - 0.2 * t, 0.2, -0.2
    truth[:, 2, :2] = [1.0, 4.0]
    present = np.ones((k_steps, 3), dtype=bool)
    present[:, 2] = (t >= 10) & (t < 30)
    rng = np.random.default_rng(7)
    rows: list[tuple[int, int, np.ndarray]] = []

    def near(k: int, j: int, sd: float = 0.05) -> np.ndarray:
        s = truth[k, j].copy()
        s[:2] += rng.normal(0.0, sd, 2)
        return s

    for k in range(k_steps):
        rows.append((k, 1, near(k, 0 if k < 20 else 1)))
        if k >= 21:
            rows.append((k, 2, near(k, 0)))
        if k < 15:
            rows.append((k, 3, near(k, 1)))
        if 5 <= k <= 12:
            rows.append((k, 4, near(k, 0, 0.3)))
        if 8 <= k <= 30:
            rows.append((k, 5, np.array([-5.0, -5.0, 0.0, 0.0])))
        if 12 <= k <= 17 or 22 <= k <= 27:
            rows.append((k, 6, near(k, 2)))
    track_step = np.array([r[0] for r in rows])
    track_id = np.array([r[1] for r in rows])
    track_state = np.array([r[2] for r in rows])
    score = TrackingScore(3, config)
    per_step: dict[str, list[float]] = {name: [] for name in SERIES}
    oi_track, track_oi = [], []
    for k in range(k_steps):
        here = track_step == k
        step = score.step(truth[k, :, :2], track_id[here], track_state[here, :2], present[k])
        for name in SERIES:
            per_step[name].append(getattr(step, name))
        oi_track.append(step.oi_track)
        track_oi.extend(step.track_oi.tolist())
    return Recorded(truth=truth, present=present, track_step=track_step, track_id=track_id,
                    track_state=track_state,
                    per_step={k: np.array(v) for k, v in per_step.items()},
                    oi_track=np.array(oi_track), track_oi=np.array(track_oi),
                    metrics=score.episode_metrics(), config=config)


@pytest.fixture(scope="module")
def no_track_run(tmp_path_factory: pytest.TempPathFactory) -> Recorded:
    return _real_run(tmp_path_factory.mktemp("no-track"), ["duration_s=1"])


@pytest.fixture(scope="module")
def clutter_run(tmp_path_factory: pytest.TempPathFactory) -> Recorded:
    return _real_run(tmp_path_factory.mktemp("clutter"),
                     ["duration_s=10", "sensor.clutter_rate=1.0", "planner.path_solver=ipopt"])


@pytest.fixture(scope="module")
def runs(no_track_run: Recorded, clutter_run: Recorded) -> dict[str, Recorded]:
    return {"no track": no_track_run, "clutter": clutter_run, "crossing": crossing_run()}


def test_the_runs_are_the_cases_they_stand_for(runs: dict[str, Recorded]) -> None:
    none, clutter, crossing = runs["no track"], runs["clutter"], runs["crossing"]
    assert len(none.track_id) == 0 and none.metrics["tracks_confirmed"] == 0
    # No track: the track figures are null, not a perfect 0.0.
    assert none.metrics["tracking_rmse_m"] is None
    assert none.metrics["cov_norm_mean_m2"] is None and none.metrics["cov_norm_p95_m2"] is None
    assert none.metrics["siap_completeness"] == 0.0 and none.metrics["siap_spuriousness"] is None
    g = none.metrics["gospa_mean_m"]  # every OI missed at every step: sqrt(3 c^2 / 2)
    assert g == none.metrics["gospa_final_m"] == pytest.approx(math.sqrt(3 * 2.0**2 / 2))
    # Clutter: spurious tracks at most steps, and one identity switch.
    assert clutter.metrics["siap_spuriousness"] > 0.5 and clutter.metrics["gospa_false_mean"] > 0
    assert sum(clutter.metrics["id_switches"]) >= 1
    assert clutter.metrics["cov_norm_mean_m2"] is not None
    # Crossing: track 1 is associated with OI 0, then with OI 1.
    ois_of_track_1 = crossing.track_oi[crossing.track_id == 1]
    assert {0, 1} <= set(ois_of_track_1.tolist())
    # OI 0: track 1 (kept through the crossing while within 1 m), then track 2. OI 1:
    # track 3, none after it is lost, track 2 while track 1 is still OI 0's, then
    # track 1. OI 2: track 6, a gap, track 6 again.
    assert [r[1] for r in crossing.oi_track[[14, 17, 21, 23]]] == [3, NO_TRACK, 2, 1]
    assert crossing.metrics["id_switches"] == [1, 2, 0]
    assert crossing.metrics["fragmentations"] == [0, 1, 1]
    assert crossing.metrics["siap_ambiguity"] > 1.0  # the duplicate
    assert crossing.metrics["gospa_false_mean"] > 0.0  # the duplicate and the false track


def test_the_trajectory_holds_what_the_metrics_were_computed_from(
        runs: dict[str, Recorded]) -> None:
    """Scoring the saved arrays again gives the saved series and metrics bit for bit."""
    for name, run in runs.items():
        score = TrackingScore(run.truth.shape[1], run.config)
        for k in range(len(run.truth)):
            here = run.track_step == k
            step = score.step(run.truth[k, :, :2], run.track_id[here],
                              run.track_state[here, :2], run.present[k])
            for series in SERIES:
                assert getattr(step, series) == run.per_step[series][k], (name, series, k)
            assert step.oi_track.tolist() == run.oi_track[k].tolist(), (name, k)
            assert step.track_oi.tolist() == run.track_oi[here].tolist(), (name, k)
        again = score.episode_metrics()
        assert {k: run.metrics[k] for k in again} == again, name
        assert run.metrics["gospa_mean_m"] == float(np.mean(run.per_step["gospa_m"]))
        # The counts kept as the run goes are the definitions' over the saved arrays.
        assert run.metrics["id_switches"] == identity_switches(run.oi_track, run.present)
        assert run.metrics["fragmentations"] == fragmentations(run.oi_track, run.present)


# ---------------------------------------------------------------------------
# Stone Soup
# ---------------------------------------------------------------------------


def _stamp(k: int) -> datetime.datetime:
    return T0 + datetime.timedelta(seconds=int(k))


def _stone_soup_positions(run: Recorded) -> tuple[list, list, list, list]:
    from stonesoup.types.array import StateVector
    from stonesoup.types.state import State

    tracks = [State(StateVector(s[:2]), timestamp=_stamp(k))
              for k, s in zip(run.track_step, run.track_state, strict=True)]
    truths, truth_ids = [], []
    for k in range(len(run.truth)):
        for j in np.flatnonzero(run.present[k]):
            truths.append(State(StateVector(run.truth[k, j, :2]), timestamp=_stamp(k)))
            truth_ids.append(int(j))
    return tracks, [int(i) for i in run.track_id], truths, truth_ids


def _by_step(metric: Any) -> list[Any]:
    values = metric.value if isinstance(metric.value, list) else [metric]
    return sorted(values, key=lambda v: v.timestamp)


@pytest.mark.parametrize("name", ["no track", "clutter", "crossing"])
def test_gospa_and_ospa_agree_with_stone_soup(runs: dict[str, Recorded], name: str) -> None:
    pytest.importorskip("stonesoup")
    from stonesoup.metricgenerator.ospametric import GOSPAMetric, OSPAMetric

    run, cfg = runs[name], runs[name].config
    assert cfg.gospa_alpha == 2.0  # Stone Soup's GOSPA is the alpha = 2 form
    steps = _by_step(GOSPAMetric(c=cfg.gospa_c_m, p=cfg.gospa_p).compute_over_time(
        *_stone_soup_positions(run)))
    assert [s.timestamp for s in steps] == [_stamp(k) for k in range(len(run.truth))]
    ours = run.per_step
    for key, series in (("distance", "gospa_m"), ("localisation", "gospa_localisation"),
                        ("missed", "gospa_missed"), ("false", "gospa_false")):
        theirs = np.array([float(s.value[key]) for s in steps])
        np.testing.assert_allclose(ours[series], theirs, rtol=0, atol=TOL, err_msg=key)
        for when, value in (("mean", float(np.mean(theirs))), ("final", float(theirs[-1]))):
            metric = f"gospa_{when}_m" if key == "distance" else f"gospa_{key}_{when}"
            assert abs(run.metrics[metric] - value) <= TOL, metric
    osteps = _by_step(OSPAMetric(c=cfg.ospa_c_m, p=cfg.ospa_p).compute_over_time(
        *_stone_soup_positions(run)))
    theirs = np.array([float(s.value) for s in osteps])
    np.testing.assert_allclose(ours["ospa_m"], theirs, rtol=0, atol=TOL)
    assert abs(run.metrics["ospa_mean_m"] - float(np.mean(theirs))) <= TOL


def _association_set(run: Recorded, tracks: dict[int, Any], truths: dict[int, Any]) -> Any:
    """The project's association as Stone Soup's: one association per stretch of
    consecutive steps at which a track is associated with the same OI."""
    from stonesoup.types.association import AssociationSet, TimeRangeAssociation
    from stonesoup.types.time import TimeRange

    out = set()
    for tid in np.unique(run.track_id):
        rows = np.flatnonzero(run.track_id == tid)
        steps, ois = run.track_step[rows], run.track_oi[rows]
        start = 0
        for i in range(1, len(rows) + 1):
            if i == len(rows) or ois[i] != ois[start] or steps[i] != steps[i - 1] + 1:
                if ois[start] != NO_TRACK:
                    out.add(TimeRangeAssociation(
                        objects={tracks[int(tid)], truths[int(ois[start])]},
                        time_range=TimeRange(_stamp(steps[start]), _stamp(steps[i - 1]))))
                start = i
    return AssociationSet(out)


@pytest.mark.parametrize("name", ["no track", "clutter", "crossing"])
def test_siap_agrees_with_stone_soup(runs: dict[str, Recorded], name: str) -> None:
    pytest.importorskip("stonesoup")
    from stonesoup.measures import Euclidean
    from stonesoup.metricgenerator.manager import MultiManager
    from stonesoup.metricgenerator.tracktotruthmetrics import SIAPMetrics
    from stonesoup.types.array import StateVector
    from stonesoup.types.groundtruth import GroundTruthPath, GroundTruthState
    from stonesoup.types.state import State
    from stonesoup.types.track import Track

    run = runs[name]
    truths = {}
    for j in range(run.truth.shape[1]):
        truths[j] = GroundTruthPath([GroundTruthState(StateVector(run.truth[k, j]),
                                                      timestamp=_stamp(k))
                                     for k in np.flatnonzero(run.present[:, j])])
    tracks = {int(tid): Track([State(StateVector(s), timestamp=_stamp(k)) for k, s in zip(
        run.track_step[run.track_id == tid], run.track_state[run.track_id == tid],
        strict=True)]) for tid in np.unique(run.track_id)}
    siap = SIAPMetrics(position_measure=Euclidean((0, 1)), velocity_measure=Euclidean((2, 3)))
    manager = MultiManager(generators=[siap])
    manager.add_data({"tracks": set(tracks.values()), "groundtruth_paths": set(truths.values())})
    manager.association_set = _association_set(run, tracks, truths)
    got = {m.title: m.value for m in siap.compute_metric(manager)}
    # Stone Soup's value where there is nothing to count, the project's null.
    for ours, title, empty in (("siap_completeness", "SIAP Completeness", 0),
                               ("siap_ambiguity", "SIAP Ambiguity", 1),
                               ("siap_spuriousness", "SIAP Spuriousness", 0),
                               ("siap_positional_accuracy_m", "SIAP Position Accuracy", 0)):
        value = run.metrics[ours]
        if value is None:
            assert got[title] == empty, (ours, got[title])
        else:
            assert abs(value - got[title]) <= TOL, (ours, value, got[title])
