"""Every metric jet-mj reports, defined once.

``metrics.json`` holds exactly the names in :data:`METRICS`. Renaming or
removing one, or changing its meaning, bumps :data:`SCHEMA_VERSION`; adding a
new one does not. :class:`EpisodeMetrics` is the one place that computes them
during an episode, from plain arrays (truth is used here, and only here).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from jet_mj.tracking_metrics import MetricsConfig, TrackingScore, TrackingStep

SCHEMA_VERSION = 1

# A confirmed track is credited to the nearest true OI within this distance.
MATCH_RADIUS_M = 1.0


@dataclass(frozen=True, kw_only=True)
class Metric:
    """One reported figure: its name, unit and meaning."""

    name: str
    unit: str
    description: str
    timing: bool = False  # depends on the machine, excluded from determinism checks


# The stages of an episode's wall time, in loop order ("other" is the remainder).
_WALL_STAGE_TEXT = {
    "sensing": "the simulated cameras (detections and their noise)",
    "estimation": "the beliefs: position fixes, the belief update (tracks and the untracked "
                  "mixture) and odometry prediction",
    "planning": "the planner's steps",
    "control": "the tracking controllers and the collision guard",
    "physics": "MuJoCo's steps",
    "recorders": "the recorders (Rerun, video)",
    "other": "the rest: OI motion, faults, metrics bookkeeping and logs",
}

# The field's tracking metrics (jet_mj.tracking_metrics): c, p, alpha and D are the
# scenario's [metrics] section; every per-step value is taken at each planning step.
_GOSPA_PART = ("in m^p (m^2 at the default p = 2): the localisation, missed and false "
               "parts sum to GOSPA^p")
_TRACKING_METRICS: tuple[Metric, ...] = (
    Metric(name="gospa_mean_m", unit="m",
           description="mean over the planning steps of GOSPA (cut-off metrics.gospa_c_m, "
                       "order metrics.gospa_p, metrics.gospa_alpha) between the true OIs "
                       "present and the confirmed tracks' positions"),
    Metric(name="gospa_final_m", unit="m", description="GOSPA at the last planning step"),
    *(Metric(name=f"gospa_{part}_{when}", unit="m^p",
             description=f"{'mean over the steps' if when == 'mean' else 'last step'} of "
                         f"GOSPA's {what} part, {_GOSPA_PART}")
      for part, what in (("localisation", "localisation (sum of d^p over the assigned "
                                          "pairs closer than c)"),
                         ("missed", "missed-OI (c^p / alpha per missed OI)"),
                         ("false", "false-track (c^p / alpha per false track)"))
      for when in ("mean", "final")),
    Metric(name="ospa_mean_m", unit="m",
           description="mean over the planning steps of OSPA (cut-off metrics.ospa_c_m, "
                       "order metrics.ospa_p)"),
    Metric(name="siap_completeness", unit="",
           description="SIAP completeness: OI-steps with an associated track / OI-steps "
                       "(association within metrics.siap_association_m; null without OIs)"),
    Metric(name="siap_ambiguity", unit="",
           description="SIAP ambiguity: associated track-steps / associated OI-steps, 1 "
                       "without duplicate tracks (null if no OI was ever associated)"),
    Metric(name="siap_spuriousness", unit="",
           description="SIAP spuriousness: track-steps associated with no OI / track-steps "
                       "(null without a confirmed track)"),
    Metric(name="siap_positional_accuracy_m", unit="m",
           description="SIAP positional accuracy: mean distance between associated tracks "
                       "and their OIs over the associated track-steps (null without one)"),
    Metric(name="id_switches", unit="count",
           description="per true OI, the steps at which its associated track id differs "
                       "from the one at its last associated step"),
    Metric(name="fragmentations", unit="count",
           description="per true OI, the associated -> unassociated -> associated "
                       "interruptions of its association"),
)

METRICS: tuple[Metric, ...] = (
    Metric(name="schema_version", unit="", description="version of this metric schema"),
    Metric(name="digest", unit="",
           description="first 16 hex digits of the SHA-256 of the other non-timing metrics "
                       "as canonical JSON (metrics_digest): equal digests, identical runs"),
    Metric(name="scenario", unit="", description="scenario name"),
    Metric(name="seed", unit="", description="root seed of the run"),
    Metric(name="planner", unit="", description="planner name"),
    Metric(name="duration_s", unit="s", description="simulated time of the episode"),
    Metric(name="n_robots", unit="", description="number of robots n"),
    Metric(name="n_targets", unit="", description="number of OIs m"),
    Metric(name="controller_rmse_m", unit="m",
           description="RMS distance between each robot's true position and its reference, "
                       "over every control tick of every robot"),
    Metric(name="controller_max_error_m", unit="m",
           description="largest distance between a robot and its reference position"),
    Metric(name="localization_rmse_m", unit="m",
           description="RMS distance between each robot's estimated and true position, "
                       "sampled every dt"),
    Metric(name="localization_nees_mean", unit="",
           description="mean normalised estimation error squared of the robot pose "
                       "(x, y, theta); 3 for a consistent filter"),
    Metric(name="detections", unit="count", description="camera detections, clutter included"),
    Metric(name="false_alarms", unit="count", description="clutter detections (truth-labelled)"),
    Metric(name="measurements_gated_out", unit="count",
           description="detections that neither updated nor started a track"),
    Metric(name="tracks_confirmed", unit="count", description="tracks confirmed"),
    Metric(name="track_losses", unit="count",
           description="confirmed tracks lost (covariance above loss_threshold_m2, or unseen "
                       "for loss_timeout_s) and handed back to the untracked belief"),
    Metric(name="track_loss_rate_per_min", unit="1/min",
           description="track_losses per tracked-OI minute (the time integral of the number "
                       "of confirmed tracks)"),
    Metric(name="discovery_time_s", unit="s",
           description="per true OI, time of the first confirmed track within 1 m of it "
                       "(null if never); 0 for OIs that start tracked"),
    Metric(name="all_discovered_time_s", unit="s",
           description="time by which every OI had been discovered (null if some never was)"),
    Metric(name="tracked_at_end", unit="",
           description="per true OI, whether a confirmed track within 1 m of it exists at "
                       "the end"),
    Metric(name="cov_norm_mean_m2", unit="m^2",
           description="mean spectral norm of confirmed tracks' position covariance, sampled "
                       "every dt (null without a confirmed track)"),
    Metric(name="cov_norm_p95_m2", unit="m^2",
           description="95th percentile of the same (null without a confirmed track)"),
    Metric(name="tracking_rmse_m", unit="m",
           description="RMS distance between confirmed tracks' position estimates and the "
                       "true OIs they were credited to at confirmation, sampled every dt "
                       "(null without a credited track); missed OIs and false tracks do "
                       "not enter it: gospa_mean_m counts them"),
    *_TRACKING_METRICS,
    Metric(name="horizon_checks", unit="count",
           description="(horizon end, assigned track) pairs: at every t = kT (k >= 1), each "
                       "track that had an assigned robot at t - dt"),
    Metric(name="horizon_detect_rate", unit="",
           description="fraction of horizon_checks in which the assigned robot detected the "
                       "track's OI at that step: the empirical counterpart of 1 - alpha "
                       "(null without checks)"),
    Metric(name="horizon_checks_hybrid", unit="count",
           description="the horizon_checks whose robot was in JET's hybrid pursuit at t - dt "
                       "(its pair was infeasible at the last NBV solve); 0 for the baselines"),
    Metric(name="horizon_detect_rate_hybrid", unit="",
           description="horizon_detect_rate over the hybrid checks only (null without them)"),
    Metric(name="horizon_detect_rate_constrained", unit="",
           description="horizon_detect_rate over the other checks: for JET, the pairs the "
                       "chance constraint was planned for (null without them)"),
    Metric(name="role_switches", unit="count",
           description="changes of a robot's assignment (track id or none) between "
                       "consecutive planning steps"),
    Metric(name="constraint_slack_min", unit="",
           description="smallest predicted P(detect) minus the planned level (1 - alpha, "
                       "plus planner.chance_margin) over the NBV solutions (null for "
                       "planners without a chance constraint)"),
    Metric(name="hybrid_fallbacks", unit="count",
           description="planning steps in which a robot pursued its OI because its chance "
                       "constraint was infeasible (robot-steps)"),
    Metric(name="infeasible_pairs", unit="count",
           description="assigned (robot, track) pairs found infeasible by the feasibility check"),
    Metric(name="solver_failures", unit="count",
           description="NBV and path solves that failed and fell back"),
    Metric(name="solver_solves", unit="count", description="NBV and path solves attempted"),
    Metric(name="path_goal_retargets", unit="count",
           description="path solves whose NBV point was out of reach from the robot's pose in "
                       "the time left, so the path ended at the closest reachable point "
                       "(status retargeted); 0 without a path OCP"),
    Metric(name="path_keepout_dropped", unit="count",
           description="path solves re-run without the moving keep-out discs because they made "
                       "the problem infeasible; 0 without a path OCP"),
    Metric(name="path_limits_dropped", unit="count",
           description="path solves re-run without the dynamic (wheel-acceleration and "
                       "lateral) limits, and the keep-out, because the problem stayed "
                       "infeasible without the keep-out; 0 without a path OCP"),
    Metric(name="path_solves", unit="count",
           description="path OCP solves (every robot, every dt); 0 without a path OCP"),
    Metric(name="path_rti_steps", unit="count",
           description="path solves answered by real-time iterations (planner.path_solver = "
                       "rti); 0 with ipopt or without a path OCP"),
    Metric(name="path_rti_fallbacks", unit="count",
           description="real-time iterations whose KKT residual stayed above its threshold, "
                       "so IPOPT solved the step from the same warm start; 0 with ipopt or "
                       "without a path OCP"),
    Metric(name="untracked_components_mean", unit="count",
           description="mean number of primary components of the untracked-OI mixture"),
    Metric(name="belief_update_ms_p50", unit="ms",
           description="median wall time of one untracked-belief step (predict + negative "
                       "update + reduction)", timing=True),
    Metric(name="planner_ms_p50", unit="ms", description="median wall time of a planning step",
           timing=True),
    Metric(name="planner_ms_p95", unit="ms", description="95th percentile of the same",
           timing=True),
    Metric(name="planner_ms_max", unit="ms", description="largest planning step", timing=True),
    Metric(name="planner_nbv_ms_p50", unit="ms",
           description="median wall time of the assignment + NBV stage, over the steps that "
                       "ran it", timing=True),
    Metric(name="planner_path_ms_p50", unit="ms",
           description="median wall time of all robots' path solves in a step", timing=True),
    Metric(name="guard_limited_s", unit="s",
           description="robot-seconds in which the collision guard cut a robot's speed"),
    Metric(name="robot_oi_contact_s", unit="s",
           description="robot-seconds in which a robot touched an OI in physics"),
    Metric(name="robot_robot_contact_s", unit="s",
           description="robot-seconds in which a robot touched another robot in physics"),
    Metric(name="mujoco_warnings", unit="count",
           description="MuJoCo warnings raised during the episode, summed over kinds"),
    Metric(name="rejected_measurements", unit="count",
           description="detections and position fixes the belief's input gate rejected "
                       "before any filter saw them (non-finite, covariance not positive "
                       "definite, beyond the sensor's reach, fix outside the arena)"),
    Metric(name="unassigned_track_seconds", unit="s",
           description="time integral of the number of confirmed tracks no robot was "
                       "assigned to (more tracks than working robots, or a planner that "
                       "did not assign them)"),
    Metric(name="faults", unit="",
           description="one entry per injected fault ([[faults]]): kind, start_s, "
                       "duration_s, its own fields and its counters (jet_mj.faults)"),
    Metric(name="wall_time_s", unit="s", description="wall-clock time of the episode loop",
           timing=True),
    *(Metric(name=f"wall_{stage}_s", unit="s", description=f"wall-clock time of the episode "
             f"loop spent in {what}", timing=True) for stage, what in _WALL_STAGE_TEXT.items()),
    Metric(name="realtime_factor", unit="",
           description="simulated seconds per wall-clock second", timing=True),
)

METRIC_NAMES = tuple(m.name for m in METRICS)

#: Where an episode's wall time goes (``wall_<stage>_s``); they sum to ``wall_time_s``.
WALL_STAGES = tuple(_WALL_STAGE_TEXT)


def wall_breakdown(values: dict[str, Any]) -> str:
    """One line: each stage's share of ``wall_time_s``, largest first (e.g. ``planning 73 %``)."""
    total = values.get("wall_time_s") or 0.0
    shares = [(values.get(f"wall_{k}_s", 0.0) / total if total > 0 else 0.0, k)
              for k in WALL_STAGES]
    return ", ".join(f"{k} {100 * f:.0f} %" for f, k in sorted(shares, reverse=True)
                     if f >= 0.005)


