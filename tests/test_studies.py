"""The paper's three studies (jet_mj.experiments.studies).

Fast tests: the covariance study's pass criterion with the committed noise
constants (10,000 runs), its Monte Carlo errors and the Sinopoli bounds; the
episode studies in quick mode (their JSON fields and figures). Slow tests: the
calibration search, and the full-length episode studies with the paper's
qualitative claims asserted as stated.
"""

from __future__ import annotations

import itertools
import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from jet_mj.experiments import studies as S
from jet_mj.scenario import ScenarioError, load_scenario

# ---------------------------------------------------------------------------
# Study 3: covariance
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def covariance_result():
    out, samples = S.covariance_study()
    return out, samples


def test_covariance_study_reproduces_paper_with_committed_constants(covariance_result):
    out, _ = covariance_result
    assert out["params"]["runs"] == 10_000
    assert out["params"]["accel_noise_q"] == S.CALIBRATED_ACCEL_NOISE_Q_M2_S3
    assert out["params"]["meas_std_m"] == S.CALIBRATED_MEAS_STD_M
    for p, paper in S.PAPER_COVARIANCE.items():
        r = out["results"][f"{p:g}"]
        for key in ("fraction_below_0.1", "fraction_below_0.27"):
            assert abs(r[key] - paper[key]) <= 0.015, (p, key, r[key], paper[key])
        assert abs(r["mean_m2"] - paper["mean_m2"]) <= 0.10 * paper["mean_m2"], (p, r["mean_m2"])
        assert all(r["pass"].values())


def test_covariance_standard_errors_are_stated_and_sane(covariance_result):
    out, samples = covariance_result
    for p in ("0.65", "0.75"):
        r = out["results"][p]
        n = r["runs"]
        for key in ("fraction_below_0.1", "fraction_below_0.27"):
            f = r[key]
            assert r[f"{key}_se"] == pytest.approx(math.sqrt(f * (1 - f) / n))
            lo, hi = r[f"{key}_ci95"]
            assert lo < f < hi
        x = samples[f"1 - alpha = {p}"]
        assert r["mean_m2_se"] == pytest.approx(x.std(ddof=1) / math.sqrt(n))
        assert 0 < r["mean_m2_se"] < 0.05 * r["mean_m2"]
        # The isotropic model keeps the position block a multiple of I.
        assert r["position_block_anisotropy_max_m2"] < 1e-9


def test_covariance_mean_between_sinopoli_bounds(covariance_result):
    out, _ = covariance_result
    for p in ("0.65", "0.75"):
        r = out["results"][p]
        b = r["bounds_m2"]
        assert b["sinopoli_lower_limit"] <= b["sinopoli_upper_limit"]
        assert b["lower_at_final_horizon"] <= r["mean_m2"] <= b["upper_at_final_horizon"]
        assert b["mc_mean_within_final_bounds"] and b["mc_mean_within_limit_bounds"]
        # Sinopoli's own (prediction-covariance) pair is ordered too.
        assert b["sinopoli_prior_lower_limit_S"] <= b["sinopoli_prior_upper_limit_V"]
    assert out["passed"]


def test_bound_matrices_are_loewner_ordered():
    prm = S.CovarianceStudyParams()
    for p in prm.detect_probs:
        b = S.expected_covariance_bounds(prm, p)
        assert np.linalg.eigvalsh(b.upper_limit - b.lower_limit).min() >= -1e-12
        assert np.linalg.eigvalsh(b.upper_prior_limit - b.lower_prior_limit).min() >= -1e-12
        # Converged by 20 horizons: the finite-horizon bounds sit on the limits.
        np.testing.assert_allclose(b.upper_final, b.upper_limit, rtol=1e-3, atol=1e-9)


