"""``jet-mj report``: each kind of result file renders, with its provenance; report
blocks in a document are regenerated in place; bad files are one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from jet_mj.cli import EXIT_BAD_INPUT, EXIT_OK, main
from jet_mj.report import ReportError, kind_of, regenerate, render, stale_blocks

ORIGIN = {"command": "jet-mj montecarlo paper-multi --runs 2 --out out/x", "commit": "abc1234",
          "date": "2026-01-01T00:00:00+00:00"}

ROW = {"runs": 2, "errors": 0, "horizon_checks": 40, "horizon_detect_rate": 0.625,
       "horizon_detect_rate_ci95": [0.47, 0.76], "all_tracked_at_end_fraction": 0.5,
       "all_tracked_at_end_ci95": [0.09, 0.91], "all_discovered_fraction": 1.0,
       "all_discovered_time_s_median": 12.5, "track_loss_rate_per_min_mean": 0.25,
       "track_loss_rate_per_min_ci95": [0.0, 0.5], "solver_failure_fraction": 0.0,
       "solver_solves": 900}

SUMMARY = {"scenario": "paper-multi", "runs_per_planner": 2, "root_seed": 0,
           "planners": {"jet": ROW, "lawnmower": {**ROW, "horizon_detect_rate": 0.7}},
           "resume": {"reused_runs": 0, "damaged_lines": []}, "provenance": ORIGIN}

LEVEL = {"nominal": 0.65, "empirical": 0.57, "wilson_ci95": [0.52, 0.61],
         "run_clustered_ci95": [0.51, 0.62], "horizon_checks": 487, "runs": 10, "errors": 0}

CALIBRATION = {"scenario": "paper-multi", "planner": "jet", "runs_per_level": 10,
               "root_seed": 0, "overrides": ["planner.chance_margin=0"], "levels": [LEVEL],
               "provenance": {**ORIGIN, "command": "jet-mj calibrate paper-multi --runs 10"}}

BOUNDS = {"sinopoli_lower_limit": 0.0793, "sinopoli_upper_limit": 0.2788,
          "sinopoli_prior_lower_limit_S": 0.2266, "sinopoli_prior_upper_limit_V": 0.6784,
          "mc_mean_within_final_bounds": True, "upper_final_minus_mean_in_se": 2.03}

COV_RESULT = {"fraction_below_0.1": 0.66, "fraction_below_0.1_se": 0.0474,
              "fraction_below_0.27": 0.87, "fraction_below_0.27_se": 0.0336,
              "mean_m2": 0.25, "mean_m2_se": 0.01,
              "paper": {"fraction_below_0.1": 0.648, "fraction_below_0.27": 0.877,
                        "mean_m2": 0.265},
              "minus_paper": {"fraction_below_0.1": 0.012, "fraction_below_0.27": -0.007,
                              "mean_m2": -0.015},
              "pass": {"fraction_below_0.1": True, "fraction_below_0.27": True,
                       "mean_m2": True},
              "bounds_m2": BOUNDS}

STUDY = {"study": "covariance", "quick": False,
         "params": {"seed": 0, "runs": 100, "horizons": 20},
         "tolerances": {"fraction_abs": 0.015, "mean_rel": 0.1},
         "results": {"0.65": COV_RESULT,
                     "0.75": {**COV_RESULT, "pass": {**COV_RESULT["pass"], "mean_m2": False},
                              "bounds_m2": {**BOUNDS, "mc_mean_within_final_bounds": False,
                                            "upper_final_minus_mean_in_se": -0.44}}},
         "calibration": {"accel_noise_q_m2_s3": 0.00925, "meas_std_m": 0.265,
                         "search": {"grid": {"q_m2_s3": [0.005, 0.01, 0.02],
                                             "meas_std_m": [0.2, 0.3], "runs": 1000,
                                             "refine_runs": 5000, "seed": 1},
                                    "grid_best": {"q_m2_s3": 0.01, "meas_std_m": 0.25,
                                                  "loss": 0.5533},
                                    "refined": {"q_m2_s3": 0.0092461, "meas_std_m": 0.26493,
                                                "loss": 0.107}}},
         "checks": {"0.65:mean_m2": True, "0.75:mean_m2": False}, "passed": False,
         "provenance": ORIGIN}


def _authority_run(excess: float, shift: float) -> dict:
    return {"excess_authority_m_s": excess, "robot_max_speed_m_s": 0.2236 + excess,
            "mean_distance_to_oi_path_m": 0.25 + shift, "mean_distance_to_oi_m": 0.5 + shift,
            "prior_mass_swept": 0.49 + shift, "prior_mass_within_radius": 0.27,
            "peak_mass_swept": 0.84, "min_distance_to_peak_m": 0.9 - shift,
            "min_distance_to_peak_at_s": 52.5, "oi_path_crossings": 7, "horizons": 30.0,
            "planned_realised_gap_m": 0.021, "planned_realised_gap_every_plan_period_m": 0.022,
            "reference_gap_m": 0.018, "planned_path_length_mean_m": 0.31,
            "realised_speed_max_m_s": 0.47, "oi_path_deviation_from_ideal_max_m": 0.05,
            "first_contact_s": None if shift else 3.6, "share_of_time_in_contact": 0.09,
            "share_of_steps_pursuit": 0.07,
            "episode_metrics": {"horizon_detect_rate": 0.72, "track_losses": 0}}


def _level(d: float, m: float, p: float, visits: float) -> dict:
    return {"runs": 2, "visits_peak_share": visits,
            "mean_distance_to_oi_path_m": {"mean": d, "standard_error": 0.008},
            "prior_mass_swept": {"mean": m, "standard_error": 0.002},
            "min_distance_to_peak_m": {"mean": p, "standard_error": None}}


def _beyond(mass: float, closer: float, beats: bool) -> dict:
    return {"prior_mass_swept": {"robot_mean": 0.426 + mass, "advantage_mean": mass,
                                 "standard_error": 0.002, "seeds_better": 2,
                                 "beats_riding": True},
            "peak_mass_swept": {"robot_mean": 0.84, "advantage_mean": 0.11,
                                "standard_error": 0.004, "seeds_better": 2,
                                "beats_riding": True},
            "min_distance_to_peak_m": {"robot_mean": 1.29 - closer, "advantage_mean": closer,
                                       "standard_error": 0.02, "seeds_better": 1,
                                       "beats_riding": beats}}


AUTHORITY = {
    "study": "control-authority", "quick": False, "duration_s": 60.0, "seeds": [0, 1],
    "params": {"peak_visit_radius_m": 0.78, "swept_radius_m": 0.78, "plan_every_s": 0.5},
    "by_authority": {"0.3": _level(0.234, 0.491, 0.89, 0.0),
                     "0.8": _level(0.263, 0.511, 0.71, 0.5)},
    "authority_steps": {"mean_distance_to_oi_path_m": [
        {"from_m_s": 0.3, "to_m_s": 0.8, "mean_difference": 0.029, "standard_error": 0.009,
         "t": 3.2345, "t_critical_95": 6.3138, "seeds_up": 2, "grows": False}],
        "prior_mass_swept": [
        {"from_m_s": 0.3, "to_m_s": 0.8, "mean_difference": 0.02, "standard_error": None,
         "t": None, "t_critical_95": 6.3138, "seeds_up": 1, "grows": True}]},
    "runs": [_authority_run(0.3, 0.0), _authority_run(0.8, 0.01)],
    "riding_reference": {"prior_mass_swept": 0.426, "peak_mass_swept": 0.729,
                         "min_distance_to_peak_m": 1.286},
    "beyond_riding": {"0.3": _beyond(0.065, 0.39, True), "0.8": _beyond(0.085, 0.58, False)},
    "claims": {"visits_peak_in_every_run": False}, "passed": False, "provenance": ORIGIN}

MULTI = {"study": "multi", "quick": False, "seed": 0, "duration_s": 40.0, "n_robots": 5,
         "n_targets": 3, "params": {"scenario": "paper-multi"},
         "discovery_time_s": [20.2, 8.9, None], "n_role_switches": 11,
         "separation": {"separation_m": 2.0, "nbv_solves": 24,
                        "solves_with_two_or_more_exploring": 19, "min_separation_m": 1.9,
                        "violations": [{"t_s": 3.0}], "held": False},
         "episode_metrics": {"tracks_confirmed": 4, "track_losses": 0,
                             "horizon_detect_rate": 0.68, "horizon_checks": 34},
         "passed": False, "provenance": ORIGIN}

BENCH = {"path_ocp": {}, "cpu": "Test CPU", "cpu_count": 2, "quick": False,
         "goals": {"g": {"description": "path OCP p95 <= 10 ms", "key": "path_ocp.p95_ms",
                         "value": 7.4, "op": "<=", "threshold": 10.0, "pass": True}},
         "provenance": ORIGIN}


def _write(tmp_path: Path, name: str, doc: dict) -> Path:
    path = tmp_path / name
    path.write_text(json.dumps(doc))
    return path


def test_each_kind_is_recognised() -> None:
    assert [kind_of(d) for d in (SUMMARY, CALIBRATION, STUDY, BENCH)] == [
        "montecarlo", "calibrate", "study", "bench"]
    with pytest.raises(ReportError):
        kind_of({"something": 1})


def test_a_summary_renders_every_planner_with_its_provenance(tmp_path: Path) -> None:
    text = render([_write(tmp_path, "summary.json", SUMMARY)])
    assert "| `jet` | 2 / 0 | 0.625 [0.470, 0.760] (40 checks) | 50 % [9, 91] |" in text
    assert "| `lawnmower` |" in text
    assert f"`{ORIGIN['command']}` at commit `abc1234` on 2026-01-01" in text


def test_the_headline_table_keeps_five_columns(tmp_path: Path) -> None:
    text = render([_write(tmp_path, "summary.json", SUMMARY)], headline=True)
    header = next(line for line in text.splitlines() if line.startswith("| planner"))
    assert header.count("|") == 6
    assert "solver failures" not in header


def test_calibration_study_and_bench_render(tmp_path: Path) -> None:
    cal = render([_write(tmp_path, "calibration.json", CALIBRATION)])
    assert "| 0.65 | 0.570 | [0.520, 0.610] | [0.510, 0.620] | 487 | 10 (0 errors) |" in cal
    assert "`--set planner.chance_margin=0`" in cal
    study = render([_write(tmp_path, "study.json", STUDY)])
    assert "| 0.65 | mean | 0.2500 m^2 | 0.0100 | 0.265 m^2 | -5.7 % | yes |" in study
    assert "| `0.65:mean_m2` | holds |" in study and "Not all hold." in study
    bench = render([_write(tmp_path, "bench.json", BENCH)])
    assert "| path OCP p95 <= 10 ms | 7.40 | <= 10 | met |" in bench
    assert "1 of 1 met" in bench
    # every figure follows, as jet-mj bench prints it, in a code block
    table = bench.split("```\n", 2)[1]
    assert table.startswith("jet-mj bench") and "path OCP warm, ours (IPOPT)" in table


def test_gospa_is_a_column_where_the_file_has_it(tmp_path: Path) -> None:
    gospa = {"gospa_mean_m_mean": 1.3216, "gospa_mean_m_ci95": [1.104, 1.551]}
    doc = {**SUMMARY, "planners": {k: {**v, **gospa} for k, v in SUMMARY["planners"].items()}}
    text = render([_write(tmp_path, "summary.json", doc)])
    assert "| track losses per tracked-OI minute | mean GOSPA (m) | solver failures |" in text
    assert "| 0.25 [0.00, 0.50] | 1.32 [1.10, 1.55] | 0.00 % (900 solves) |" in text
    assert "bootstrap for the mean loss rate, the mean GOSPA and the median)." in text
    assert "GOSPA" not in render([_write(tmp_path, "old.json", SUMMARY)])
    headline = render([_write(tmp_path, "summary.json", doc)], headline=True)
    assert "GOSPA" not in headline  # the headline keeps its five columns
    level = {**LEVEL, "gospa_mean_m": 0.8123, "gospa_mean_m_ci95": [0.7, 0.93]}
    cal = render([_write(tmp_path, "calibration.json", {**CALIBRATION, "levels": [level]})])
    assert "| mean GOSPA (m) [95 % bootstrap] |" in cal
    assert "| 487 | 10 (0 errors) | 0.81 [0.70, 0.93] |" in cal


def test_a_file_without_provenance_says_so(tmp_path: Path) -> None:
    doc = {k: v for k, v in SUMMARY.items() if k != "provenance"}
    assert "not recorded" in render([_write(tmp_path, "summary.json", doc)])


def test_blocks_are_regenerated_and_checked(tmp_path: Path) -> None:
    _write(tmp_path, "summary.json", SUMMARY)
    doc = tmp_path / "doc.md"
    doc.write_text("# Title\n\n<!-- jet-mj report --headline summary.json -->\nold table\n"
                   "<!-- end jet-mj report -->\n\nAfter.\n")
    assert stale_blocks(doc, tmp_path) == ["--headline summary.json"]
    assert regenerate(doc, tmp_path) is True
    text = doc.read_text()
    assert "old table" not in text and "| `jet` |" in text and text.endswith("\n\nAfter.\n")
    assert stale_blocks(doc, tmp_path) == []
    assert regenerate(doc, tmp_path) is False


def test_cli_report_prints_markdown_and_rejects_bad_files(tmp_path: Path, capsys) -> None:
    path = _write(tmp_path, "summary.json", SUMMARY)
    assert main(["report", str(path)]) == EXIT_OK
    assert "| `jet` |" in capsys.readouterr().out
    assert main(["report", str(tmp_path / "missing.json")]) == EXIT_BAD_INPUT
    assert "missing.json: cannot read" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    assert main(["report", str(bad)]) == EXIT_BAD_INPUT
    assert "not JSON" in capsys.readouterr().err


def test_version_and_plain_help(capsys) -> None:
    from importlib.metadata import version

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"jet-mj {version('jet-mj')}"
    with pytest.raises(SystemExit):
        main(["--help"])
    description = capsys.readouterr().out.split("\n\n")[1]
    assert "``" not in description and ":func:" not in description
    assert description.startswith("jet-mj:")


def test_covariance_study_tables(tmp_path: Path) -> None:
    path = _write(tmp_path, "study.json", STUDY)
    paper = render([path], table="paper")
    assert "Seed 0, 100 runs per `p`. Pass: a fraction within 1.5 pp" in paper
    assert "| 0.65 | fraction < 0.1 m^2 | 66.00 % | 4.74 pp | 64.8 % | +1.20 pp | yes |" in paper
    assert "| 0.65 | fraction < 0.27 m^2 | 87.00 % | 3.36 pp | 87.7 % | -0.70 pp | yes |" in paper
    assert "| 0.75 | mean | 0.2500 m^2 | 0.0100 | 0.265 m^2 | -5.7 % | no |" in paper
    assert "Sinopoli" not in paper and paper.endswith("on 2026-01-01T00:00:00+00:00.\n")
    bounds = render([path], table="bounds")
    assert ("| 0.65 | 0.0793 | 0.2500 ± 0.0100 | 0.2788 | 0.227, 0.678 | "
            "yes (2.0 SE below the upper) |") in bounds
    assert "| 0.75 | 0.0793 | 0.2500 ± 0.0100 | 0.2788 | 0.227, 0.678 | no (0.4 SE above" in bounds
    assert "`k = 20`" in bounds
    cal = render([path], table="calibration")
    assert "Grid of 3 x 2 points with 1,000 runs each" in cal and "5,000 runs, seed 1" in cal
    assert "| best grid point | 0.0100 | 0.250 | 0.55 |" in cal
    assert "| refined | 0.009246 | 0.2649 | 0.11 |" in cal
    assert "| used by the study | **0.00925** | **0.265** |  |" in cal
    # A quick run holds no noise search: no calibration table, and asking for it fails.
    quick = {**STUDY, "quick": True, "calibration": {"accel_noise_q_m2_s3": 0.00925,
                                                     "meas_std_m": 0.265}}
    qpath = _write(tmp_path, "quick.json", quick)
    assert "best grid point" not in render([qpath])
    with pytest.raises(ReportError, match="no table 'calibration' .has: paper, bounds."):
        render([qpath], table="calibration")


def test_control_authority_study_tables(tmp_path: Path) -> None:
    path = _write(tmp_path, "study.json", AUTHORITY)
    seeds = render([path], table="seeds")
    assert "Over seeds 0 to 1, 60 s per run" in seeds
    assert "| excess authority (m/s) | 0.3 | 0.8 |" in seeds
    assert "| mean distance to OI path (m) | 0.234 ± 0.008 | 0.263 ± 0.008 |" in seeds
    assert "| closest approach to the peak (m) | 0.89 | 0.71 |" in seeds  # no standard error
    assert "| runs that visit the peak (<= 0.78 m) | 0 of 2 | 1 of 2 |" in seeds
    steps = render([path], table="steps")
    assert "| quantity | step (m/s) | mean rise | standard error | t (critical 6.31) |" in steps
    assert "| distance to OI path (m) | 0.3 -> 0.8 | 0.029 | 0.009 | 3.23 | 2 of 2 | no |" in steps
    assert "| prior mass swept | 0.3 -> 0.8 | 0.020 | n/a | n/a | 1 of 2 | yes |" in steps
    first = render([path], table="seed-0")
    assert "Seed 0 (the figure):" in first
    assert "| robot top speed (m/s) | 0.524 | 1.024 |" in first
    assert "| closest approach to the peak (m) | 0.90 at 52.5 s | 0.89 at 52.5 s |" in first
    assert "| crossings of the OI's path (30 horizons) | 7 | 7 |" in first
    assert "| first robot-OI overlap (s); time overlapping | 3.6; 9 % | never; 9 % |" in first
    assert "| horizon detection rate; track losses | 0.72; 0 | 0.72; 0 |" in first
    riding = render([path], table="riding")
    assert "| excess authority (m/s) | 0.3 | 0.8 | riding on the OI |" in riding
    assert ("| prior mass swept | 0.491 (+0.065 ± 0.002, 2 of 2 seeds) | "
            "0.511 (+0.085 ± 0.002, 2 of 2 seeds) | 0.426 |") in riding
    assert ("| closest approach to the peak (m) | 0.90 (0.39 ± 0.02 closer, 1 of 2 seeds) |"
            in riding)
    assert "| beats riding on all three | yes | no |  |" in riding
    whole = render([path])
    assert all(t in whole for t in ("| quantity |", "Seed 0 (the figure)", "riding on the OI"))
    assert "| `visits_peak_in_every_run` | fails |" in whole


def test_multi_study_table(tmp_path: Path) -> None:
    text = render([_write(tmp_path, "study.json", MULTI)], table="summary")
    assert "`paper-multi`, 5 robots:" in text and "|  | seed 0, 40 s |" in text
    assert "| discovery times, OIs 0 / 1 / 2 (s) | 20.2 / 8.9 / never |" in text
    assert "| role switches | 11 |" in text
    assert "| tracks confirmed for 3 OIs; losses | 4; 0 |" in text
    assert "| NBV solves; with >= 2 exploring robots | 24; 19 |" in text
    assert "| smallest exploring-goal separation | 1.900 m, 1 violation below 2 m |" in text
    assert "| horizon detection rate | 0.68 (34 checks) |" in text


def test_a_table_is_chosen_in_the_marker_and_on_the_command_line(tmp_path: Path,
                                                                  capsys) -> None:
    _write(tmp_path, "study.json", MULTI)
    _write(tmp_path, "summary.json", SUMMARY)
    doc = tmp_path / "doc.md"
    doc.write_text("<!-- jet-mj report --table=summary study.json -->\n"
                   "<!-- end jet-mj report -->\n")
    assert regenerate(doc, tmp_path) is True
    assert "| role switches | 11 |" in doc.read_text() and stale_blocks(doc, tmp_path) == []
    assert main(["report", "--table", "summary", str(tmp_path / "study.json")]) == EXIT_OK
    assert "| role switches | 11 |" in capsys.readouterr().out
    assert main(["report", "--table", "bogus", str(tmp_path / "study.json")]) == EXIT_BAD_INPUT
    assert "no table 'bogus' (has: summary)" in capsys.readouterr().err
    with pytest.raises(ReportError, match="summary.json has no table 'summary'"):
        render([tmp_path / "summary.json"], table="summary")
    with pytest.raises(ReportError,
                       match="applies to a study.json, a summary.json or a solvers.json only"):
        render([_write(tmp_path, "calibration.json", CALIBRATION)], table="tracking")


def test_the_tracking_table_gives_each_planners_tracking_means(tmp_path: Path) -> None:
    from jet_mj.experiments.montecarlo import tracking_means

    runs = [{"gospa_mean_m": 1.0, "gospa_localisation_mean": 0.01, "gospa_missed_mean": 1.5,
             "gospa_false_mean": 0.0, "ospa_mean_m": 0.5, "siap_completeness": 0.75,
             "siap_ambiguity": 1.0, "siap_spuriousness": None,
             "siap_positional_accuracy_m": 0.1, "id_switches": [1, 0, 2],
             "fragmentations": [0, 1, 0]},
            {"gospa_mean_m": 2.0, "gospa_localisation_mean": 0.03, "gospa_missed_mean": 3.5,
             "gospa_false_mean": 0.5, "ospa_mean_m": 1.0, "siap_completeness": 0.25,
             "siap_ambiguity": 1.5, "siap_spuriousness": 0.2,
             "siap_positional_accuracy_m": 0.3, "id_switches": [0, 0, 0],
             "fragmentations": [1, 1, 1]},
            {"gospa_mean_m": None}]  # a run line from before the tracking metrics
    means = tracking_means(runs)
    assert means["runs"] == 2 and means["gospa_missed_mean"] == 2.5
    assert means["siap_spuriousness"] == 0.2  # over the run that has a value
    assert means["id_switches_per_run"] == 1.5 and means["fragmentations_per_run"] == 2.0
    gospa = {"gospa_mean_m_mean": 1.5, "gospa_mean_m_ci95": [1.0, 2.0], "tracking": means}
    doc = {**SUMMARY, "planners": {"jet": {**ROW, **gospa}, "lawnmower": ROW}}
    text = render([_write(tmp_path, "summary.json", doc)], table="tracking")
    assert ("| `jet` | 2 | 1.50 [1.00, 2.00] | 0.020 | 2.500 | 0.250 | 0.750 | 0.500 | "
            "1.250 | 0.200 | 0.200 | 1.50 | 2.00 |") in text
    assert "| `lawnmower` | 0 | n/a |" in text  # a sweep without the tracking metrics
    assert "Produced by `jet-mj montecarlo paper-multi --runs 2" in text