def validate_metrics(values: dict[str, Any]) -> dict[str, Any]:
    """Check that ``values`` has exactly the defined names and no NaN or inf."""
    missing = set(METRIC_NAMES) - set(values)
    extra = set(values) - set(METRIC_NAMES)
    if missing or extra:
        raise ValueError(f"metrics: missing {sorted(missing)}, undefined {sorted(extra)}")
    for name, value in values.items():
        items = value if isinstance(value, list) else [value]
        if any(isinstance(v, float) and not math.isfinite(v) for v in items):
            raise ValueError(f"metrics.{name} = {value}: not finite")
    return {name: values[name] for name in METRIC_NAMES}


TIMING_METRICS = frozenset(m.name for m in METRICS if m.timing)
"""The machine-dependent metrics (wall times, ``*_ms``, ``realtime_factor``)."""

DIGEST_KEY = "digest"
#: The path OCP's health counters. ``metrics.json`` files without the tracking metrics
#: have none, so ``jet_mj.bench.reference_code_digest`` leaves them out; the bench's
#: reference digests (``jet_mj.bench.REFERENCE_DIGESTS``) cover them.
PATH_HEALTH_METRICS = ("path_goal_retargets", "path_keepout_dropped", "path_limits_dropped",
                       "path_solves", "path_rti_steps", "path_rti_fallbacks")
