r"""Performance benchmark of jet-mj (``jet-mj bench --out DIR`` -> ``DIR/bench.json``).

Five measurements, all with :func:`time.perf_counter` (wall time; medians are
the headline figures). The machine this was written on has 2 cores shared
with other jobs, so every figure carries the load average seen while it ran.

1. **Low-level path OCP: RTI, IPOPT and DRAKE + SNOPT** (``path_ocp``). The
   same receding-horizon sequence of problems is solved by
   :class:`~jet_mj.planning.path.PathOptimizer` at JET's default (real-time
   iterations from the shifted primal-dual solution, IPOPT for cold starts and
   for steps that miss the KKT thresholds; the headline ``median_ms``), by an
   IPOPT twin (``solver = "ipopt"``, a converged solve of every call:
   ``ipopt_median_ms``, ``rti_over_ipopt_median`` and the objective gap
   ``objective_gap``) and by :class:`DrakePathOCP`, a
   pydrake ``MathematicalProgram`` of the identical transcription solved by
   SNOPT (warm-started from its own shifted primal solution; Drake passes no
   multipliers to SNOPT). "Identical" means: the same decision vector (per
   interval the knot pose and the two wheel rates, then the final pose and
   four L1 slacks), the same exact-arc unicycle between knots (``sinc`` with
   the same Taylor switch at ``|z| < 0.1``), the same Simpson quadrature of
   ``J_LL`` with arc midpoints, the same regulariser, the same wheel-rate
   bounds, ``v >= 0``, arena box on interior knots, the terminal equality with
   L1 slacks and the same penalty, the same mixture (both get the same
   pre-pruned ``max_components``-component mixture, so no pruning choice can
   differ) and, for cold solves, the same turn-then-drive initial guess. The
   DRAKE side is written independently in NumPy (closed-form gradients); it is
   checked against ours by evaluating ``J_LL`` of our solutions
   (``transcription_check_max_rel``). Costs and constraints that are linear or
   quadratic are native Drake bindings; ``J_LL`` and the arc dynamics are
   Python evaluators (pydrake hands them ``AutoDiffXd`` arrays), which is
   what pydrake offers for a parameterised nonlinear cost. The time spent
   inside those Python callbacks is measured and reported
   (``drake_callback_share``) so the solver's own share is visible.
   Problems: poses, NBV goals and beliefs of a recorded paper-multi episode;
   the robot then moves along our plan by ``dt`` per step with 3 mm / 9 mrad
   of pose noise, the horizon shrinking from the time left to 0.2 s.
2. **Full JET cycle** (``cycle``, ``step``): :class:`~jet_mj.planning.jet.JetPlanner`
   states recorded from short episodes (the episode is given a planner and a
   belief that keep their inputs) are replayed in order on a pristine planner; the
   planning step (assignment + NBV + every robot's path) is ``cycle``, and
   ``step`` adds the team belief update (tracks + untracked GM predict,
   negative update and reduction) of the same instant. ``n`` robots in
   {1, 5, 10, 20} with ``m = min(3, n)`` OIs, all tracked from the start
   (``targets.initially_tracked``); robots beyond paper-multi's five are
   placed in further rows of five, 1 m apart, behind its start line, in the
   same 12 m x 12 m arena, and each ``n`` is a real episode of its own.
3. **Belief step against the mixture size** (``belief``): predict + one
   negative update per robot + reduction, for ``max_components`` in
   {16, 32, 64, 96}, along the robot poses of the recorded episode.
4. **Episode real-time factor** (``episode``): paper-multi, 60 s, physics,
   sensing, estimation and planning; without recorders, with the Rerun
   recorder, and with the video recorder; once more with the path OCP's
   derivative functions interpreted instead of compiled (:mod:`jet_mj.codegen`).
   The episodes run the shipped default configuration, and every run's metrics
   digest is checked against this code's episode at that default
   (``episode.results_unchanged``, :data:`REFERENCE_DIGESTS`).
5. **Monte Carlo scaling** (``montecarlo``): the same 8 runs of 20 s with 1
   and 2 worker processes, and the fixed start-up of one spawned worker
   (imports and the planner's first build), which short runs cannot amortise.

Goals (reported, never asserted): see :data:`GOALS`.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import datetime as _dt
import math
import os
import platform
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from jet_mj import interrupts
from jet_mj.bench_figure import BENCH_FIGURE, plot_bench
from jet_mj.bench_goals import GOALS, format_value, lookup
from jet_mj.environment import environment_difference, numerical_environment
from jet_mj.metrics import (  # numpy only: MuJoCo is not loaded yet
    PATH_HEALTH_METRICS,
    TRACKING_METRICS,
    WALL_STAGES,
    metrics_digest,
    wall_breakdown,
)
from jet_mj.record.figures import save_figure

__all__ = ["BENCH_FIGURE", "DrakePathOCP", "GOALS", "REQUIRED_KEYS", "drake_status",
           "format_table", "lookup", "run_bench"]

BENCH_FILE = "bench.json"
SCHEMA_VERSION = 1

# Keys (dotted paths) every bench.json has; DRAKE and video ones may be null with a reason.
REQUIRED_KEYS = (
    "path_ocp.median_ms",
    "path_ocp.drake_snopt_median_ms",
    "cycle.n5.p50_ms",
    "cycle.n5.p95_ms",
    "cycle.n20.p50_ms",
    "step.n5.p50_ms",
    "episode.realtime_factor",
)
NULLABLE_KEYS = ("path_ocp.drake_snopt_median_ms",)

@dataclass(frozen=True)
class ReferenceDigest:
    """A metrics digest of the bench's episode and the environment it was made on.

    Attributes
    ----------
    duration_s : the episode's duration, s (paper-multi at its shipped default, seed 0).
    digest : the episode's metrics digest (``digest`` in its ``metrics.json``).
    environment : :func:`jet_mj.environment.numerical_environment` where it was made.
    reference_code_digest : for an entry taken from another code, the digest that code
        wrote over its own metrics (:func:`reference_code_digest`); ``None`` for an
        entry this code makes.
    """

    duration_s: float
    digest: str
    environment: Mapping[str, str]
    reference_code_digest: str | None = None


# The results of the bench's episode: metrics digests of paper-multi (seed 0) at its
# shipped default configuration (planner.path_solver = "rti", estimation.track_walls =
# true), made by this code with `jet-mj run paper-multi --duration D --seed 0` (the
# `digest` of its metrics.json, over every metric but the timings). Every episode the
# bench runs (plain, with Rerun, interpreted, pooled) is checked against the entry of its
# duration and environment (episode.results_unchanged): a change that alters results shows
# as same_as_reference: false. Such changes are allowed; their quality is judged by paired
# statistics (`jet-mj compare-solvers`, docs/solvers.md), and a change meant to alter
# results regenerates these entries with the command above. The entries are this code's
# own episodes, so no other code's digest stands beside them (reference_code_digest is
# None). A digest repeats only on its own numerical environment (jet_mj.environment):
# where none is recorded, the bench reports the difference instead of a result; add an
# entry by running the command above on that environment.
_LOCKED_AVX2 = {"mujoco": "4.0.1", "numpy": "2.4.6", "scipy": "1.17.1", "casadi": "3.8.2",
                "blas_core": "Haswell", "machine": "x86_64"}
REFERENCE_DIGESTS: tuple[ReferenceDigest, ...] = (
    ReferenceDigest(1.0, "0b48291ebf7de803", _LOCKED_AVX2),
    ReferenceDigest(60.0, "05336643ff737183", _LOCKED_AVX2),
)
# What metrics.json files written before the tracking metrics reported as 0.0 where there
# is no track (the metrics say null).
_NULL_WITHOUT_TRACKS = ("tracking_rmse_m", "cov_norm_mean_m2", "cov_norm_p95_m2")
# Scenario overrides of the bench's episodes: none, they run the shipped default, the
# configuration REFERENCE_DIGESTS are made with (listed as episode.overrides).
REFERENCE_OVERRIDES: tuple[str, ...] = ()

# Processes for the path solves of the bench's pooled episode (the machine's 2 cores).
# The goals are judged on the default, serial episode; the pooled one is reported beside.
PATH_WORKERS = 2

# Pose noise per re-plan in the OCP sequences (as in path.py's benchmark notes).
_NOISE_XY_M = 0.003
_NOISE_THETA_RAD = 0.009
_AGREE_RTOL = 1e-4
# SNOPT's "Major optimality tolerance" in the timed DRAKE solves. SNOPT and IPOPT measure
# optimality differently: with SNOPT at IPOPT's 1e-6 its objectives stopped up to 2 %
# short of the optimum on these problems; at 1e-7 they are as close to it as IPOPT's at
# 1e-6 (path_ocp.accuracy reports both errors against tight-tolerance solves).
SNOPT_OPTIMALITY_TOL = 1e-7
# Objectives are seconds of expected detection; where they are near zero (nothing to see,
# the regulariser dominates) a relative difference means nothing, so agreement is judged
# relative to max(|f_ours|, |f_drake|, _F_FLOOR_S). The plain relative figures are
# reported beside it.
_F_FLOOR_S = 1e-3
# Tight tolerances of the reference solves that check both sides reach one optimum.
_TIGHT_TOL = 1e-10
# The statuses of a path solve that delivered an optimised plan (the rest are fallbacks).
_DELIVERED = ("solved", "relaxed", "retargeted")


@dataclass(frozen=True, kw_only=True)
class BenchConfig:
    """Sizes of one bench run (``quick`` shrinks every one of them)."""

    quick: bool
    ocp_sequences: int
    ocp_cold_every: int
    ocp_max_steps: int
    cycle_durations_s: dict[int, float]
    cycle_reps: dict[int, int]
    belief_components: tuple[int, ...]
    belief_steps: int
    episode_s: float
    episode_reps: int
    video_s: float
    video_size: tuple[int, int]
    mc_runs: int
    mc_duration_s: float
    mc_planner: str


FULL = BenchConfig(
    quick=False, ocp_sequences=24, ocp_cold_every=3, ocp_max_steps=1000,
    cycle_durations_s={1: 20.0, 5: 20.0, 10: 10.0, 20: 6.0},
    cycle_reps={1: 3, 5: 3, 10: 2, 20: 1},
    belief_components=(16, 32, 64, 96), belief_steps=150,
    episode_s=60.0, episode_reps=2, video_s=60.0, video_size=(1280, 720),
    mc_runs=8, mc_duration_s=20.0, mc_planner="jet")
QUICK = BenchConfig(
    quick=True, ocp_sequences=2, ocp_cold_every=3, ocp_max_steps=6,
    cycle_durations_s={1: 1.0, 5: 1.0, 10: 0.5, 20: 0.3},
    cycle_reps={1: 1, 5: 1, 10: 1, 20: 1},
    belief_components=(16, 32, 64, 96), belief_steps=8,
    episode_s=1.0, episode_reps=1, video_s=0.5, video_size=(320, 180),
    mc_runs=2, mc_duration_s=0.5, mc_planner="placeholder")


# ---------------------------------------------------------------------------
# Small helpers
# ---------------------------------------------------------------------------


def _stats_ms(values_ms: list[float] | np.ndarray) -> dict[str, Any]:
    """p50 / p95 / max / mean / count of a list of milliseconds (None when empty)."""
    x = np.asarray(values_ms, dtype=float)
    if x.size == 0:
        return {"p50_ms": None, "p95_ms": None, "max_ms": None, "mean_ms": None, "count": 0}
    return {"p50_ms": float(np.median(x)), "p95_ms": float(np.percentile(x, 95)),
            "max_ms": float(x.max()), "mean_ms": float(x.mean()), "count": int(x.size)}


def _load() -> list[float]:
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return []


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _version(module: str) -> str | None:
    try:
        from importlib.metadata import version

        return version(module)
    except Exception:  # noqa: BLE001 - not installed is a value here
        return None


def drake_status() -> tuple[bool, str | None]:
    """(usable, reason): pydrake imports and its SNOPT is available."""
    try:
        from pydrake.solvers import SnoptSolver
    except Exception as exc:  # noqa: BLE001
        return False, (f"pydrake is not installed ({type(exc).__name__}: {exc}); "
                       "pip install 'jet-mj[bench]'")
    try:
        solver = SnoptSolver()
        if not solver.available():
            return False, "pydrake's SnoptSolver().available() is False in this build"
        if not solver.enabled():
            return False, "pydrake's SNOPT is not enabled"
    except Exception as exc:  # noqa: BLE001
        return False, f"SnoptSolver failed: {type(exc).__name__}: {exc}"
    return True, None


def reference_code_digest(values: Mapping[str, Any]) -> str:
    """The digest a ``metrics.json`` without the tracking metrics records for these metrics.

    Such files have no tracking metrics (:data:`jet_mj.metrics.TRACKING_METRICS`) nor
    path-health counters (:data:`jet_mj.metrics.PATH_HEALTH_METRICS`), and report
    ``tracking_rmse_m`` and ``cov_norm_*`` as 0.0 where there is no track; this is
    :func:`jet_mj.metrics.metrics_digest` of ``values`` put that way. It compares an
    episode with one such a file records (a :class:`ReferenceDigest` taken from another
    code keeps that code's digest as ``reference_code_digest``).
    """
    old = {k: (0.0 if k in _NULL_WITHOUT_TRACKS and v is None else v)
           for k, v in values.items() if k not in TRACKING_METRICS}
    return metrics_digest(old, without=PATH_HEALTH_METRICS)


def reference_digest(duration_s: float,
                     environment: Mapping[str, str] | None = None,
                     ) -> tuple[str | None, str | None]:
    """The reference digest of an episode's duration on this numerical environment.

    Parameters
    ----------
    duration_s : the bench episode's duration, s.
    environment : the environment to look up; this process's by default.

    Returns
    -------
    ``(digest, None)`` when a reference was made on this environment;
    ``(None, difference)`` when references exist only for other environments,
    ``difference`` naming what differs ("made on mujoco 4.0.1, running 4.2.0");
    ``(None, None)`` when no reference exists for the duration.
    """
    env = numerical_environment() if environment is None else environment
    entries = [r for r in REFERENCE_DIGESTS if r.duration_s == duration_s]
    for entry in entries:
        if environment_difference(entry.environment, env) is None:
            return entry.digest, None
    if not entries:
        return None, None
    differences = [environment_difference(e.environment, env) for e in entries]
    return None, "; ".join(d for d in differences if d)


def _environment() -> dict[str, Any]:
    versions = {"python": platform.python_version()}
    for mod in ("jet-mj", "mujoco", "casadi", "numpy", "scipy", "drake", "rerun-sdk"):
        versions[mod] = _version(mod)
    return {
        "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "cpu": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "versions": versions,
        "numerical_environment": numerical_environment(),
        "load_average_start": _load(),
        "note": ("wall times (time.perf_counter); the reference machine has 2 cores shared "
                 "with other jobs, see load_average_*"),
    }


def _finite_or_none(v: Any) -> Any:
    """JSON-safe: NaN / inf become None, numpy scalars plain floats, recursively."""
    if isinstance(v, dict):
        return {str(k): _finite_or_none(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_finite_or_none(x) for x in v]
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


# ---------------------------------------------------------------------------
# 1. The path OCP in DRAKE (MathematicalProgram + SNOPT)
# ---------------------------------------------------------------------------


def _sinc(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``sin z / z`` and its derivative; Taylor below ``|z| = 0.1`` as path.py does."""
    z = np.asarray(z, dtype=float)
    z2 = z * z
    small = z2 < 0.01
    zs = np.where(small, 1.0, z)
    exact = np.sin(zs) / zs
    d_exact = (np.cos(zs) - exact) / zs
    taylor = 1.0 - z2 / 6.0 * (1.0 - z2 / 20.0 * (1.0 - z2 / 42.0 * (1.0 - z2 / 72.0)))
    # d/dz of the same polynomial.
    d_taylor = z * (-1.0 / 3.0 + z2 * (1.0 / 30.0 - z2 * (1.0 / 840.0 - z2 / 45360.0)))
    return np.where(small, taylor, exact), np.where(small, d_taylor, d_exact)


def _arc_and_jac(pose: np.ndarray, v: np.ndarray, om: np.ndarray, tau: float):
    """Exact-arc end poses (K, 3) and their derivatives d/d(x, y, theta, v, omega): (K, 3, 5)."""
    z = 0.5 * om * tau
    sc, dsc = _sinc(z)
    chord = v * tau * sc
    a = pose[:, 2] + z
    ca_, sa = np.cos(a), np.sin(a)
    out = np.stack([pose[:, 0] + chord * ca_, pose[:, 1] + chord * sa,
                    pose[:, 2] + 2.0 * z], axis=1)
    jac = np.zeros((len(v), 3, 5))
    jac[:, 0, 0] = jac[:, 1, 1] = jac[:, 2, 2] = 1.0
    jac[:, 0, 2], jac[:, 1, 2] = -chord * sa, chord * ca_
    jac[:, 0, 3], jac[:, 1, 3] = tau * sc * ca_, tau * sc * sa
    dchord = v * tau * dsc * 0.5 * tau
    jac[:, 0, 4] = dchord * ca_ - chord * sa * 0.5 * tau
    jac[:, 1, 4] = dchord * sa + chord * ca_ * 0.5 * tau
    jac[:, 2, 4] = tau
    return out, jac


def _chain(jac: np.ndarray, seed: np.ndarray) -> np.ndarray:
    """``jac @ seed``, skipping the product when the seed is the identity (SNOPT's case).

    The skip matters: on a loaded 2-core machine a threaded OpenBLAS product of this
    size was measured at 32 ms once (its worker thread waits for a core).
    """
    if seed.shape[0] == seed.shape[1] == jac.shape[1] and np.array_equal(
            seed, np.eye(seed.shape[0])):
        return jac
    return jac @ seed


class DrakePathOCP:
    """The path OCP of :mod:`jet_mj.planning.path` as a pydrake ``MathematicalProgram``.

    Built once; :meth:`solve` updates bounds and coefficients and calls SNOPT.
    Supports the rotation-invariant detector (isotropic mixands at ``c = 0``,
    the ``paper`` ring), which the benchmark uses.

    Parameters
    ----------
    params : :class:`~jet_mj.planning.path.PathParams` (knots, weights, penalty, margins,
        tolerances).
    limits : wheel geometry and limit.
    detector : the detection model.
    """

    def __init__(self, params: Any, limits: Any, detector: Any, *,
                 optimality_tolerance: float | None = None) -> None:
        from pydrake.solvers import MathematicalProgram, SnoptSolver, SolverOptions

        if not (np.all(np.abs(detector.offsets) == 0.0) and all(
                abs(c[0, 1]) < 1e-15 and abs(c[0, 0] - c[1, 1]) < 1e-15 for c in detector.covs)):
            raise ValueError("DrakePathOCP: only the rotation-invariant (ring) detector")
        self.params, self.limits, self.detector = params, limits, detector
        n = params.n_knots
        self.n = n
        self.nw = 5 * n + 7
        self.w_max = params.wheel_speed_fraction * limits.max_wheel_speed_rad_s
        self.v_max = limits.wheel_radius_m * self.w_max
        r, track = limits.wheel_radius_m, limits.track_width_m
        # (v, omega) = T (w_L, w_R)
        self._tmat = np.array([[0.5 * r, 0.5 * r], [-r / track, r / track]])
        self._prog = prog = MathematicalProgram()
        w = prog.NewContinuousVariables(self.nw, "w")
        self._w = w
        self._core = w[:5 * n + 3]  # everything but the slacks
        lbx, ubx = np.full(self.nw, -np.inf), np.full(self.nw, np.inf)
        for k in range(n):
            lbx[5 * k + 3:5 * k + 5], ubx[5 * k + 3:5 * k + 5] = -self.w_max, self.w_max
        lbx[5 * n + 3:] = 0.0
        self._lbx0, self._ubx0 = lbx, ubx
        self._bbox = prog.AddBoundingBoxConstraint(lbx, ubx, w)
        if not params.allow_reverse:  # v_k = r (w_L + w_R) / 2 >= 0, linear
            a_v = np.zeros((n, self.nw))
            for k in range(n):
                a_v[k, 5 * k + 3:5 * k + 5] = 0.5 * r
            prog.AddLinearConstraint(a_v, np.zeros(n), np.full(n, np.inf), w)
        # Terminal: p_N - s+ + s- = goal (bounds updated per solve).
        a_t = np.zeros((2, self.nw))
        a_t[0, 5 * n], a_t[1, 5 * n + 1] = 1.0, 1.0
        a_t[0, 5 * n + 3], a_t[1, 5 * n + 4] = -1.0, -1.0
        a_t[0, 5 * n + 5], a_t[1, 5 * n + 6] = 1.0, 1.0
        self._terminal = prog.AddLinearEqualityConstraint(a_t, np.zeros(2), w)
        # Regulariser (quadratic in the wheel rates, h-dependent) and the L1 penalty.
        self._h = 0.1
        q, b = self._reg_coefficients(self._h)
        self._reg = prog.AddQuadraticCost(q, b, w, is_convex=True)
        # Nonlinear: exact-arc dynamics and -J_LL, as Python evaluators with gradients.
        self._dyn = prog.AddConstraint(self._dyn_eval, np.zeros(3 * n), np.zeros(3 * n),
                                       self._core, description="arc_dynamics")
        self._cost = prog.AddCost(self._cost_eval, self._core)
        self._solver = SnoptSolver()
        self._options = SolverOptions()
        sid = self._solver.solver_id()
        self.optimality_tolerance = (SNOPT_OPTIMALITY_TOL if optimality_tolerance is None
                                     else float(optimality_tolerance))
        for key, value in (("Major optimality tolerance", self.optimality_tolerance),
                           ("Major feasibility tolerance", params.constraint_tolerance_m),
                           ("Minor feasibility tolerance", params.constraint_tolerance_m),
                           ("Major iterations limit", 1000), ("Iterations limit", 100000),
                           ("Verify level", -1)):
            self._options.SetOption(sid, key, value)
        self._gm: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._qw = None
        self.callback_s = 0.0
        self.evaluations = 0
        self.prev: dict[str, Any] | None = None

    # -- problem data --------------------------------------------------------

    def _reg_coefficients(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        """Q, b of ``0.5 w' Q w + b' w`` = regulariser + terminal penalty."""
        p, n = self.params, self.n
        rows, weights = [], []
        for k in range(n):
            e_om = np.zeros(self.nw)
            e_om[5 * k + 3:5 * k + 5] = self._tmat[1]
            rows.append(e_om)
            weights.append(p.omega_weight * h)
            if k > 0:
                for j, wt in ((0, p.accel_weight), (1, p.angular_accel_weight)):
                    e = np.zeros(self.nw)
                    e[5 * k + 3:5 * k + 5] = self._tmat[j]
                    e[5 * (k - 1) + 3:5 * (k - 1) + 5] = -self._tmat[j]
                    rows.append(e)
                    weights.append(wt / h)
        e_mat = np.array(rows)
        q = 2.0 * (e_mat.T * np.array(weights)) @ e_mat
        b = np.zeros(self.nw)
        b[5 * n + 3:] = p.terminal_penalty
        return q, b

    def set_problem(self, *, start_pose, start_cov_xy, goal_xy, time_to_go_s, mixture,
                    mixture_scale, arena_bounds_m) -> None:
        """Load one instance (the same arguments as ``PathOptimizer.solve``)."""
        n = self.n
        h = float(time_to_go_s) / n
        self._h = h
        start = np.asarray(start_pose, dtype=float)
        goal = np.asarray(goal_xy, dtype=float)
        self._start, self._goal, self._t = start, goal, float(time_to_go_s)
        q, b = self._reg_coefficients(h)
        self._reg.evaluator().UpdateCoefficients(q, b)
        self._terminal.evaluator().set_bounds(goal, goal)
        lbx, ubx = self._lbx0.copy(), self._ubx0.copy()
        if arena_bounds_m is not None:
            xmin, xmax, ymin, ymax = (float(v) for v in arena_bounds_m)
            mg = self.params.arena_margin_m
            lo = np.minimum([xmin + mg, ymin + mg], np.minimum(start[:2], goal))
            hi = np.maximum([xmax - mg, ymax - mg], np.maximum(start[:2], goal))
            idx = 5 * np.arange(1, n)[:, None] + np.arange(2)[None]
            lbx[idx], ubx[idx] = lo, hi
        lbx[0:3] = ubx[0:3] = start
        self._bbox.evaluator().set_bounds(lbx, ubx)
        self._lbx, self._ubx = lbx, ubx
        # GM terms: c_k exp(-1/2 e' A_k e), A_k = (S_O + S_k + S_x)^-1 (one isotropic mixand
        # per detector mixand; the ring has one).
        det = self.detector
        cs, mus, a_s = [], [], []
        for zeta, s_o in zip(det.weights, det.covs, strict=True):
            s_kl = s_o[None] + mixture.covs + np.asarray(start_cov_xy, dtype=float)[None]
            d_kl = s_kl[:, 0, 0] * s_kl[:, 1, 1] - s_kl[:, 0, 1] * s_kl[:, 1, 0]
            cs.append(mixture_scale * mixture.weights * zeta * np.sqrt(np.linalg.det(s_o) / d_kl))
            mus.append(mixture.means)
            a_s.append(np.linalg.inv(s_kl))
        self._gm = (np.concatenate(cs), np.concatenate(mus), np.concatenate(a_s))
        qhat = np.zeros(2 * n + 1)
        qhat[:n + 1] = 2.0 / 6.0
        qhat[[0, n]] = 1.0 / 6.0
        qhat[n + 1:] = 4.0 / 6.0
        self._qw = h * qhat

    # -- evaluation (NumPy, closed-form gradients) -----------------------------

    def _split(self, x: np.ndarray):
        n = self.n
        stage = x[:5 * n].reshape(n, 5)
        knots = np.vstack([stage[:, :3], x[5 * n:5 * n + 3][None]])
        vo = stage[:, 3:5] @ self._tmat.T  # (n, 2): v, omega
        return knots, vo

    def _pd(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """P_D at points (m, 2) and its gradient (m, 2)."""
        c, mu, a = self._gm
        e = mu[None] - pts[:, None]  # (m, K, 2)
        ae = np.einsum("kij,mkj->mki", a, e)
        t = c[None] * np.exp(-0.5 * np.einsum("mki,mki->mk", e, ae))
        return t.sum(axis=1), np.einsum("mk,mki->mi", t, ae)

    def j_ll(self, x: np.ndarray) -> float:
        """``J_LL`` (s) of a decision vector, Simpson with arc midpoints."""
        return float(self._j_and_grad(np.asarray(x, dtype=float)[:5 * self.n + 3])[0])

    def _j_and_grad(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        n = self.n
        knots, vo = self._split(x)
        mids, jm = _arc_and_jac(knots[:n], vo[:, 0], vo[:, 1], 0.5 * self._h)
        pts = np.vstack([knots[:, :2], mids[:, :2]])
        prob, grad = self._pd(pts)
        qw = self._qw
        j = float(qw @ prob)
        gq = qw[:, None] * grad  # dJ/d(point xy)
        out = np.zeros(5 * n + 3)
        kn = out[:5 * n].reshape(n, 5)
        kn[:, :2] += gq[:n]
        out[5 * n:5 * n + 2] += gq[n]
        gm = np.einsum("ki,kij->kj", gq[n + 1:], jm[:, :2, :])  # d/d(x, y, th, v, om)
        kn[:, :3] += gm[:, :3]
        kn[:, 3:5] += gm[:, 3:5] @ self._tmat
        return j, out

    def _dyn_and_jac(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = self.n
        knots, vo = self._split(x)
        ends, je = _arc_and_jac(knots[:n], vo[:, 0], vo[:, 1], self._h)
        g = (knots[1:] - ends).ravel()
        jac = np.zeros((3 * n, 5 * n + 3))
        for k in range(n):
            rows = slice(3 * k, 3 * k + 3)
            jac[rows, 5 * k:5 * k + 3] = -je[k, :, :3]
            jac[rows, 5 * k + 3:5 * k + 5] = -je[k, :, 3:5] @ self._tmat
            nxt = 5 * (k + 1)
            jac[rows, nxt:nxt + 3] += np.eye(3)
        return g, jac

    def _cost_eval(self, x: np.ndarray):
        from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue

        tic = time.perf_counter()
        self.evaluations += 1
        if x.dtype == object:
            xv = ExtractValue(x).ravel()
            j, g = self._j_and_grad(xv)
            out = AutoDiffXd(-j, -_chain(g[None], ExtractGradient(x))[0])
        else:
            out = -self._j_and_grad(np.asarray(x, dtype=float))[0]
        self.callback_s += time.perf_counter() - tic
        return out

    def _dyn_eval(self, x: np.ndarray):
        from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff

        tic = time.perf_counter()
        if x.dtype == object:
            g, jac = self._dyn_and_jac(ExtractValue(x).ravel())
            out = InitializeAutoDiff(g, _chain(jac, ExtractGradient(x))).ravel()
        else:
            out = self._dyn_and_jac(np.asarray(x, dtype=float))[0]
        self.callback_s += time.perf_counter() - tic
        return out

    def violation(self, x: np.ndarray) -> float:
        """Largest constraint violation of ``x`` (dynamics, bounds, v >= 0, terminal)."""
        x = np.asarray(x, dtype=float)
        n, r = self.n, self.limits.wheel_radius_m
        knots, vo = self._split(x)
        viol = [float(np.max(np.abs(self._dyn_and_jac(x[:5 * n + 3])[0]))),
                float(np.max(self._lbx - x, initial=0.0)),
                float(np.max(x - self._ubx, initial=0.0)),
                float(np.max(np.abs(knots[n, :2] - x[5 * n + 3:5 * n + 5]
                                    + x[5 * n + 5:5 * n + 7] - self._goal)))]
        if not self.params.allow_reverse:
            wheels = x[:5 * n].reshape(n, 5)[:, 3:5]
            viol.append(float(np.max(-0.5 * r * wheels.sum(axis=1), initial=0.0)))
        return max(viol)

    def objective(self, x: np.ndarray) -> float:
        """The full NLP objective ``-J_LL + regulariser + penalty`` at ``x``."""
        x = np.asarray(x, dtype=float)
        q, b = self._reg_coefficients(self._h)
        return -self.j_ll(x) + 0.5 * x @ q @ x + b @ x

    # -- initial guesses ----------------------------------------------------------

    def pack(self, knots: np.ndarray, vo: np.ndarray) -> np.ndarray:
        """(N+1, 3) poses and (N, 2) (v, omega) -> decision vector (slacks from the miss)."""
        n = self.n
        x = np.empty(self.nw)
        stage = x[:5 * n].reshape(n, 5)
        stage[:, :3] = knots[:n]
        stage[:, 3:5] = np.linalg.solve(self._tmat, vo.T).T
        x[5 * n:5 * n + 3] = knots[n]
        miss = knots[n, :2] - self._goal
        x[5 * n + 3:] = np.concatenate([np.maximum(miss, 0.0), np.maximum(-miss, 0.0)])
        return x

    def cold_guess(self) -> np.ndarray:
        """path.py's turn-then-drive initial guess, for the identical cold start."""
        from jet_mj.planning.path import _turn_then_drive

        omega_max = 2.0 * self.v_max / self.limits.track_width_m
        knots, vo = _turn_then_drive(self._start, self._goal, self._t, self.n, self.v_max,
                                     omega_max)
        return self.pack(knots, vo)

    def shifted_guess(self, t0_s: float) -> np.ndarray | None:
        """The previous solution moved onto the new knots (states on the old arcs,
        controls averaged over each new interval), or None if this is no continuation."""
        prev = self.prev
        if prev is None or abs(prev["t_end"] - (t0_s + self._t)) > 1e-6 or not (
                prev["t0"] - 1e-9 <= t0_s < prev["t_end"] - 1e-6) or np.any(
                np.abs(prev["goal"] - self._goal) > 1e-9):
            return None
        n, h = self.n, self._h
        t_new = t0_s + h * np.arange(n + 1)
        t_old = prev["t0"] + prev["h"] * np.arange(n + 1)
        k = np.clip(np.searchsorted(t_old, t_new, side="right") - 1, 0, n - 1)
        tau = np.clip(t_new - t_old[k], 0.0, prev["h"])
        vo_old = prev["vo"]
        knots, _ = _arc_and_jac(prev["knots"][k], vo_old[k, 0], vo_old[k, 1], tau)
        knots[0] = self._start
        cum = np.vstack([np.zeros(2), np.cumsum(vo_old * prev["h"], axis=0)])
        integral = cum[k] + vo_old[k] * (t_new - t_old[k])[:, None]
        vo = np.diff(integral, axis=0) / h
        return self.pack(knots, vo)

    # -- solve ----------------------------------------------------------------------

    def solve(self, x0: np.ndarray, t0_s: float = 0.0) -> dict[str, Any]:
        """SNOPT from ``x0`` on the loaded instance; the result as a dict."""
        x0 = np.clip(x0, self._lbx, self._ubx)
        self.callback_s, self.evaluations = 0.0, 0
        with interrupts.solving():  # SNOPT's Python callbacks would swallow a signal
            result = self._solver.Solve(self._prog, x0, self._options)
        x = np.asarray(result.GetSolution(self._w), dtype=float)
        info = int(result.get_solver_details().info)
        knots, vo = self._split(x)
        if result.is_success():
            self.prev = {"t0": t0_s, "t_end": t0_s + self._t, "h": self._h, "knots": knots,
                         "vo": vo, "goal": self._goal.copy()}
        return {"x": x, "success": bool(result.is_success()), "info": info,
                "violation": self.violation(x),
                "j_ll": self.j_ll(x), "objective": self.objective(x),
                "evaluations": self.evaluations, "callback_s": self.callback_s,
                "miss_m": float(np.hypot(*(knots[self.n, :2] - self._goal)))}


def _top_components(mixture: Any, scale: float, start: np.ndarray, goal: np.ndarray,
                    horizon_s: float, s_x: np.ndarray, detector: Any, v_max: float,
                    k_max: int) -> tuple[Any, float]:
    """The ``k_max`` components with the largest bound on their contribution (path.py's
    ellipse bound, ring detector), as a mixture and its scale: both solvers get these."""
    from jet_mj.gaussians import GaussianMixture

    if len(mixture.weights) <= k_max:
        return mixture, scale
    mu = mixture.means
    reach = v_max * horizon_s
    d_s = np.hypot(*(mu - start[:2]).T)
    d_g = np.hypot(*(mu - goal).T)
    dist = np.maximum(0.0, 0.5 * (d_s + d_g - reach))
    s_tot = detector.covs[0][None] + mixture.covs + s_x[None]
    lam = np.linalg.eigvalsh(s_tot)[:, -1]
    factor = np.sqrt(np.linalg.det(detector.covs[0]) / np.linalg.det(s_tot))
    score = mixture.weights * factor * np.exp(-0.5 * dist**2 / lam)
    keep = np.sort(np.argsort(-score, kind="stable")[:k_max])
    w = mixture.weights[keep]
    return (GaussianMixture(w, mu[keep], mixture.covs[keep]), float(scale * w.sum()))


@dataclass(frozen=True, kw_only=True)
class _OCPCase:
    """One receding-horizon sequence: where it starts, where it goes, what it believes."""

    start: np.ndarray
    cov_xy: np.ndarray
    goal: np.ndarray
    time_left_s: float
    mixture: Any
    scale: float


def _ocp_cases(rec: _Recording, count: int) -> list[_OCPCase]:
    """Start poses, NBV goals and beliefs of the recorded steps where JET solved the NBV."""
    cases = []
    for info, plan in zip(rec.infos, rec.plans, strict=True):
        if "nbv_ms" not in plan.stats or plan.nbv_goals is None:
            continue
        t_left = float(plan.stats.get("time_left_s", rec.scenario.planner.horizon_s))
        if t_left < 1.0:
            continue
        for i, role in enumerate(plan.roles):
            if role.startswith("pursuit"):
                continue
            cases.append(_OCPCase(start=np.asarray(info.robot_poses[i], dtype=float),
                                  cov_xy=np.asarray(info.robot_covs[i])[:2, :2].copy(),
                                  goal=np.asarray(plan.nbv_goals[i], dtype=float),
                                  time_left_s=t_left, mixture=info.untracked,
                                  scale=float(info.untracked_scale)))
    if len(cases) > count:  # evenly over the episode
        cases = [cases[int(j)] for j in np.linspace(0, len(cases) - 1, count).round()]
    return cases


def _bench_path_ocp(cfg: BenchConfig, rec: _Recording, progress: Callable[[str], None]
                    ) -> dict[str, Any]:
    from controllers import DiffDriveLimits
    from jet_mj.planning.jet import JetParams
    from jet_mj.planning.path import PathOptimizer
    from jet_mj.sensing.detector import DetectionModel

    scenario = rec.scenario
    params = JetParams().path
    limits = DiffDriveLimits.from_robots_config(scenario.robots)
    detector = DetectionModel.from_config(scenario.sensor)
    arena = scenario.arena.bounds
    dt = scenario.planner.dt_s
    v_max = params.wheel_speed_fraction * limits.max_speed_m_s
    ok, reason = drake_status()
    out: dict[str, Any] = {
        "problem": {"n_knots": params.n_knots, "max_components": params.max_components,
                    "sensor": scenario.sensor.preset, "wheel_speed_fraction":
                    params.wheel_speed_fraction, "tolerance": params.tolerance,
                    "constraint_tolerance_m": params.constraint_tolerance_m,
                    "noise_per_step": {"xy_m": _NOISE_XY_M, "theta_rad": _NOISE_THETA_RAD},
                    "min_time_to_go_s": 0.2},
        "drake_available": ok, "reason": reason,
    }
    drake = None
    if ok:
        try:
            drake = DrakePathOCP(params, limits, detector)
        except Exception as exc:  # noqa: BLE001 - reported, never raised
            interrupts.reraise(exc)
            ok, reason = False, f"DrakePathOCP failed: {type(exc).__name__}: {exc}"
            out.update(drake_available=False, reason=reason)
    ours = PathOptimizer(params, limits, detector)
    out["codegen"] = ours.codegen  # compiled derivative functions, or why not
    out["problem"]["solver"] = params.solver
    # The IPOPT twin: a converged IPOPT solve of every call ours answers, warm-started from
    # its own shifted solution; the robot follows ours' plan.
    ours_ipopt = PathOptimizer(dataclasses.replace(params, solver="ipopt"), limits, detector)
    with _env("JET_MJ_CODEGEN", "0"):  # the same solves, interpreted: speed-up and identity
        ours_interp = PathOptimizer(params, limits, detector)
    interp_ms: list[float] = []
    interp_same = 0
    ours_cold = PathOptimizer(params, limits, detector)
    # Cold solves are IPOPT's under either solver; the tight ones say so.
    tight = dataclasses.replace(params, tolerance=_TIGHT_TOL, max_iter=1000, solver="ipopt")
    ours_tight = PathOptimizer(tight, limits, detector)
    drake_tight = (DrakePathOCP(params, limits, detector, optimality_tolerance=_TIGHT_TOL)
                   if drake is not None else None)
    accuracy: list[dict[str, Any]] = []
    rng = np.random.default_rng(7)
    cases = _ocp_cases(rec, cfg.ocp_sequences)
    rows: list[dict[str, Any]] = []
    checks: list[float] = []
    for c_idx, case in enumerate(cases):
        progress(f"path OCP: sequence {c_idx + 1}/{len(cases)}")
        ours.reset()
        ours_ipopt.reset()
        ours_interp.reset()
        if drake is not None:
            drake.prev = None
        pose = case.start.copy()
        t = 0.0
        k = 0
        while case.time_left_s - k * dt >= 0.2 - 1e-9 and k < cfg.ocp_max_steps:
            ttg = case.time_left_s - k * dt
            gm, scale = _top_components(case.mixture, case.scale, pose, case.goal, ttg,
                                        case.cov_xy, detector, v_max, params.max_components)
            kw = dict(start_pose=pose, start_cov_xy=case.cov_xy, goal_xy=case.goal,
                      time_to_go_s=ttg, mixture=gm, mixture_scale=scale,
                      arena_bounds_m=arena)
            fallbacks0 = ours.stats.rti_fallbacks
            tic, cpu = time.perf_counter(), time.process_time()
            sol = ours.solve(t0_s=t, dt_out_s=dt, **kw)
            ours_ms = 1e3 * (time.perf_counter() - tic)
            row = {"seq": c_idx, "step": k, "kind": "warm" if sol.warm_started else "first",
                   "ours_ms": ours_ms, "ours_cpu_ms": 1e3 * (time.process_time() - cpu),
                   "ours_status": sol.status, "ours_iter": sol.iterations,
                   "ours_j": sol.objective,
                   # how ours answered: a real-time iteration, IPOPT after one, or IPOPT
                   "ours_how": ("rti" if sol.solver_status == "rti" else "fallback"
                                if ours.stats.rti_fallbacks > fallbacks0 else "ipopt")}
            tic = time.perf_counter()
            twin_ipopt = ours_ipopt.solve(t0_s=t, dt_out_s=dt, **kw)
            row.update(ipopt_ms=1e3 * (time.perf_counter() - tic),
                       ipopt_status=twin_ipopt.status, ipopt_iter=twin_ipopt.iterations,
                       ipopt_j=twin_ipopt.objective, ipopt_warm=twin_ipopt.warm_started)
            tic = time.perf_counter()
            twin = ours_interp.solve(t0_s=t, dt_out_s=dt, **kw)
            interp_ms.append(1e3 * (time.perf_counter() - tic))
            interp_same += int(np.array_equal(twin.reference.states, sol.reference.states))
            if drake is not None:
                tic, cpu = time.perf_counter(), time.process_time()
                drake.set_problem(**kw)
                x0 = drake.shifted_guess(t)
                warm = x0 is not None
                r = drake.solve(x0 if warm else drake.cold_guess(), t)
                row.update(drake_ms=1e3 * (time.perf_counter() - tic),
                           drake_cpu_ms=1e3 * (time.process_time() - cpu), drake_warm=warm,
                           drake_ok=r["success"], drake_info=r["info"],
                           drake_evals=r["evaluations"],
                           drake_callback_ms=1e3 * r["callback_s"], drake_j=r["j_ll"],
                           drake_f=r["objective"])
                x_ours = drake.pack(sol.knot_states, sol.knot_controls)
                row["ours_f"] = drake.objective(x_ours)
                row["ipopt_f"] = drake.objective(drake.pack(twin_ipopt.knot_states,
                                                            twin_ipopt.knot_controls))
                if sol.status in ("solved", "relaxed"):
                    checks.append(abs(drake.j_ll(x_ours) - sol.objective)
                                  / max(abs(sol.objective), 1e-12))
                if not (warm and sol.warm_started):
                    row["kind"] = "first" if k == 0 else "mixed"
            rows.append(row)
            if k % cfg.ocp_cold_every == 0:
                rows.append(_cold_pair(ours_cold, drake, kw, t, dt, c_idx, k))
                if drake_tight is not None:
                    accuracy.append(_tight_pair(ours_tight, drake_tight, kw, t, dt,
                                                row, rows[-1]))
            # The robot follows our plan for dt, with pose noise.
            nxt = sol.reference.sample(t + dt)[:3]
            pose = nxt + rng.normal(0.0, [_NOISE_XY_M, _NOISE_XY_M, _NOISE_THETA_RAD])
            t = round(t + dt, 9)
            k += 1
    out.update(_ocp_summary(rows, drake is not None, checks))
    out.update(_ipopt_summary(rows, ours.stats))
    ours_ms = [r["ours_ms"] for r in rows if r["kind"] != "cold"]
    out["interpreted"] = {**_stats_ms(interp_ms), "count": len(interp_ms),
                          "speedup_median": (float(np.median(interp_ms) / np.median(ours_ms))
                                             if ours_ms else None),
                          "identical_plans": interp_same}
    out["accuracy"] = _accuracy_summary(accuracy)
    if drake is not None:
        out["problem"]["snopt_major_optimality_tolerance"] = drake.optimality_tolerance
        # The same problem: at tight tolerances both reach the same optima (1e-4 relative).
        out["objective_agree"] = out["accuracy"]["tight_agree"]
    out["sequences"] = len(cases)
    if drake is None:
        out["drake_snopt_median_ms"] = None
    return out


def _cold_pair(ours_cold: Any, drake: DrakePathOCP | None, kw: dict, t: float, dt: float,
               c_idx: int, k: int) -> dict[str, Any]:
    """One cold solve of the same instance by each side (the same initial guess)."""
    ours_cold.reset()
    tic, cpu = time.perf_counter(), time.process_time()
    sol = ours_cold.solve(t0_s=t, dt_out_s=dt, **kw)
    row = {"seq": c_idx, "step": k, "kind": "cold", "ours_ms": 1e3 * (time.perf_counter() - tic),
           "ours_cpu_ms": 1e3 * (time.process_time() - cpu),
           "ours_status": sol.status, "ours_iter": sol.iterations, "ours_j": sol.objective}
    if drake is not None:
        saved = drake.prev
        tic, cpu = time.perf_counter(), time.process_time()
        drake.set_problem(**kw)
        r = drake.solve(drake.cold_guess(), t)
        row.update(drake_ms=1e3 * (time.perf_counter() - tic),
                   drake_cpu_ms=1e3 * (time.process_time() - cpu), drake_warm=False,
                   drake_ok=r["success"], drake_info=r["info"], drake_evals=r["evaluations"],
                   drake_callback_ms=1e3 * r["callback_s"], drake_j=r["j_ll"],
                   drake_f=r["objective"],
                   ours_f=drake.objective(drake.pack(sol.knot_states, sol.knot_controls)))
        drake.prev = saved
    return row


def _rel(a: float, b: float, floor: float = _F_FLOOR_S) -> float:
    """``|a - b| / max(|a|, |b|, floor)``."""
    return abs(a - b) / max(abs(a), abs(b), floor, 1e-300)


def _tight_pair(ours_tight: Any, drake_tight: DrakePathOCP, kw: dict, t: float, dt: float,
                warm_row: dict[str, Any], cold_row: dict[str, Any]) -> dict[str, Any]:
    """Both sides at tight tolerances from the same cold guess: the optimum of the instance,
    against which the timed solves' objectives are measured.

    The problem is not convex: from the same guess the two solvers can end in different
    local optima. When their objectives differ, SNOPT is started again from our tight
    solution; if that is an optimum of the DRAKE program too, SNOPT stays there, which is
    the check that the two programs are the same problem (``cross_started``).
    """
    ours_tight.reset()
    sol = ours_tight.solve(t0_s=t, dt_out_s=dt, **kw)
    drake_tight.set_problem(**kw)
    drake_tight.prev = None
    r = drake_tight.solve(drake_tight.cold_guess(), t)
    x_ours = drake_tight.pack(sol.knot_states, sol.knot_controls)
    f_ours = drake_tight.objective(x_ours)
    f_drake = r["objective"]
    ok = sol.status in ("solved", "relaxed") and r["success"]
    cross = False
    diff = _rel(f_ours, f_drake)
    if ok and diff > _AGREE_RTOL:
        r2 = drake_tight.solve(x_ours, t)
        cross = True
        # SNOPT's info 41 ("current point cannot be improved") at this tolerance is the
        # answer too: it found nothing better than our point, which it keeps.
        if r2["success"] or r2["violation"] <= 1e-6:
            diff = _rel(f_ours, r2["objective"])
    best = min(f_ours, f_drake)
    scale = max(abs(f_ours), abs(f_drake), _F_FLOOR_S)

    def err(f: float | None) -> float | None:
        return None if f is None else (f - best) / scale  # >= 0: how far short of the optimum

    return {"ok": ok, "tight_rel_diff": diff, "cross_started": cross,
            "cold_guess_rel_diff": _rel(f_ours, f_drake), "f_opt": best,
            "ours_warm_err": err(warm_row.get("ours_f")),
            "drake_warm_err": err(warm_row.get("drake_f")) if warm_row.get("drake_ok") else None,
            "ours_cold_err": err(cold_row.get("ours_f")),
            "drake_cold_err": err(cold_row.get("drake_f")) if cold_row.get("drake_ok") else None}


def _accuracy_summary(acc: list[dict[str, Any]]) -> dict[str, Any]:
    good = [a for a in acc if a["ok"]]
    out: dict[str, Any] = {
        "how": ("every checked instance is also solved by both sides at tolerance "
                f"{_TIGHT_TOL:g} from the same cold guess; where the two ended in different "
                "local optima (distinct_local_optima), SNOPT is restarted from our optimum; "
                "tight_rel_diff is then the relative objective difference (the same problem "
                "has the same optima), and *_err is how far (relative) each timed solve "
                "stopped short of the better of the two tight optima; relative = |diff| / "
                f"max(|f|, {_F_FLOOR_S:g} s)"),
        "instances": len(acc), "both_solved": len(good),
        "tight_rel_diff_max": max((a["tight_rel_diff"] for a in good), default=None),
        "distinct_local_optima": int(sum(a["cold_guess_rel_diff"] > _AGREE_RTOL
                                         for a in good)),
        "tight_rel_diff_median": (float(np.median([a["tight_rel_diff"] for a in good]))
                                  if good else None),
    }
    out["tight_agree"] = (None if out["tight_rel_diff_max"] is None
                          else bool(out["tight_rel_diff_max"] <= _AGREE_RTOL))
    for key in ("ours_warm_err", "drake_warm_err", "ours_cold_err", "drake_cold_err"):
        vals = [a[key] for a in good if a[key] is not None]
        out[key] = {"median": float(np.median(vals)) if vals else None,
                    "max": float(np.max(vals)) if vals else None,
                    "within_rtol": int(sum(v <= _AGREE_RTOL for v in vals)), "count": len(vals)}
    return out


def _ipopt_summary(rows: list[dict[str, Any]], stats: Any) -> dict[str, Any]:
    """Ours (``PathParams.solver``, RTI by default) against its IPOPT twin, call by call.

    Parameters
    ----------
    rows : the timed solves of :func:`_bench_path_ocp` (``ours_*`` and ``ipopt_*`` fields).
    stats : ``PathStats`` of ours over every sequence (its RTI steps and fallbacks).

    Returns
    -------
    The ``path_ocp`` keys ``ipopt_median_ms``, ``ipopt_p95_ms``, ``rti_over_ipopt_median``,
    ``objective_gap`` and ``rti`` (counts and times of the real-time iterations).
    """
    # The warm calls of the headline where the twin was warm-started too: the same problems.
    warm = [r for r in rows if r["kind"] == "warm" and r.get("ipopt_warm")]
    ours_ms = [r["ours_ms"] for r in warm]
    ipopt_ms = [r["ipopt_ms"] for r in warm]
    both = [r for r in warm if r["ours_status"] in _DELIVERED
            and r["ipopt_status"] in _DELIVERED]
    # J is J_LL (higher is better): a positive gap is an RTI plan worse than IPOPT's.
    gap = np.array([(r["ipopt_j"] - r["ours_j"]) / max(abs(r["ipopt_j"]), _F_FLOOR_S)
                    for r in both])
    o, i = _stats_ms(ours_ms), _stats_ms(ipopt_ms)
    by_how = {how: _stats_ms([r["ours_ms"] for r in warm if r["ours_how"] == how])
              for how in ("rti", "fallback", "ipopt")}
    answered = stats.rti_steps + stats.rti_fallbacks
    return {
        "ipopt_median_ms": i["p50_ms"], "ipopt_p95_ms": i["p95_ms"], "ipopt_max_ms": i["max_ms"],
        "rti_over_ipopt_median": (o["p50_ms"] / i["p50_ms"] if warm else None),
        "rti_over_ipopt_p95": (o["p95_ms"] / i["p95_ms"] if warm else None),
        "ipopt": {"count": len(warm), "ours_median_ms": o["p50_ms"], "ours_p95_ms": o["p95_ms"],
                  "ipopt_median_ms": i["p50_ms"], "ipopt_p95_ms": i["p95_ms"],
                  "ipopt_max_ms": i["max_ms"],
                  "ipopt_iterations_median": (float(np.median([r["ipopt_iter"] for r in warm]))
                                              if warm else None),
                  "ipopt_solved": sum(r["ipopt_status"] in _DELIVERED for r in warm),
                  "ours_solved": sum(r["ours_status"] in _DELIVERED for r in warm),
                  "how": ("an IPOPT twin (PathParams.solver = 'ipopt', warm-started from its "
                          "own shifted solution) solves every call ours solves, in the same "
                          "loop; the robot follows ours' plan; medians over the warm calls "
                          "where both were warm-started")},
        "objective_gap": {
            "how": ("(J_ipopt - J_ours) / max(|J_ipopt|, floor_s), J = PathSolution.objective "
                    "(J_LL, s, higher is better: positive = ours worse), over the warm calls "
                    f"where both delivered a plan (status in {list(_DELIVERED)})"),
            "floor_s": _F_FLOOR_S, "count": int(gap.size),
            "median": float(np.median(gap)) if gap.size else None,
            "p95": float(np.percentile(gap, 95)) if gap.size else None,
            "max": float(gap.max()) if gap.size else None,
            "min": float(gap.min()) if gap.size else None,
            "within_1e-4": int(np.sum(np.abs(gap) <= _AGREE_RTOL)),
        },
        "rti": {"steps": stats.rti_steps, "fallbacks": stats.rti_fallbacks,
                "fallback_share": (stats.rti_fallbacks / answered) if answered else None,
                "solves": stats.solves,
                "step_ms": by_how["rti"], "fallback_ms": by_how["fallback"],
                "ipopt_ms": by_how["ipopt"],
                "how": ("PathStats of ours over every sequence: continuation calls answered "
                        "by real-time iterations (steps) and those IPOPT solved after the "
                        "iterations missed the KKT thresholds (fallbacks); *_ms split ours' "
                        "warm calls by how each was answered")},
    }


def _ocp_summary(rows: list[dict[str, Any]], with_drake: bool, checks: list[float]
                 ) -> dict[str, Any]:
    def side(kind_rows: list[dict[str, Any]]) -> dict[str, Any]:
        ours_ms = [r["ours_ms"] for r in kind_rows]
        s: dict[str, Any] = {"count": len(kind_rows),
                             "ours_median_ms": _stats_ms(ours_ms)["p50_ms"],
                             "ours_p95_ms": _stats_ms(ours_ms)["p95_ms"],
                             "ours_max_ms": _stats_ms(ours_ms)["max_ms"],
                             "ours_cpu_median_ms": _stats_ms(
                                 [r["ours_cpu_ms"] for r in kind_rows])["p50_ms"],
                             "ours_iterations_median": float(np.median(
                                 [r["ours_iter"] for r in kind_rows])) if kind_rows else None,
                             "ours_solved": sum(r["ours_status"] in ("solved", "relaxed")
                                                for r in kind_rows)}
        if with_drake and kind_rows:
            d_ms = [r["drake_ms"] for r in kind_rows]
            cb = [r["drake_callback_ms"] for r in kind_rows]
            both = [r for r in kind_rows if r["drake_ok"]
                    and r["ours_status"] in ("solved", "relaxed")]
            rel = [_rel(r["ours_f"], r["drake_f"]) for r in both]
            rel_plain = [_rel(r["ours_f"], r["drake_f"], 0.0) for r in both]
            rel_j = [_rel(r["ours_j"], r["drake_j"], 0.0) for r in both]
            # The IPOPT twin's timed solves against DRAKE's (warm calls only).
            both_ipopt = [r for r in kind_rows if r["drake_ok"] and r.get("ipopt_f") is not None
                          and r["ipopt_status"] in ("solved", "relaxed")]
            rel_ipopt = [_rel(r["ipopt_f"], r["drake_f"]) for r in both_ipopt]
            s.update({
                "drake_median_ms": float(np.median(d_ms)),
                "drake_p95_ms": float(np.percentile(d_ms, 95)),
                "drake_max_ms": float(np.max(d_ms)),
                "drake_cpu_median_ms": float(np.median([r["drake_cpu_ms"] for r in kind_rows])),
                "drake_callback_median_ms": float(np.median(cb)),
                "drake_callback_share": float(np.sum(cb) / np.sum(d_ms)),
                "drake_evaluations_median": float(np.median([r["drake_evals"]
                                                             for r in kind_rows])),
                "drake_solved": sum(r["drake_ok"] for r in kind_rows),
                "ratio_median": float(np.median([r["ours_ms"] for r in kind_rows])
                                      / np.median(d_ms)),
                "ratio_p95": float(np.percentile([r["ours_ms"] for r in kind_rows], 95)
                                   / np.percentile(d_ms, 95)),
                "both_solved": len(both),
                "objective_rel_diff_max": float(max(rel)) if rel else None,
                "objective_rel_diff_median": float(np.median(rel)) if rel else None,
                "objective_agree_count": int(sum(v <= _AGREE_RTOL for v in rel)),
                "objective_rel_diff_plain_max": float(max(rel_plain)) if rel_plain else None,
                "objective_rel_diff_plain_median": (float(np.median(rel_plain))
                                                    if rel_plain else None),
                "objective_agree_plain_count": int(sum(v <= _AGREE_RTOL for v in rel_plain)),
                "j_ll_rel_diff_max": float(max(rel_j)) if rel_j else None,
                "ipopt_both_solved": len(both_ipopt),
                "ipopt_objective_rel_diff_median": (float(np.median(rel_ipopt))
                                                    if rel_ipopt else None),
                "ipopt_objective_rel_diff_max": float(max(rel_ipopt)) if rel_ipopt else None,
                "ipopt_objective_agree_count": int(sum(v <= _AGREE_RTOL for v in rel_ipopt)),
                "objectives": {"ours": [r["ours_f"] for r in both],
                               "drake": [r["drake_f"] for r in both]},
                "disagreements": [
                    {key: r.get(key) for key in ("seq", "step", "ours_f", "drake_f", "ours_j",
                                                 "drake_j", "ours_status", "drake_info")}
                    for r, v in zip(both, rel, strict=True) if v > _AGREE_RTOL][:20],
            })
        return s

    warm = [r for r in rows if r["kind"] == "warm"]
    cold = [r for r in rows if r["kind"] == "cold"]
    first = [r for r in rows if r["kind"] in ("first", "mixed")]
    w, c = side(warm), side(cold)
    out: dict[str, Any] = {
        "median_ms": w["ours_median_ms"], "p95_ms": w["ours_p95_ms"],
        "max_ms": w["ours_max_ms"],
        "drake_snopt_median_ms": w.get("drake_median_ms"),
        "drake_snopt_p95_ms": w.get("drake_p95_ms"),
        "ratio_median": w.get("ratio_median"), "ratio_p95": w.get("ratio_p95"),
        "objective_rel_diff_max": w.get("objective_rel_diff_max"),
        "timed_objective_agree_share": (w["objective_agree_count"] / w["both_solved"]
                                        if w.get("both_solved") else None),
        "ipopt_timed_objective_agree_share": (
            w["ipopt_objective_agree_count"] / w["ipopt_both_solved"]
            if w.get("ipopt_both_solved") else None),
        "objective_rtol": _AGREE_RTOL,
        "objective_floor_s": _F_FLOOR_S,
        "warm": w, "cold": c, "first_of_sequence": side(first),
        "transcription_check_max_rel": float(max(checks)) if checks else None,
    }
    return out


# ---------------------------------------------------------------------------
# 2. Recording real episodes, replaying the JET cycle
# ---------------------------------------------------------------------------


@dataclass(kw_only=True)
class _Recording:
    scenario: Any = None
    infos: list = None  # type: ignore[assignment]
    plans: list = None  # type: ignore[assignment]
    live_plan_ms: list = None  # type: ignore[assignment]
    beliefs: list = None  # type: ignore[assignment]  # (TeamBelief before, t, measurements)
    live_update_ms: list = None  # type: ignore[assignment]
    template: Any = None  # a pristine shallow copy of the episode's planner
    wall_s: float = 0.0
    metrics: dict = None  # type: ignore[assignment]

    def __post_init__(self) -> None:
        for name in ("infos", "plans", "live_plan_ms", "beliefs", "live_update_ms"):
            if getattr(self, name) is None:
                setattr(self, name, [])


class _RecordingPlanner:
    """A JET planner that keeps every planning input, output and wall time in ``rec``.

    The planner is copied (shallow) at its first call, before it has any state: that copy,
    with its path optimisers reset, replays the episode as a fresh planner (sharing the
    NBV solver, whose only state is its cache of built NLPs). Everything else is the
    wrapped planner's.
    """

    def __init__(self, planner: Any, rec: _Recording) -> None:
        self._planner = planner
        self._rec = rec

    def __getattr__(self, name: str) -> Any:
        return getattr(self._planner, name)

    def plan(self, info: Any) -> Any:
        rec = self._rec
        if rec.template is None:
            rec.template = copy.copy(self._planner)
        tic = time.perf_counter()
        out = self._planner.plan(info)
        rec.live_plan_ms.append(1e3 * (time.perf_counter() - tic))
        rec.infos.append(info)
        rec.plans.append(out)
        return out


class _RecordingBelief:
    """A team belief that keeps, before every update, a copy of itself and the update's
    inputs in ``rec``, and the update's wall time. Everything else is the wrapped belief's."""

    def __init__(self, belief: Any, rec: _Recording) -> None:
        self._belief = belief
        self._rec = rec

    def __getattr__(self, name: str) -> Any:
        return getattr(self._belief, name)

    def update(self, time_s: float, measurements: list, sensing: Any = None) -> Any:
        rec = self._rec
        rec.beliefs.append((copy.deepcopy(self._belief), time_s, list(measurements), sensing))
        tic = time.perf_counter()
        out = self._belief.update(time_s, measurements, sensing)
        rec.live_update_ms.append(1e3 * (time.perf_counter() - tic))
        return out


def cycle_scenario(n: int, duration_s: float) -> Any:
    """paper-multi with ``n`` robots and ``m = min(3, n)`` OIs tracked from the start.

    Robots are placed in rows of five, 1 m apart: paper-multi's own start line
    (y = -1 m, x = -2..2 m) first, then further rows 1 m behind it (y = -2, -3,
    -4 m), all facing +y, in the same 12 m x 12 m arena.
    """
    from jet_mj.scenario import load_scenario

    poses = ", ".join(f"[{-2.0 + (k % 5):.1f}, {-1.0 - (k // 5):.1f}, 1.5708]" for k in range(n))
    return load_scenario("paper-multi", [
        f"robots.count={n}", f"robots.poses=[{poses}]", f"targets.count={min(3, n)}",
        "targets.initially_tracked=true", f"duration_s={duration_s}"])


def record_episode(scenario: Any) -> _Recording:
    """Run ``scenario`` (JET planner) and keep every planning input and belief state."""
    from jet_mj.episode import default_belief, run_episode
    from jet_mj.planning.jet import JetPlanner

    rec = _Recording(scenario=scenario)
    tic = time.perf_counter()
    result = run_episode(
        scenario, planner=lambda s: _RecordingPlanner(JetPlanner(s), rec),
        belief=lambda s, detector, poses: _RecordingBelief(default_belief(s, detector, poses),
                                                           rec))
    rec.wall_s = time.perf_counter() - tic
    rec.metrics = result.metrics
    rec.scenario = result.scenario
    return rec


def _replay(rec: _Recording, reps: int) -> dict[str, list[float]]:
    """Replay the recorded steps in order on a pristine planner, ``reps`` times."""
    plan_ms, update_ms, nbv_ms, path_ms, nbv_step, cpu_ms = [], [], [], [], [], []
    solves0 = sum(p.stats.solves for p in rec.template.paths)
    warm0 = sum(p.stats.warm_starts for p in rec.template.paths)
    for _ in range(reps):
        planner = copy.copy(rec.template)
        for p in planner.paths:
            p.reset()
        for info, (belief0, t_s, meas, sensing) in zip(rec.infos, rec.beliefs, strict=True):
            belief = copy.deepcopy(belief0)
            tic = time.perf_counter()
            belief.update(t_s, meas, sensing)
            update_ms.append(1e3 * (time.perf_counter() - tic))
            tic, cpu = time.perf_counter(), time.process_time()
            out = planner.plan(info)
            plan_ms.append(1e3 * (time.perf_counter() - tic))
            cpu_ms.append(1e3 * (time.process_time() - cpu))
            nbv_step.append("nbv_ms" in out.stats)
            if "nbv_ms" in out.stats:
                nbv_ms.append(float(out.stats["nbv_ms"]))
            path_ms.append(float(out.stats.get("path_ms", math.nan)))
    solves = sum(p.stats.solves for p in rec.template.paths) - solves0
    warm = sum(p.stats.warm_starts for p in rec.template.paths) - warm0
    return {"plan_ms": plan_ms, "update_ms": update_ms, "nbv_ms": nbv_ms, "path_ms": path_ms,
            "nbv_step": nbv_step, "cpu_ms": cpu_ms,
            "path_warm_share": warm / solves if solves else None}


def _bench_cycle(cfg: BenchConfig, progress: Callable[[str], None]
                 ) -> tuple[dict[str, Any], dict[str, Any], dict[int, _Recording]]:
    cycle: dict[str, Any] = {}
    step: dict[str, Any] = {}
    recs: dict[int, _Recording] = {}
    for n, duration in cfg.cycle_durations_s.items():
        progress(f"cycle: recording a {duration:g} s episode with n = {n}")
        rec = record_episode(cycle_scenario(n, duration))
        recs[n] = rec
        recorded_summary = rec.template.summary()  # the recording's counters, before replays
        progress(f"cycle: replaying n = {n} ({len(rec.infos)} steps x {cfg.cycle_reps[n]})")
        r = _replay(rec, cfg.cycle_reps[n])
        plan = np.asarray(r["plan_ms"])
        tot = plan + np.asarray(r["update_ms"])
        nbv_mask = np.asarray(r["nbv_step"], dtype=bool)
        cyc = _stats_ms(plan)
        cyc.update({
            "n_robots": n, "n_targets": min(3, n), "steps": len(rec.infos),
            "reps": cfg.cycle_reps[n], "episode_s": duration,
            "nbv_steps_share": float(nbv_mask.mean()),
            "nbv_ms": _stats_ms(r["nbv_ms"]),
            "path_only_steps": _stats_ms(plan[~nbv_mask]),
            "nbv_steps": _stats_ms(plan[nbv_mask]),
            "path_ms_per_robot_p50": (float(np.nanmedian(r["path_ms"])) / n
                                      if r["path_ms"] else None),
            "live_p50_ms": _stats_ms(rec.live_plan_ms)["p50_ms"],
            "cpu_p50_ms": _stats_ms(r["cpu_ms"])["p50_ms"],
            "cpu_p95_ms": _stats_ms(r["cpu_ms"])["p95_ms"],
            "path_warm_share": r["path_warm_share"],
            "recording_wall_s": rec.wall_s,
            "goal_retargets": recorded_summary.get("goal_retargets"),
            "hybrid_fallbacks": recorded_summary.get("hybrid_fallbacks"),
            "solver_failures": rec.metrics.get("solver_failures"),
            "solver_solves": rec.metrics.get("solver_solves"),
        })
        cycle[f"n{n}"] = cyc
        st = _stats_ms(tot)
        st.update({"belief_update": _stats_ms(r["update_ms"]),
                   "live_belief_update_p50_ms": _stats_ms(rec.live_update_ms)["p50_ms"]})
        step[f"n{n}"] = st
    p5, p20 = lookup(cycle, "n5.p50_ms"), lookup(cycle, "n20.p50_ms")
    cycle["n20_over_n5"] = (p20 / p5) if p5 and p20 is not None else None
    cycle["how"] = ("states recorded from a JET episode per n (paper-multi, m = min(3, n) OIs "
                    "tracked from the start) and replayed in order on a pristine planner; "
                    "robots beyond five in further rows of five, 1 m apart, behind "
                    "paper-multi's start line (same 12 m x 12 m arena)")
    step["how"] = ("TeamBelief.update (track manager + untracked GM predict, negative update, "
                   "reduction) of the recorded state, then JetPlanner.plan")
    return cycle, step, recs


# ---------------------------------------------------------------------------
# 3. Belief step against the number of components
# ---------------------------------------------------------------------------


def _bench_belief(cfg: BenchConfig, rec: _Recording, progress: Callable[[str], None]
                  ) -> dict[str, Any]:
    from jet_mj.belief.team_belief import build_prior
    from jet_mj.belief.untracked import UntrackedBelief
    from jet_mj.scenario import load_scenario
    from jet_mj.sensing.detector import DetectionModel

    scenario = load_scenario("paper-multi")
    detector = DetectionModel.from_config(scenario.sensor)
    est = scenario.estimation
    dt = scenario.planner.dt_s
    poses = [np.asarray(info.robot_poses, dtype=float) for info in rec.infos]
    steps = min(cfg.belief_steps, len(poses))
    out: dict[str, Any] = {
        "how": ("UntrackedBelief.predict(dt) + update_negative(5 robot poses) (split, closed-form "
                f"update, Runnalls reduction) over {steps} steps of the recorded n = 5 episode, "
                "from paper-multi's prior"),
        "steps": steps}
    for k in cfg.belief_components:
        progress(f"belief: max_components = {k}")
        ub = UntrackedBelief(build_prior(scenario), detector, scenario.arena.bounds,
                             max_components=k, diffusion_m2_s=est.untracked_diffusion_m2_s,
                             obstacles=[(*ob.center_m, *ob.half_size_m)
                                        for ob in scenario.obstacles])
        ms, comps = [], []
        for j in range(steps):
            tic = time.perf_counter()
            ub.predict(dt)
            ub.update_negative(poses[j])
            ms.append(1e3 * (time.perf_counter() - tic))
            comps.append(ub.n_components)
        s = _stats_ms(ms)
        s["components_mean"] = float(np.mean(comps)) if comps else None
        out[f"k{k}"] = s
    return out


# ---------------------------------------------------------------------------
# 4. Episode real-time factor
# ---------------------------------------------------------------------------


def _bench_episode(cfg: BenchConfig, progress: Callable[[str], None]) -> dict[str, Any]:
    from jet_mj.episode import run_episode, spawn_rngs
    from jet_mj.scenario import dump_scenario, load_scenario, resolve

    def scenario_for(duration: float) -> Any:
        s = load_scenario("paper-multi", [f"duration_s={duration}", *REFERENCE_OVERRIDES])
        return resolve(s, spawn_rngs(s.seed)["scenario"])

    def run(scenario: Any, make: Callable[[Path], Any] | None, tmp: Path,
            path_workers: int = 1) -> dict[str, Any]:
        recorder = make(tmp) if make is not None else None
        tic = time.perf_counter()
        try:
            result = run_episode(scenario, recorders=[recorder] if recorder else [],
                                 path_workers=path_workers)
            if recorder is not None:
                recorder.close()
        except BaseException:
            if recorder is not None:
                with contextlib.suppress(Exception):
                    recorder.abort()
            raise
        wall = time.perf_counter() - tic
        m = result.metrics
        row = {"sim_s": m["duration_s"], "wall_s": wall, "digest": m.get("digest"),
               "path_rti_steps": m.get("path_rti_steps"),
               "path_rti_fallbacks": m.get("path_rti_fallbacks"),
               "realtime_factor": m["duration_s"] / wall,
               "episode_realtime_factor": m.get("realtime_factor"),
               "planner_ms_p50": m.get("planner_ms_p50"),
               "belief_update_ms_p50": m.get("belief_update_ms_p50"),
               "wall_time_s": m.get("wall_time_s"),
               **{f"wall_{k}_s": m.get(f"wall_{k}_s") for k in WALL_STAGES}}
        if recorder is not None:
            for attr in ("log_time_s", "render_s", "frames"):
                if hasattr(recorder, attr):
                    row[f"recorder_{attr}"] = getattr(recorder, attr)
            files = [p for p in tmp.iterdir() if p.is_file()]
            row["output_mb"] = sum(p.stat().st_size for p in files) / 2**20
        return row

    out: dict[str, Any] = {"scenario": "paper-multi", "duration_s": cfg.episode_s,
                           "overrides": list(REFERENCE_OVERRIDES)}
    with tempfile.TemporaryDirectory(prefix="jet-mj-bench-") as tmp_s:
        tmp = Path(tmp_s)
        scenario = scenario_for(cfg.episode_s)
        try:
            from jet_mj.record.rerun_log import RerunRecorder

            rerun_error = None
        except Exception as exc:  # noqa: BLE001 - a recorder in flux is a value here
            rerun_error = f"RerunRecorder unavailable: {type(exc).__name__}: {exc}"

        def make_rerun(d: Path) -> Any:
            d.mkdir()
            try:
                return RerunRecorder(d / "recording.rrd", scenario,
                                     scenario_toml=dump_scenario(scenario))
            except TypeError:  # an older signature: (path, scenario)
                return RerunRecorder(d / "recording.rrd", scenario)

        plain_rows, rerun_rows = [], []
        for rep in range(cfg.episode_reps):  # interleaved, so drifting load hits both alike
            progress(f"episode: {cfg.episode_s:g} s, no recorders ({rep + 1}/"
                     f"{cfg.episode_reps})")
            plain_rows.append(run(scenario, None, tmp / f"plain{rep}"))
            if rerun_error is None:
                progress(f"episode: {cfg.episode_s:g} s, Rerun ({rep + 1}/{cfg.episode_reps})")
                try:
                    rerun_rows.append(run(scenario, make_rerun, tmp / f"rerun{rep}"))
                except Exception as exc:  # noqa: BLE001
                    interrupts.reraise(exc)
                    rerun_error = f"RerunRecorder failed: {type(exc).__name__}: {exc}"
        base = _median_row(plain_rows)
        out.update(base)
        # The path OCP's derivatives interpreted instead of compiled (jet_mj.codegen): the
        # speed-up, and the check that compiling changes no result.
        progress(f"episode: {cfg.episode_s:g} s, interpreted path functions")
        with _env("JET_MJ_CODEGEN", "0"):
            interpreted = run(scenario, None, tmp / "interpreted")
        interpreted["codegen_speedup"] = interpreted["wall_s"] / base["wall_s"]
        out["interpreted"] = interpreted
        # The robots' path solves in PATH_WORKERS processes (jet_mj.planning.path_pool):
        # the same metrics, in less wall time where cores are idle. Worker start-up counts.
        progress(f"episode: {cfg.episode_s:g} s, path solves in {PATH_WORKERS} processes")
        pooled = run(scenario, None, tmp / "pooled", path_workers=PATH_WORKERS)
        pooled["workers"] = PATH_WORKERS
        pooled["speedup"] = base["wall_s"] / pooled["wall_s"]
        out["path_workers"] = pooled
        digests = [r["digest"] for r in plain_rows + rerun_rows]
        reference, difference = reference_digest(cfg.episode_s)
        checked = [r["digest"] for r in plain_rows + rerun_rows + [interpreted, pooled]]
        out["results_unchanged"] = {
            "how": ("every run's metrics digest against REFERENCE_DIGESTS: this code's "
                    "episode at the shipped default (jet-mj run paper-multi --duration D "
                    "--seed 0) on the same numerical environment"),
            "reference_digest": reference,
            "environment": numerical_environment(),
            "environment_difference": difference, "digests": digests,
            "interpreted_digest": interpreted["digest"], "pooled_digest": pooled["digest"],
            "checked_digests": checked,
            "compiled_equals_interpreted": all(d == interpreted["digest"] for d in digests),
            "pooled_equals_serial": all(d == pooled["digest"] for d in digests),
            "same_as_reference": (None if reference is None
                                  else all(d == reference for d in checked))}
        if rerun_error is None:
            rr_row = _median_row(rerun_rows)
            rr_row["overhead_pct"] = 100.0 * (rr_row["wall_s"] / base["wall_s"] - 1.0)
            if rr_row.get("recorder_log_time_s") is not None:
                # The recorder's own time per episode: the overhead without the noise of
                # two separate runs on a shared machine.
                rr_row["recorder_share_pct"] = (100.0 * rr_row["recorder_log_time_s"]
                                                / rr_row["wall_s"])
            out["rerun"] = rr_row
        else:
            out["rerun"] = {"realtime_factor": None, "reason": rerun_error}

        progress(f"episode: {cfg.video_s:g} s, video {cfg.video_size[0]}x{cfg.video_size[1]}")
        out["video"] = _video_run(cfg, scenario_for, run, base, tmp)
    return out


@contextlib.contextmanager
def _env(name: str, value: str) -> Iterator[None]:
    """``os.environ[name] = value`` inside the block, restored after it."""
    before = os.environ.get(name)
    os.environ[name] = value
    try:
        yield
    finally:
        if before is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = before


def _median_row(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The runs of one variant: median wall time (and of every other number), and each run's."""
    out = dict(rows[0])
    for key, value in rows[0].items():
        if isinstance(value, int | float) and not isinstance(value, bool):
            out[key] = float(np.median([r[key] for r in rows]))
    out["realtime_factor"] = out["sim_s"] / out["wall_s"]
    out["runs"] = len(rows)
    out["wall_s_runs"] = [r["wall_s"] for r in rows]
    return out


def _video_run(cfg: BenchConfig, scenario_for: Callable, run: Callable, base: dict,
               tmp: Path) -> dict[str, Any]:
    try:
        from jet_mj.record.video import VideoParams, VideoRecorder, probe_gl
    except Exception as exc:  # noqa: BLE001
        return {"realtime_factor": None,
                "reason": f"jet_mj.record.video unavailable: {type(exc).__name__}: {exc}"}
    try:
        gl = probe_gl()
    except Exception as exc:  # noqa: BLE001
        return {"realtime_factor": None, "reason": f"no OpenGL: {type(exc).__name__}: {exc}"}
    scenario = scenario_for(cfg.video_s)
    w, h = cfg.video_size

    def make(d: Path) -> Any:
        d.mkdir()
        return VideoRecorder(d / "video.mp4", scenario, VideoParams(width=w, height=h,
                                                                    progress=False),
                             announce=False)

    try:
        row = run(scenario, make, tmp / "video")
    except Exception as exc:  # noqa: BLE001
        interrupts.reraise(exc)
        return {"realtime_factor": None, "reason": f"video failed: {type(exc).__name__}: {exc}"}
    row["size"] = f"{w}x{h}"
    row["gl_renderer"] = gl.get("GL_RENDERER") or gl.get("renderer") or str(gl)
    if cfg.video_s == cfg.episode_s:
        row["overhead_pct"] = 100.0 * (row["wall_s"] / base["wall_s"] - 1.0)
    return row


# ---------------------------------------------------------------------------
# 5. Monte Carlo scaling
# ---------------------------------------------------------------------------


def _start_worker(scenario: str, planner: str) -> None:
    """What a Monte Carlo worker does before its first step (run in a spawned process)."""
    from jet_mj.episode import make_planner
    from jet_mj.scenario import load_scenario

    make_planner(load_scenario(scenario, [f'planner.name="{planner}"']))


def _worker_startup_s(scenario: str, planner: str) -> float:
    """Wall time to spawn one worker, import the testbed and build its planner, s."""
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    tic = time.perf_counter()
    # As a Monte Carlo worker: it ignores SIGINT and SIGTERM, and this process stops it.
    pool = ProcessPoolExecutor(1, mp_context=get_context("spawn"), initializer=interrupts.ignore)
    try:
        pool.submit(_start_worker, scenario, planner).result()
    except BaseException:
        interrupts.stop_pool(pool)
        raise
    pool.shutdown()
    return time.perf_counter() - tic


def _bench_montecarlo(cfg: BenchConfig, progress: Callable[[str], None]) -> dict[str, Any]:
    from jet_mj.experiments.montecarlo import run_montecarlo

    out: dict[str, Any] = {"scenario": "paper-multi", "runs": cfg.mc_runs,
                           "planner": cfg.mc_planner, "duration_s": cfg.mc_duration_s,
                           "backend": "process (spawn)"}
    progress("montecarlo: start-up of one spawned worker")
    out["worker_startup_s"] = _worker_startup_s("paper-multi", cfg.mc_planner)
    with tempfile.TemporaryDirectory(prefix="jet-mj-bench-mc-") as tmp_s:
        for workers in (1, 2):
            progress(f"montecarlo: {cfg.mc_runs} runs, {workers} worker(s)")
            tic = time.perf_counter()
            summary = run_montecarlo("paper-multi", runs=cfg.mc_runs,
                                     planners=[cfg.mc_planner],
                                     out_dir=Path(tmp_s) / f"w{workers}", workers=workers,
                                     overrides=[f"duration_s={cfg.mc_duration_s}"])
            wall = time.perf_counter() - tic
            errors = summary["planners"][cfg.mc_planner]["errors"]
            out[f"workers{workers}"] = {"wall_s": wall, "errors": errors}
    out["speedup"] = out["workers1"]["wall_s"] / out["workers2"]["wall_s"]
    out["efficiency"] = out["speedup"] / 2.0
    return out


# ---------------------------------------------------------------------------
# The whole bench
# ---------------------------------------------------------------------------


def _goals(bench: dict[str, Any]) -> dict[str, Any]:
    goals = {}
    for name, (desc, key, op, thr) in GOALS.items():
        value = lookup(bench, key)
        if value is None:
            passed = None
        else:
            passed = bool(value <= thr) if op == "<=" else bool(value >= thr)
        goals[name] = {"description": desc, "key": key, "value": value, "op": op,
                       "threshold": thr, "pass": passed}
    return goals


def run_bench(out_dir: Path, *, quick: bool = False,
              progress: Callable[[str], None] | None = None,
              command: str | None = None) -> dict[str, Any]:
    """Run the benchmark; write ``out_dir / bench.json`` and its figure ``bench.png`` / ``.svg``.

    Both are written atomically, the figure after the JSON
    (:func:`jet_mj.bench_figure.plot_bench`).

    Parameters
    ----------
    out_dir : output folder (created if missing).
    quick : a reduced run (few repetitions, 1 s episodes) for the tests, under a minute.
    progress : called with a one-line message as each part starts.
    command : the command line, for the ``provenance`` section
        (:mod:`jet_mj.experiments.provenance`).

    Returns
    -------
    The contents of ``bench.json``.
    """
    from jet_mj.gl_backend import choose_gl_backend

    choose_gl_backend()  # before anything imports MuJoCo (the video part renders)
    from jet_mj.atomic_io import write_json_atomic
    from jet_mj.experiments.provenance import provenance

    origin = provenance(command)
    say = progress or (lambda _msg: None)
    cfg = QUICK if quick else FULL
    out_dir = Path(out_dir)
    tic = time.perf_counter()
    bench: dict[str, Any] = {"schema_version": SCHEMA_VERSION, "quick": quick,
                             **_environment()}
    cycle, step, recs = _bench_cycle(cfg, say)
    bench["cycle"], bench["step"] = cycle, step
    bench["path_ocp"] = _bench_path_ocp(cfg, recs[5], say)
    bench["belief"] = _bench_belief(cfg, recs[5], say)
    del recs
    bench["episode"] = _bench_episode(cfg, say)
    bench["montecarlo"] = _bench_montecarlo(cfg, say)
    bench["load_average_end"] = _load()
    bench["bench_wall_s"] = time.perf_counter() - tic
    bench["command"] = "jet-mj bench --out DIR" + (" (quick)" if quick else "")
    bench["goals"] = _goals(bench)
    bench["provenance"] = origin
    bench = _finite_or_none(bench)
    interrupts.pending()  # figures a signal disturbed are not written
    write_json_atomic(out_dir / BENCH_FILE, bench)
    save_figure(plot_bench(bench), out_dir / BENCH_FIGURE)
    return bench


def _fmt(v: Any, unit: str = "", digits: int = 2) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int | float):
        return f"{v:.{digits}f}{unit}"
    return str(v)


def format_table(bench: dict[str, Any]) -> str:
    """The figures and the goals of a ``bench.json`` as a plain-text table."""
    g = lambda key: lookup(bench, key)  # noqa: E731
    lines = [f"jet-mj bench  {bench.get('date', '')}  {bench.get('cpu', '')} "
             f"({bench.get('cpu_count')} cores)  load {bench.get('load_average_start')} -> "
             f"{bench.get('load_average_end')}" + ("  [quick]" if bench.get("quick") else "")]
    v = bench.get("versions", {})
    lines.append("versions: " + ", ".join(f"{k} {v[k]}" for k in sorted(v) if v[k]))
    rows = [("what", "p50 ms", "p95 ms", "max ms", "note")]
    po = bench.get("path_ocp", {})
    # A bench.json that names no solver holds IPOPT solves.
    solver = str(g("path_ocp.problem.solver") or "ipopt").upper()
    rows.append((f"path OCP warm, ours ({solver})", _fmt(g("path_ocp.median_ms")),
                 _fmt(g("path_ocp.p95_ms")), _fmt(g("path_ocp.max_ms")),
                 f"{_fmt(g('path_ocp.warm.count'), digits=0)} solves, CPU p50 "
                 f"{_fmt(g('path_ocp.warm.ours_cpu_median_ms'))} ms, functions "
                 + ("compiled" if g("path_ocp.codegen") in ("compiled", "cached")
                    else "interpreted")))
    rti = g("path_ocp.rti") or {}
    if rti:
        share = rti.get("fallback_share")
        rows.append(("  of which RTI steps", _fmt(g("path_ocp.rti.step_ms.p50_ms")),
                     _fmt(g("path_ocp.rti.step_ms.p95_ms")),
                     _fmt(g("path_ocp.rti.step_ms.max_ms")),
                     f"RTI steps {rti.get('steps')}, IPOPT fallbacks {rti.get('fallbacks')} "
                     f"({_fmt(None if share is None else 100 * share, '%', 1)}, fallback p50 "
                     f"{_fmt(g('path_ocp.rti.fallback_ms.p50_ms'))} ms)"))
    if g("path_ocp.ipopt_median_ms") is not None:
        rows.append(("path OCP warm, IPOPT twin", _fmt(g("path_ocp.ipopt_median_ms")),
                     _fmt(g("path_ocp.ipopt_p95_ms")), _fmt(g("path_ocp.ipopt_max_ms")),
                     f"the same {_fmt(g('path_ocp.ipopt.count'), digits=0)} calls: "
                     f"ours / IPOPT p50 {_fmt(g('path_ocp.rti_over_ipopt_median'), digits=3)}, "
                     f"p95 {_fmt(g('path_ocp.rti_over_ipopt_p95'), digits=3)}; IPOPT "
                     "iterations p50 "
                     f"{_fmt(g('path_ocp.ipopt.ipopt_iterations_median'), digits=0)}"))
    gap = g("path_ocp.objective_gap") or {}
    if gap.get("count"):
        pct = lambda v: "n/a" if v is None else f"{100 * v:.3g} %"  # noqa: E731
        rows.append(("path OCP objective gap", "", "", "",
                     f"(J_IPOPT - J_ours) / max(|J_IPOPT|, {gap.get('floor_s'):g} s) over "
                     f"{gap['count']} calls: median {pct(gap.get('median'))}, p95 "
                     f"{pct(gap.get('p95'))}, max {pct(gap.get('max'))} (> 0: ours worse)"))
    ip = bench.get("path_ocp", {}).get("interpreted") or {}
    if ip.get("p50_ms") is not None:
        rows.append(("path OCP, interpreted", _fmt(ip["p50_ms"]), _fmt(ip["p95_ms"]),
                     _fmt(ip["max_ms"]),
                     f"the same solves: compiled {_fmt(ip.get('speedup_median'), 'x')} "
                     f"faster, identical plans {ip.get('identical_plans')}/{ip.get('count')}"))
    if g("path_ocp.drake_snopt_median_ms") is not None:
        rows.append(("path OCP warm, DRAKE+SNOPT", _fmt(g("path_ocp.drake_snopt_median_ms")),
                     _fmt(g("path_ocp.drake_snopt_p95_ms")), _fmt(g("path_ocp.warm.drake_max_ms")),
                     f"ratio {_fmt(g('path_ocp.ratio_median'))}, CPU p50 "
                     f"{_fmt(g('path_ocp.warm.drake_cpu_median_ms'))} ms, Python callbacks "
                     f"{_fmt(100 * (g('path_ocp.warm.drake_callback_share') or 0), '%', 0)}"))
        rows.append(("path OCP cold, ours", _fmt(g("path_ocp.cold.ours_median_ms")),
                     _fmt(g("path_ocp.cold.ours_p95_ms")), _fmt(g("path_ocp.cold.ours_max_ms")),
                     f"{_fmt(g('path_ocp.cold.count'), digits=0)} solves"))
        rows.append(("path OCP cold, DRAKE+SNOPT", _fmt(g("path_ocp.cold.drake_median_ms")),
                     _fmt(g("path_ocp.cold.drake_p95_ms")), _fmt(g("path_ocp.cold.drake_max_ms")),
                     f"ratio {_fmt(g('path_ocp.cold.ratio_median'))}"))
        tight = g("path_ocp.accuracy.tight_rel_diff_max")
        rows.append(("path OCP objectives", "", "", "",
                     f"same optima at tight tolerances: {_fmt(g('path_ocp.objective_agree'))} "
                     f"(max rel. diff {'n/a' if tight is None else f'{tight:.1e}'}); timed "
                     "solves within 1e-4 of DRAKE's: ours "
                     f"{_fmt(100 * (g('path_ocp.timed_objective_agree_share') or 0), '%', 0)}"
                     + ("" if g("path_ocp.ipopt_timed_objective_agree_share") is None else
                        ", IPOPT twin " + _fmt(
                            100 * g("path_ocp.ipopt_timed_objective_agree_share"), "%", 0))))
    else:
        rows.append(("path OCP, DRAKE+SNOPT", "n/a", "n/a", "n/a", str(po.get("reason"))))
    for n in (1, 5, 10, 20):
        c = g(f"cycle.n{n}")
        if c:
            rows.append((f"planning step n={n}", _fmt(c["p50_ms"]), _fmt(c["p95_ms"]),
                         _fmt(c["max_ms"]), f"{c['count']} steps, NBV in "
                         f"{_fmt(100 * c['nbv_steps_share'], '%', 0)}, CPU p50 "
                         f"{_fmt(c.get('cpu_p50_ms'))} ms"))
    for n in (1, 5, 10, 20):
        s = g(f"step.n{n}")
        if s:
            rows.append((f"step (belief + plan) n={n}", _fmt(s["p50_ms"]), _fmt(s["p95_ms"]),
                         _fmt(s["max_ms"]),
                         f"belief update p50 {_fmt(s['belief_update']['p50_ms'])} ms"))
    for key, b in sorted((k, x) for k, x in (bench.get("belief") or {}).items()
                         if k.startswith("k")):
        rows.append((f"belief step K={key[1:]}", _fmt(b["p50_ms"]), _fmt(b["p95_ms"]),
                     _fmt(b["max_ms"]), f"{_fmt(b.get('components_mean'), digits=1)} components"))
    ep = bench.get("episode", {})
    rows.append(("episode, no recorders", "", "", "",
                 f"{_fmt(ep.get('realtime_factor'), 'x')} real time "
                 f"({_fmt(ep.get('duration_s'), ' s', 0)})"
                 + (f"; {wall_breakdown(ep)}" if ep.get("wall_planning_s") is not None else "")))
    ip = ep.get("interpreted") or {}
    if ip:
        rows.append(("episode, interpreted paths", "", "", "",
                     f"{_fmt(ip.get('realtime_factor'), 'x')} real time, "
                     f"{_fmt(ip.get('codegen_speedup'), 'x')} the compiled run's wall time"))
    pw = ep.get("path_workers") or {}
    if pw:
        rows.append((f"episode, {pw.get('workers')} path workers", "", "", "",
                     f"{_fmt(pw.get('realtime_factor'), 'x')} real time, "
                     f"{_fmt(pw.get('speedup'), 'x')} faster than serial"))
    same = ep.get("results_unchanged") or {}
    if same:
        rows.append(("episode metrics", "", "", "",
                     f"compiled = interpreted: {_fmt(same.get('compiled_equals_interpreted'))}; "
                     f"pooled = serial: {_fmt(same.get('pooled_equals_serial'))}; "
                     + (f"same as the reference digest {same.get('reference_digest')}: "
                        f"{_fmt(same.get('same_as_reference'))}"
                        if same.get("environment_difference") is None else
                        "no reference digest for this environment (reference "
                        f"{same['environment_difference']})")))
    rr = ep.get("rerun") or {}
    rows.append(("episode, Rerun", "", "", "",
                 f"{_fmt(rr.get('realtime_factor'), 'x')} real time, overhead "
                 f"{_fmt(rr.get('overhead_pct'), '%', 1)} (wall), recorder's own time "
                 f"{_fmt(rr.get('recorder_share_pct'), '%', 1)}" if rr.get("realtime_factor")
                 else str(rr.get("reason"))))
    vid = ep.get("video") or {}
    rows.append(("episode, video", "", "", "",
                 f"{_fmt(vid.get('realtime_factor'), 'x')} real time, {vid.get('size')}, "
                 f"{_fmt(vid.get('sim_s'), ' s', 1)}" if vid.get("realtime_factor")
                 else str(vid.get("reason"))))
    mc = bench.get("montecarlo", {})
    rows.append(("Monte Carlo 1 -> 2 workers", "", "", "",
                 f"speedup {_fmt(mc.get('speedup'), 'x')} on {mc.get('runs')} runs "
                 f"({mc.get('planner')}, {mc.get('duration_s')} s); one worker's start-up "
                 f"{_fmt(mc.get('worker_startup_s'), ' s')}"))
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    for r in rows:
        lines.append("  ".join(r[i].ljust(widths[i]) if i == 0 else r[i].rjust(widths[i])
                               for i in range(4)) + "  " + r[4])
    lines.append("goals:")
    for goal in (bench.get("goals") or {}).values():
        verdict = {True: "PASS", False: "FAIL", None: "n/a "}[goal["pass"]]
        lines.append(f"  {verdict}  {goal['description']}: {format_value(goal['value'])}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``python -m jet_mj.bench --out DIR [--quick]`` (the same as ``jet-mj bench``)."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m jet_mj.bench", description=__doc__
                                     .split("\n")[0])
    parser.add_argument("--out", required=True, type=Path, help="output folder")
    parser.add_argument("--quick", action="store_true", help="the reduced run of the tests")
    args = parser.parse_args(argv)
    tic = time.perf_counter()

    def say(msg: str) -> None:
        print(f"[{time.perf_counter() - tic:7.1f} s] {msg}", file=sys.stderr, flush=True)

    bench = run_bench(args.out, quick=args.quick, progress=say)
    print(format_table(bench))
    print(f"{args.out / BENCH_FILE}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