def test_bounds_hold_against_exact_expectation_by_enumeration():
    """For 8 horizons, E[P] exactly (all 2^8 measurement patterns) lies between the bounds."""
    prm = S.CovarianceStudyParams(horizons=8, runs=1)
    p = 0.65
    patterns = np.array(list(itertools.product([False, True], repeat=prm.horizons)))
    # Drive simulate_covariances with a fake generator that replays every pattern once.
    fake = SimpleNamespace(random=lambda shape: np.where(patterns.T, 0.0, 1.0))
    allp = S.simulate_covariances(S.CovarianceStudyParams(horizons=8, runs=len(patterns)),
                                  p, fake)
    k = patterns.sum(axis=1)
    weights = p**k * (1 - p) ** (prm.horizons - k)
    exact = np.einsum("r,rij->ij", weights, allp)
    b = S.expected_covariance_bounds(prm, p)
    assert np.linalg.eigvalsh(exact - b.lower_final).min() >= -1e-12
    assert np.linalg.eigvalsh(b.upper_final - exact).min() >= -1e-12


def test_full_filter_matches_per_axis_recursion():
    prm = S.CovarianceStudyParams(runs=2_000)
    rng = np.random.default_rng(5)
    P = S.simulate_covariances(prm, 0.7, rng)
    hits = np.random.default_rng(5).random((prm.horizons, prm.runs)) < 0.7
    a = S.axis_position_variance(prm.accel_noise_q, prm.meas_std_m**2, hits.T,
                                 horizon_s=prm.horizon_s,
                                 initial_velocity_var=prm.initial_velocity_std_m_s**2)
    np.testing.assert_allclose(P[:, 0, 0], a, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(P[:, 1, 1], a, rtol=1e-10, atol=1e-14)


def test_predicting_in_steps_of_dt_equals_one_step_over_T():
    one = S.CovarianceStudyParams(runs=300)
    many = S.CovarianceStudyParams(runs=300, predict_dt_s=0.1)
    a = S.simulate_covariances(one, 0.65, np.random.default_rng(9))
    b = S.simulate_covariances(many, 0.65, np.random.default_rng(9))
    np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)


def test_covariance_study_is_seeded():
    a, _ = S.covariance_study(S.CovarianceStudyParams(runs=500, seed=3))
    b, _ = S.covariance_study(S.CovarianceStudyParams(runs=500, seed=3))
    assert a == b


def test_params_validation_names_the_field():
    with pytest.raises(ValueError, match="predict_dt_s"):
        S.CovarianceStudyParams(predict_dt_s=0.3)
    with pytest.raises(ValueError, match="detect_probs"):
        S.CovarianceStudyParams(detect_probs=(1.5,))
    with pytest.raises(ValueError, match="excess_authorities_m_s"):
        S.ControlAuthorityParams(excess_authorities_m_s=(0.0,))


def test_calibration_search_runs_on_a_small_grid():
    grid = S.CalibrationGrid(q_m2_s3=(0.005, 0.00925, 0.02), meas_std_m=(0.15, 0.265, 0.35),
                             runs=4_000, refine_runs=4_000, refine_max_evals=15)
    res = S.calibrate_noise(grid)
    assert res.grid_loss.shape == (3, 3)
    assert res.grid_best[:2] == (0.00925, 0.265)  # the committed point wins on this grid
    assert res.grid_best[2] == pytest.approx(res.grid_loss.min())
    d = res.to_dict()
    assert set(d) >= {"grid", "grid_loss", "profile", "grid_best", "refined", "refined_stats"}
    assert len(d["profile"]) == 3


@pytest.mark.slow
def test_calibration_search_reproduces_committed_constants():
    res = S.calibrate_noise()
    q, std, loss = res.refined
    assert q == pytest.approx(S.CALIBRATED_ACCEL_NOISE_Q_M2_S3, rel=0.01)
    assert std == pytest.approx(S.CALIBRATED_MEAS_STD_M, abs=0.001)
    assert loss < 1.0


def test_run_study_covariance_writes_json_and_figures(tmp_path):
    doc = S.run_study("covariance", tmp_path, quick=True)
    on_disk = json.loads((tmp_path / "study.json").read_text())
    assert on_disk == doc
    assert doc["study"] == "covariance" and doc["quick"] is True
    for p in ("0.65", "0.75"):
        r = doc["results"][p]
        for key in ("fraction_below_0.1", "fraction_below_0.27", "mean_m2",
                    "fraction_below_0.1_se", "fraction_below_0.27_se", "mean_m2_se"):
            assert isinstance(r[key], float)
    assert {"covariance.png", "covariance.svg"} <= set(doc["figures"])
    for name in doc["figures"]:
        assert (tmp_path / name).stat().st_size > 0