# Metrics added after files were first written: a metrics.json may lack them.
#: The field's tracking metrics (jet_mj.tracking_metrics), which the bench's reference
#: digests cover as well (see jet_mj.bench.REFERENCE_DIGESTS).
TRACKING_METRICS = tuple(m.name for m in _TRACKING_METRICS)
_ADDED_LATER = frozenset({DIGEST_KEY, *(f"wall_{k}_s" for k in WALL_STAGES),
                          *PATH_HEALTH_METRICS, *TRACKING_METRICS})


def deterministic_part(values: dict[str, Any]) -> dict[str, Any]:
    """The metrics that must repeat bit for bit for the same seed (timings dropped)."""
    return {k: v for k, v in values.items() if k not in TIMING_METRICS}


def canonical_json(values: dict[str, Any]) -> str:
    """``values`` as canonical JSON: sorted keys, no spaces, shortest float repr, no NaN."""
    return json.dumps(values, sort_keys=True, separators=(",", ":"), allow_nan=False,
                      ensure_ascii=True)


def metrics_digest(values: dict[str, Any], *, without: Iterable[str] = ()) -> str:
    """First 16 hex digits of the SHA-256 of the metrics without timings (and without
    ``digest`` itself), as :func:`canonical_json`. Two runs with the same digest have
    bit-identical non-timing metrics.

    ``without`` leaves further names out: the digest of the metrics an older version
    wrote, to compare against a digest it recorded.
    """
    skip = {DIGEST_KEY, *without}
    body = {k: v for k, v in deterministic_part(values).items() if k not in skip}
    return hashlib.sha256(canonical_json(body).encode("ascii")).hexdigest()[:16]