def test_unknown_study_is_a_scenario_error_naming_it(tmp_path):
    with pytest.raises(ScenarioError, match="'bogus'"):
        S.run_study("bogus", tmp_path)
    assert not (tmp_path / "study.json").exists()


# ---------------------------------------------------------------------------
# Helpers of studies 1 and 2
# ---------------------------------------------------------------------------


def test_point_to_polyline_distance():
    line = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]])
    pts = np.array([[1.0, 1.0], [-1.0, 0.0], [3.0, 1.0], [1.0, -0.5]])
    np.testing.assert_allclose(S.point_to_polyline_distance(pts, line), [1.0, 1.0, 1.0, 0.5])


def test_ideal_oi_path_reflects_at_walls():
    t = np.array([0.0, 10.0, 20.0])
    xy = S.ideal_oi_path(np.array([4.0, 0.0]), np.array([0.2, 0.0]), t, (-6, 6, -6, 6), 0.15)
    np.testing.assert_allclose(xy[:, 0], [4.0, 6.0 - 0.15 - 0.15, 6.0 - 0.15 - 2.15])
    np.testing.assert_allclose(xy[:, 1], 0.0)


def test_swept_survival_and_gap():
    from jet_mj.sensing.detector import DetectionModel

    det = DetectionModel.preset("paper")
    poses = np.array([[0.0, 0.0, 0.0]])
    surv = S.swept_survival(poses, np.array([[0.0, 0.0], [0.6, 0.0], [3.0, 0.0]]), det)
    np.testing.assert_allclose(surv, [0.0, 1.0 - math.exp(-0.5), 1.0], atol=1e-12)
    t = np.arange(5) * 0.1
    xy = np.column_stack([t, 0 * t])
    plans = [(0.0, t, xy), (0.1, t, xy + [0.0, 0.2])]
    np.testing.assert_allclose(S.planned_realised_gap(plans, t, xy), [0.0, 0.2])


def test_separation_check_flags_close_exploring_goals():
    rec = S._PlanRecorder()
    for t, goals, assign in [(0.0, [[0, 0], [3, 0], [0, 3]], {}),
                             (0.1, [[0, 0], [3, 0], [0, 3]], {}),  # unchanged: not a solve
                             (2.0, [[0, 0], [1, 0], [0, 3]], {}),
                             (4.0, [[0, 0], [0.5, 0], [0, 3]], {1: 0})]:
        rec.t_s.append(t)
        rec.nbv_goals.append(np.array(goals, float))
        rec.assignment.append(assign)
    sep = S.separation_check(rec, 2.0, 1e-3)
    assert sep["nbv_solves"] == 3
    assert not sep["held"]
    assert [v["t_s"] for v in sep["violations"]] == [2.0]
    assert sep["min_separation_m"] == pytest.approx(1.0)


# ---------------------------------------------------------------------------
# Studies 1 and 2: quick mode
# ---------------------------------------------------------------------------

RUN_KEYS = ("mean_distance_to_oi_path_m", "mean_distance_to_oi_m", "prior_mass_swept",
            "prior_mass_within_radius", "peak_mass_swept", "min_distance_to_peak_m",
            "visits_peak", "planned_realised_gap_m", "reference_gap_m",
            "oi_path_deviation_from_ideal_max_m", "robot_max_speed_m_s")


@pytest.mark.slow
def test_control_authority_quick(tmp_path):
    doc = S.run_study("control-authority", tmp_path, quick=True)
    assert doc["quick"] is True
    assert doc["oi_speed_m_s"] == pytest.approx(math.hypot(0.2, -0.1))
    assert [r["excess_authority_m_s"] for r in doc["runs"]] == [0.3, 0.8, 2.3]
    for r in doc["runs"]:
        for key in RUN_KEYS:
            assert key in r, key
        assert r["robot_max_speed_m_s"] == pytest.approx(
            doc["oi_speed_m_s"] + r["excess_authority_m_s"])
        assert 0.0 <= r["prior_mass_swept"] <= 1.0
        assert r["planned_realised_gap_m"] >= 0.0
    assert set(doc["claims"]) == {"mean_distance_grows_with_authority",
                                  "mass_swept_grows_with_authority", "visits_peak_in_every_run"}
    assert doc["prior_total_mass_on_grid"] == pytest.approx(1.0, abs=1e-3)
    assert all(r["peak_belief_density_initial_m2"] > r["mean_belief_density_m2"] == 1 / 144
               for r in doc["runs"])
    riding = doc["riding_reference"]
    assert 0.0 < riding["prior_mass_swept"] < 1.0 and 0.0 <= riding["peak_mass_swept"] < 1.0
    assert set(doc["beyond_riding"]) == {"0.3", "0.8", "2.3"}
    assert {"control_authority.png", "control_authority.svg",
            "control_authority_metrics.png"} <= set(doc["figures"])
    assert json.loads((tmp_path / "study.json").read_text()) == doc


@pytest.mark.slow
def test_multi_quick(tmp_path):
    doc = S.run_study("multi", tmp_path, quick=True)
    assert doc["duration_s"] == pytest.approx(8.2)
    assert len(doc["discovery_time_s"]) == 3
    for s in doc["role_switches"]:
        assert set(s) == {"t_s", "robot", "before", "after"}
    assert set(doc["snapshots"]) == {"0", "2", "8"}
    assert all(v is not None for v in doc["snapshots"].values())
    sep = doc["separation"]
    assert sep["separation_m"] == pytest.approx(2.0)
    assert isinstance(sep["held"], bool)
    assert {"multi_snapshots.png", "multi_timeline.png"} <= set(doc["figures"])


# ---------------------------------------------------------------------------
# Full length (slow): the paper's claims, asserted as stated
# ---------------------------------------------------------------------------


def test_paired_steps_need_the_seeds_to_agree():
    """A step grows only if the per-seed differences clear a one-sided 5 % t-test."""
    def runs(values: dict[float, list[float]]) -> list[dict]:
        return [{"excess_authority_m_s": a, "seed": s, "m": v}
                for a, vs in values.items() for s, v in enumerate(vs)]
    clear = S._paired_steps(runs({0.3: [1.0, 1.1, 0.9], 0.8: [1.5, 1.7, 1.4]}), [0.3, 0.8], "m")
    assert clear[0]["grows"] and clear[0]["seeds_up"] == 3
    assert clear[0]["mean_difference"] == pytest.approx(0.5333333333333333)
    # The same mean rise with one seed going down: t = 0.87 < t_{0.95, 2} = 2.92.
    mixed = S._paired_steps(runs({0.3: [1.0, 1.1, 0.9], 0.8: [2.0, 1.6, 0.0]}), [0.3, 0.8], "m")
    assert not mixed[0]["grows"] and mixed[0]["seeds_up"] == 2
    assert mixed[0]["t_critical_95"] == pytest.approx(2.919986, rel=1e-6)
    one = S._paired_steps(runs({0.3: [1.0], 0.8: [1.2], 2.3: [1.1]}), [0.3, 0.8, 2.3], "m")
    assert [st["grows"] for st in one] == [True, False] and one[0]["standard_error"] is None
    flat = S._paired_steps(runs({0.3: [1.0, 2.0], 0.8: [1.0, 2.0]}), [0.3, 0.8], "m")
    assert not flat[0]["grows"] and flat[0]["t"] is None  # no rise, no spread