def with_digest(values: dict[str, Any]) -> dict[str, Any]:
    """``values`` plus its :func:`metrics_digest`, validated."""
    return validate_metrics({**values, DIGEST_KEY: metrics_digest(values)})


class MetricsFileError(ValueError):
    """A ``metrics.json`` is missing, truncated, not JSON or not a metrics object.

    The message is one line: ``path[:line:column]: what is wrong``.
    """


def load_metrics(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a ``metrics.json`` back, checking it whole.

    Raises :class:`MetricsFileError` for a missing or unreadable file, a file
    that is empty, truncated or not JSON (with the line and column where
    parsing stopped), NaN or infinity, anything but an object, another
    ``schema_version``, undefined or missing names (only ``digest``, the
    ``wall_<stage>_s`` timings, the path-health counters and the tracking
    metrics of :data:`TRACKING_METRICS` may be absent, in files written before
    they existed), and a stored ``digest`` that does not match the contents
    (the file was edited or corrupted).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MetricsFileError(f"{p}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MetricsFileError(f"{p}: cannot read ({exc})".splitlines()[0]) from None
    if not text.strip():
        raise MetricsFileError(f"{p}: empty file")

    def _no_constant(name: str) -> Any:
        raise ValueError(f"{name} is not allowed in metrics")

    try:
        values = json.loads(text, parse_constant=_no_constant)
    except json.JSONDecodeError as exc:
        body = text.rstrip()
        cut = exc.pos >= len(body) or exc.msg.startswith("Unterminated string") or \
            not body.endswith(("}", "]"))
        why = "truncated" if cut else "not valid JSON"
        raise MetricsFileError(f"{p}:{exc.lineno}:{exc.colno}: {why} ({exc.msg})") from None
    except ValueError as exc:
        raise MetricsFileError(f"{p}: {exc}") from None
    if not isinstance(values, dict):
        raise MetricsFileError(f"{p}: expected a JSON object, got {type(values).__name__}")
    if values.get("schema_version") != SCHEMA_VERSION:
        raise MetricsFileError(f"{p}: schema_version {values.get('schema_version')!r}, "
                               f"expected {SCHEMA_VERSION}")
    extra = sorted(set(values) - set(METRIC_NAMES))
    if extra:
        raise MetricsFileError(f"{p}: undefined names {extra}")
    missing = sorted(set(METRIC_NAMES) - set(values) - _ADDED_LATER)
    if missing:
        raise MetricsFileError(f"{p}: missing names {missing}")
    stored = values.get(DIGEST_KEY)
    if stored is not None and stored != metrics_digest(values):
        raise MetricsFileError(f"{p}: digest {stored!r} does not match the contents "
                               f"({metrics_digest(values)!r}): edited or corrupted")
    return values


def _percentile(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else 0.0


@dataclass(frozen=True, kw_only=True)
class RoleSwitch:
    """A robot changed what it serves: ``before`` / ``after`` are track ids or None."""

    t_s: float
    robot: int
    before: int | None
    after: int | None


class EpisodeMetrics:
    """Accumulates every metric over one episode.

    Parameters
    ----------
    n_robots, n_targets : team and OI counts.
    dt_s : planning period, s.
    horizon_s : the horizon ``T`` on which horizon checks are made, s.
    initially_tracked : OIs start tracked (discovered at 0).
    tracking : the parameters of the tracking metrics (the scenario's ``[metrics]``).
    """

    def __init__(self, *, n_robots: int, n_targets: int, dt_s: float, horizon_s: float,
                 initially_tracked: bool, tracking: MetricsConfig | None = None) -> None:
        self.n, self.m, self.dt = n_robots, n_targets, dt_s
        self.horizon_steps = max(int(round(horizon_s / dt_s)), 1)
        self._ctrl_sq, self._ctrl_max, self._ctrl_n = 0.0, 0.0, 0
        self._loc_sq, self._loc_nees, self._loc_n = 0.0, 0.0, 0
        self.detections = self.false_alarms = 0
        self.discovery: list[float | None] = [0.0 if initially_tracked else None] * n_targets
        self.track_truth: dict[int, int] = {}
        self._cov_norms: list[float] = []
        self._trk_sq, self._trk_n = 0.0, 0
        self._tracking = TrackingScore(n_targets, tracking)
        #: The tracking metrics of the last :meth:`tracks` step (None before it).
        self.last_tracking: TrackingStep | None = None
        self._tracked_s = 0.0
        self._tracked_now: set[int] = set()
        self.horizon_hits, self.horizon_checks = 0, 0
        self._hybrid_hits, self._hybrid_checks = 0, 0
        self._last_roles: tuple[str, ...] = ()
        self.role_switches: list[RoleSwitch] = []
        self._last_assignment: dict[int, int] | None = None
        self._planner_ms: list[float] = []
        self._nbv_ms: list[float] = []
        self._path_ms: list[float] = []
        self._belief_ms: list[float] = []
        self._components: list[int] = []
        self._slack_min: float | None = None
        self._unassigned_s = 0.0
        self.oi_events: list[tuple[float, int, str]] = []
        self._guard_s = self._oi_contact_s = self._robot_contact_s = 0.0

    # -- observations -----------------------------------------------------------

    def control_tick(self, tracking_error_m: np.ndarray) -> None:
        """Distance of each robot from its reference at one control tick, m."""
        self._ctrl_sq += float(np.sum(tracking_error_m**2))
        self._ctrl_max = max(self._ctrl_max, float(np.max(tracking_error_m)))
        self._ctrl_n += len(tracking_error_m)

    def contacts(self, guard_slowed: np.ndarray, touch_oi: np.ndarray,
                 touch_robot: np.ndarray, dt_s: float) -> None:
        """Per robot at one control tick: guard active, touching an OI, touching a robot."""
        self._guard_s += dt_s * int(np.count_nonzero(guard_slowed))
        self._oi_contact_s += dt_s * int(np.count_nonzero(touch_oi))
        self._robot_contact_s += dt_s * int(np.count_nonzero(touch_robot))

    def localization(self, pose_error: np.ndarray, pose_covs: np.ndarray) -> None:
        """Estimated minus true poses (n, 3), heading error wrapped; covariances (n, 3, 3)."""
        self._loc_sq += float(np.sum(pose_error[:, :2] ** 2))
        weighted = np.linalg.solve(pose_covs, pose_error[..., None])[..., 0]
        self._loc_nees += float(np.einsum("ni,ni->", pose_error, weighted))
        self._loc_n += len(pose_error)

    def sensing(self, sources: list[int]) -> None:
        """The true sources of this scan's detections (-1 for clutter)."""
        self.detections += len(sources)
        self.false_alarms += sum(1 for s in sources if s < 0)

    def confirmed(self, t_s: float, track_id: int, position_m: np.ndarray,
                  true_positions: np.ndarray) -> None:
        """A track was confirmed: credit it to the nearest undiscovered true OI."""
        gaps = np.hypot(*(np.asarray(true_positions) - position_m).T) if self.m else []
        for j in np.argsort(gaps):
            if gaps[j] < MATCH_RADIUS_M:
                self.track_truth[track_id] = int(j)
                self.oi_events.append((t_s, int(j), "confirmed"))
                if self.discovery[j] is None:
                    self.discovery[j] = t_s
                break

    def lost(self, t_s: float, track_id: int) -> None:
        """A confirmed track was lost (for the OI's event history)."""
        j = self.track_truth.get(track_id)
        if j is not None:
            self.oi_events.append((t_s, j, "lost"))

    def unassigned(self, track_ids: list[int], assignment: dict[int, int]) -> None:
        """The confirmed tracks at one planning step and the plan's robot -> track map."""
        served = set(assignment.values())
        self._unassigned_s += sum(1 for tid in track_ids if tid not in served) * self.dt

    def tracks(self, track_ids: list[int], position_means: np.ndarray,
               position_covs: np.ndarray, true_positions: np.ndarray,
               present: np.ndarray | None = None) -> None:
        """The confirmed tracks at one planning step; ``present`` (m,) marks the OIs in the
        arena (None: all), the truth the tracking metrics compare with."""
        self.last_tracking = self._tracking.step(true_positions, track_ids, position_means,
                                                 present)
        self._tracked_s += len(track_ids) * self.dt
        self._tracked_now = set()
        for tid, mu, cov in zip(track_ids, position_means, position_covs, strict=True):
            self._cov_norms.append(float(np.linalg.norm(cov, 2)))
            j = self.track_truth.get(tid)
            if j is not None:
                self._trk_sq += float(np.sum((mu - true_positions[j]) ** 2))
                self._trk_n += 1
                if np.hypot(*(mu - true_positions[j])) < MATCH_RADIUS_M:
                    self._tracked_now.add(j)

    def horizon_step(self, step_index: int, detected_pairs: set[tuple[int, int]]) -> None:
        """At every ``t = kT``, check each assigned track against ``(robot, true OI)`` pairs."""
        if step_index == 0 or step_index % self.horizon_steps or not self._last_assignment:
            return
        for robot, tid in self._last_assignment.items():
            j = self.track_truth.get(tid)
            hit = int(j is not None and (robot, j) in detected_pairs)
            self.horizon_checks += 1
            self.horizon_hits += hit
            if robot < len(self._last_roles) and self._last_roles[robot].startswith("pursuit"):
                self._hybrid_checks += 1
                self._hybrid_hits += hit

    def plan(self, t_s: float, assignment: dict[int, int], planner_ms: float,
             stats: dict[str, Any], roles: tuple[str, ...] = ()) -> None:
        """One planning step: its assignment, wall time, the planner's stage stats and roles."""
        if self._last_assignment is not None:
            for robot in range(self.n):
                before, after = self._last_assignment.get(robot), assignment.get(robot)
                if before != after:
                    self.role_switches.append(RoleSwitch(t_s=t_s, robot=robot, before=before,
                                                         after=after))
        self._last_assignment = dict(assignment)
        self._last_roles = tuple(roles)
        self._planner_ms.append(planner_ms)
        if "nbv_ms" in stats:
            self._nbv_ms.append(float(stats["nbv_ms"]))
        if "path_ms" in stats:
            self._path_ms.append(float(stats["path_ms"]))
        if stats.get("constraint_slack_min") is not None:
            slack = float(stats["constraint_slack_min"])
            self._slack_min = slack if self._slack_min is None else min(self._slack_min, slack)

    def belief(self, update_ms: float, n_components: int) -> None:
        """One untracked-belief step: wall time and mixture size."""
        self._belief_ms.append(update_ms)
        self._components.append(n_components)

    # -- result -------------------------------------------------------------------

    def finish(self, *, header: dict[str, Any], track_counters: Any,
               planner_summary: dict[str, float], mujoco_warnings: int,
               wall_time_s: float, rejected_measurements: int = 0,
               faults: list[dict[str, Any]] | None = None,
               stage_wall_s: dict[str, float] | None = None) -> dict[str, Any]:
        """Every metric, validated against :data:`METRICS`.

        ``stage_wall_s`` maps the stages of :data:`WALL_STAGES` but ``"other"`` to
        their wall-clock seconds; ``wall_other_s`` is what the rest leave of
        ``wall_time_s``.
        """
        stage_wall_s = stage_wall_s or {}
        found = [t for t in self.discovery if t is not None]
        duration = header["duration_s"]
        return with_digest({
            **header,
            "controller_rmse_m": math.sqrt(self._ctrl_sq / max(self._ctrl_n, 1)),
            "controller_max_error_m": self._ctrl_max,
            "localization_rmse_m": math.sqrt(self._loc_sq / max(self._loc_n, 1)),
            "localization_nees_mean": self._loc_nees / max(self._loc_n, 1),
            "detections": self.detections,
            "false_alarms": self.false_alarms,
            "measurements_gated_out": int(track_counters.gated_out),
            "tracks_confirmed": int(track_counters.confirmed),
            "track_losses": int(track_counters.lost),
            "track_loss_rate_per_min": (track_counters.lost / (self._tracked_s / 60.0)
                                        if self._tracked_s > 0 else 0.0),
            "discovery_time_s": list(self.discovery),
            "all_discovered_time_s": max(found) if self.m and len(found) == self.m else None,
            "tracked_at_end": [j in self._tracked_now for j in range(self.m)],
            # null, not 0.0, without a track: no value, not a perfect one.
            "cov_norm_mean_m2": float(np.mean(self._cov_norms)) if self._cov_norms else None,
            "cov_norm_p95_m2": _percentile(self._cov_norms, 95) if self._cov_norms else None,
            "tracking_rmse_m": math.sqrt(self._trk_sq / self._trk_n) if self._trk_n else None,
            **self._tracking.episode_metrics(),
            "horizon_checks": self.horizon_checks,
            "horizon_detect_rate": (self.horizon_hits / self.horizon_checks
                                    if self.horizon_checks else None),
            "horizon_checks_hybrid": self._hybrid_checks,
            "horizon_detect_rate_hybrid": (self._hybrid_hits / self._hybrid_checks
                                           if self._hybrid_checks else None),
            "horizon_detect_rate_constrained": (
                (self.horizon_hits - self._hybrid_hits)
                / (self.horizon_checks - self._hybrid_checks)
                if self.horizon_checks > self._hybrid_checks else None),
            "role_switches": len(self.role_switches),
            "constraint_slack_min": self._slack_min,
            "hybrid_fallbacks": int(planner_summary.get("hybrid_fallbacks", 0)),
            "infeasible_pairs": int(planner_summary.get("infeasible_pairs", 0)),
            "solver_failures": int(planner_summary.get("solver_failures", 0)),
            "solver_solves": int(planner_summary.get("solver_solves", 0)),
            "path_goal_retargets": int(planner_summary.get("goal_retargets", 0)),
            "path_keepout_dropped": int(planner_summary.get("keepout_dropped", 0)),
            "path_limits_dropped": int(planner_summary.get("limits_dropped", 0)),
            "path_solves": int(planner_summary.get("path_solves", 0)),
            "path_rti_steps": int(planner_summary.get("path_rti_steps", 0)),
            "path_rti_fallbacks": int(planner_summary.get("path_rti_fallbacks", 0)),
            "untracked_components_mean": (float(np.mean(self._components))
                                          if self._components else 0.0),
            "belief_update_ms_p50": _percentile(self._belief_ms, 50),
            "planner_ms_p50": _percentile(self._planner_ms, 50),
            "planner_ms_p95": _percentile(self._planner_ms, 95),
            "planner_ms_max": max(self._planner_ms, default=0.0),
            "planner_nbv_ms_p50": _percentile(self._nbv_ms, 50),
            "planner_path_ms_p50": _percentile(self._path_ms, 50),
            "guard_limited_s": self._guard_s,
            "robot_oi_contact_s": self._oi_contact_s,
            "robot_robot_contact_s": self._robot_contact_s,
            "mujoco_warnings": mujoco_warnings,
            "rejected_measurements": int(rejected_measurements),
            "unassigned_track_seconds": round(self._unassigned_s, 9),
            "faults": list(faults or []),
            "wall_time_s": wall_time_s,
            **{f"wall_{k}_s": stage_wall_s.get(k, 0.0) for k in WALL_STAGES[:-1]},
            # Not clamped: the stages are disjoint parts of the loop, so a negative
            # remainder would be a timing bug for the tests to see.
            "wall_other_s": wall_time_s - sum(stage_wall_s.get(k, 0.0)
                                              for k in WALL_STAGES[:-1]),
            "realtime_factor": duration / wall_time_s if wall_time_s > 0 else 0.0,
        })