def test_riding_reference_is_the_ois_own_path() -> None:
    """In 3 s the OI, from (-3, 2) at (0.2, -0.1) m/s, ends 8.61 m from the peak
    (4.525, -4.525): that is the riding sensor's closest approach; it sees none of
    the peak, which lies beyond the detector's 1.8 m gate."""
    from jet_mj.episode import spawn_rngs
    from jet_mj.scenario import resolve

    sc = load_scenario("paper-single")
    sc = resolve(sc, spawn_rngs(sc.seed)["scenario"])
    pm = S._prior_measures(sc, 0.1)
    ref = S.riding_reference(sc, pm, 3.0)
    end = np.array([-3.0 + 0.6, 2.0 - 0.3])
    assert ref["min_distance_to_peak_m"] == pytest.approx(
        float(np.hypot(*(end - pm.peak_xy))), abs=1e-9)
    assert ref["min_distance_to_peak_at_s"] == pytest.approx(3.0)
    assert ref["peak_mass_swept"] < 1e-6 < ref["prior_mass_swept"]


def test_beyond_riding_counts_closer_as_better() -> None:
    rows = [{"excess_authority_m_s": 0.3, "prior_mass_swept": m, "peak_mass_swept": m,
             "min_distance_to_peak_m": d} for m, d in ((0.5, 0.9), (0.6, 1.0), (0.55, 0.8))]
    ref = {"prior_mass_swept": 0.4, "peak_mass_swept": 0.7, "min_distance_to_peak_m": 1.2}
    e = S._beyond_riding(rows, [0.3], ref)["0.3"]
    assert e["prior_mass_swept"]["beats_riding"]  # +0.15 +- 0.03
    assert not e["peak_mass_swept"]["beats_riding"]  # all three below 0.7
    assert e["peak_mass_swept"]["seeds_better"] == 0
    assert e["min_distance_to_peak_m"]["beats_riding"]  # 0.3 m closer on average
    assert e["min_distance_to_peak_m"]["advantage_mean"] == pytest.approx(0.3)


@pytest.fixture(scope="module")
def authority_doc(tmp_path_factory: pytest.TempPathFactory) -> dict:
    return S.run_study("control-authority", tmp_path_factory.mktemp("authority"))


@pytest.mark.slow
def test_control_authority_what_holds(authority_doc: dict) -> None:
    """What study 1 does reproduce (docs/studies.md), so that a regression shows.

    The distance to the OI's path and the mass swept grow at both steps
    (one-sided paired t-tests at 5 %, ``_paired_steps``; measured t = 3.2 and
    13.5 for the distance, 4.3 and 12.9 for the mass, docs/studies.md). And the
    2.3 m/s robot flies its plans: its controller reference gap stays below
    0.1 m on every seed (measured 0.016 to 0.021 m; 0.6 m without the path
    OCP's dynamic limits, when turns lifted a wheel, and 0.104 m on seed 7 with
    point bodies before the terminal speed bound, when it hit a wall).

    And at every authority the robot explores beyond what tracking alone gives:
    against a sensor riding on the OI's path (``riding_reference``), it sweeps
    more prior mass and more of the peak's, and comes closer to the peak
    (one-sided t-tests at 5 % over the seeds, ``_beyond_riding``; measured better on
    every seed; at 0.3 m/s the prior's mass 0.491 against 0.426).
    """
    doc = authority_doc
    steps = doc["authority_steps"]
    assert all(st["grows"] for st in steps["mean_distance_to_oi_path_m"]), steps
    assert all(st["grows"] for st in steps["prior_mass_swept"]), steps["prior_mass_swept"]
    beyond = doc["beyond_riding"]
    assert len(beyond) == 3 and all(len(e) == 3 for e in beyond.values()), beyond
    assert all(m["beats_riding"] for e in beyond.values() for m in e.values()), beyond
    # Why the 0.3 m/s robot stops short of the peak: when it is nearest, the belief
    # there is below the arena's mean (measured on 10 of 10 seeds, median 0.09 of it;
    # at least 9 of 10 is a one-sided sign test at 5 %, P = 11/1024).
    slow = [r for r in doc["seed_runs"] if r["excess_authority_m_s"] == 0.3]
    depleted = [r["peak_belief_density_at_closest_m2"] < r["mean_belief_density_m2"]
                for r in slow]
    assert sum(depleted) >= 9, [(r["seed"], r["peak_belief_density_at_closest_m2"])
                                for r in slow]
    fast = [r for r in doc["seed_runs"] if r["excess_authority_m_s"] == 2.3]
    assert len(fast) == 10
    assert max(r["reference_gap_m"] for r in fast) < 0.1, [r["reference_gap_m"] for r in fast]


@pytest.mark.slow
# strict: the runs are seeded and deterministic, so a pass means docs/studies.md is stale.
@pytest.mark.xfail(strict=True, reason=(
    "known disagreement with the paper's Fig. SingleRobot (docs/studies.md, measured 60 s "
    "runs, seeds 0-9, point bodies, with the path OCP's dynamic limits): the mean distance "
    "to the OI path and the prior mass swept grow with authority, but the robot visits the "
    "peak in only 0, 5 and 10 of 10 runs at 0.3 / 0.8 / 2.3 m/s"))
def test_control_authority_full_claims(authority_doc: dict) -> None:
    """The paper's claims, judged over seeds (one run per level flips with noise)."""
    doc = authority_doc
    assert len(doc["seed_runs"]) == 3 * len(doc["seeds"]) == 30
    steps = {key: [(st["from_m_s"], st["to_m_s"], round(st["mean_difference"], 4),
                    st["seeds_up"], st["grows"]) for st in v]
             for key, v in doc["authority_steps"].items()}
    visits = {a: e["visits_peak_share"] for a, e in doc["by_authority"].items()}
    summary = {"steps": steps, "visits": visits}
    assert all(st[-1] for st in steps["mean_distance_to_oi_path_m"]), summary
    assert all(st[-1] for st in steps["prior_mass_swept"]), summary
    assert all(r["visits_peak"] for r in doc["seed_runs"]), summary


@pytest.fixture(scope="module")
def multi_doc(tmp_path_factory: pytest.TempPathFactory) -> dict:
    return S.run_study("multi", tmp_path_factory.mktemp("multi"))


@pytest.mark.slow
def test_multi_full(multi_doc: dict) -> None:
    """What the study reports: a discovery time (or null) per OI, switches, separation."""
    doc = multi_doc
    assert len(doc["discovery_time_s"]) == doc["n_targets"] == 3
    assert all(t is None or 0.0 <= t <= doc["duration_s"] for t in doc["discovery_time_s"])
    assert doc["n_role_switches"] == len(doc["role_switches"]) > 0
    for sw in doc["role_switches"]:  # time, robot, and the OI before and after
        assert {"t_s", "robot", "before", "after"} <= set(sw)
        assert sw["before"] is not None or sw["after"] is not None
    assert doc["separation"]["held"], doc["separation"]["violations"]
    assert doc["separation"]["solves_with_two_or_more_exploring"] > 0


@pytest.mark.slow
def test_multi_finds_every_oi(multi_doc: dict) -> None:
    """Every OI is found within the 40 s (measured 20.2 / 8.9 / 26.6 s, docs/studies.md).

    Not by the paper's 8 s. With the paper's unbounded tracks
    (``estimation.track_walls=false``) OI 2 is never found on this seed: a track
    that ran through a wall left the team counting no OI untracked.
    """
    assert all(t is not None for t in multi_doc["discovery_time_s"]), \
        multi_doc["discovery_time_s"]


def test_oi_path_crossings_counts_side_changes_beyond_the_band() -> None:
    oi = np.column_stack([np.linspace(0.0, 10.0, 101), np.zeros(101)])  # along +x
    x = np.linspace(0.0, 10.0, 401)
    weave = np.column_stack([x, 0.5 * np.sin(2 * np.pi * x / 2.0)])  # 5 periods
    assert S.oi_path_crossings(weave, oi) == 9  # sign changes strictly inside (0, 10)
    riding = np.column_stack([x, 0.03 * np.sin(2 * np.pi * x / 2.0)])
    assert S.oi_path_crossings(riding, oi) == 0  # inside the 5 cm band: no side
    left = np.column_stack([x, 0.5 + 0.3 * np.sin(x)])
    assert S.oi_path_crossings(left, oi) == 0
