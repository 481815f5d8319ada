"""The paper's three simulation studies (Sec. V), as ``jet-mj study NAME --out DIR``.

:func:`run_study` runs one of :data:`STUDIES`, writes ``DIR/study.json``
(atomically) and its figures (PNG + SVG), and returns the dict it wrote.
``docs/studies.md`` lists every definition, choice and result; the short form:

``control-authority`` (Sec. V-A)
    ``paper-single`` (one robot, one OI tracked from the start, a prior nearly
    uniform except for a peak at the bottom-right corner, the OI moving
    deterministically at ``|(0.2, -0.1)| = 0.2236 m/s``) run three times with
    the robot's top speed set to the OI speed plus an *excess control
    authority* of 0.3, 0.8 and 2.3 m/s. Per run: the mean distance from the
    robot to the OI's path, the prior mass swept, the planned-realised gap,
    whether the robot visited the prior's peak (:class:`ControlAuthorityParams`).
``multi`` (Sec. V-B)
    ``paper-multi`` (five robots, three OIs) with snapshots at t in {0, 2, 8} s:
    discovery times, role switches (time, robot, OI before and after), and
    whether the NBV points of the exploring robots stayed ``M`` apart.
``covariance`` (Sec. V-C)
    10,000 Monte Carlo runs of one tracked OI's Kalman filter, measured with
    probability ``p`` once per horizon ``T = 2 s`` for 20 horizons, at
    ``p = 0.65`` and ``0.75``; the spectral norm of the position block of the
    covariance after the last measurement chance, against the paper's
    numbers and the Sinopoli et al. (2004) bounds on the expected covariance.
    The OI process noise and the measurement noise, which the paper does not
    give, are calibrated by :func:`calibrate_noise` and committed as
    :data:`CALIBRATED_ACCEL_NOISE_Q_M2_S3` and :data:`CALIBRATED_MEAS_STD_M`.

The paper says the covariance study uses "the same OI process and measurement
noise statistics ... as compared to the prior studies", so studies 1 and 2 run
with the calibrated ``targets.accel_noise_q`` (an override recorded in
``study.json``; a no-op once the scenario files carry it).

Randomness: every study is seeded (episodes by their scenario seed, the Monte
Carlo by :attr:`CovarianceStudyParams.seed` through
:class:`numpy.random.SeedSequence`), so the same call gives the same numbers.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field, replace
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from jet_mj import interrupts
from jet_mj.atomic_io import write_json_atomic
from jet_mj.experiments.montecarlo import wilson_interval
from jet_mj.motion_model import ConstantVelocityModel
from jet_mj.record import covariance_norm
from jet_mj.scenario import ScenarioError, load_scenario

STUDIES = ("control-authority", "multi", "covariance")
"""The study names :func:`run_study` accepts."""

STUDY_SCHEMA_VERSION = 1
"""Version of the ``study.json`` layout; bumped when a key is renamed or removed."""

Progress = Callable[[int, int], None]
"""``progress(done, total)``: called as a study's units of work finish (episodes, or
Monte Carlo batches), like the ``montecarlo`` sweep's callback."""

# ---------------------------------------------------------------------------
# Calibrated noise (study 3; see calibrate_noise and docs/studies.md)
# ---------------------------------------------------------------------------

CALIBRATED_ACCEL_NOISE_Q_M2_S3 = 0.00925
"""OI white-noise acceleration intensity ``q`` per axis, m^2/s^3, that reproduces
the paper's covariance study: :func:`calibrate_noise` with its default grid
returns 0.009246 (rounded to three digits here). The data only pin ``q`` along
a ridge with :data:`CALIBRATED_MEAS_STD_M` (docs/studies.md)."""

CALIBRATED_MEAS_STD_M = 0.265
"""Standard deviation of the OI position measurement per axis, m (``R = sigma^2 I``);
:func:`calibrate_noise` returns 0.2649."""

PAPER_COVARIANCE: Mapping[float, Mapping[str, float]] = {
    0.65: {"fraction_below_0.1": 0.648, "fraction_below_0.27": 0.877, "mean_m2": 0.265},
    0.75: {"fraction_below_0.1": 0.754, "fraction_below_0.27": 0.935, "mean_m2": 0.154},
}
"""The paper's Sec. V-C numbers per detection probability ``p = 1 - alpha``."""

FRACTION_TOLERANCE = 0.015
"""Pass criterion: each fraction within 1.5 percentage points of the paper's."""

MEAN_REL_TOLERANCE = 0.10
"""Pass criterion: each mean within 10 % of the paper's."""

H_POSITION = np.hstack([np.eye(2), np.zeros((2, 2))])
H_POSITION.setflags(write=False)


# ===========================================================================
# Study 3: distribution of the tracked OI's covariance
# ===========================================================================


@dataclass(frozen=True, kw_only=True)
class CovarianceStudyParams:
    """The covariance Monte Carlo (Sec. V-C).

    Attributes
    ----------
    runs : Monte Carlo runs per detection probability.
    horizons : number of horizons ``T``; the norm is read at ``t = horizons T``.
    horizon_s : ``T``, s.
    detect_probs : probabilities ``p`` of measuring the OI at each horizon.
    accel_noise_q : OI process noise ``q``, m^2/s^3.
    meas_std_m : position measurement std per axis, m.
    initial_velocity_std_m_s : velocity std of the track at ``t = 0`` (it
        starts at a first detection: position ``N(z, sigma^2 I)``, velocity
        ``N(0, s_v^2 I)``, as :meth:`TrackedTarget.from_detection`), m/s.
    predict_dt_s : ``None`` predicts over ``T`` in one step; a value predicts in
        steps of ``predict_dt_s`` (must divide ``T``). For the exactly
        discretised CV model both give the same covariance (checked in tests).
    thresholds_m2 : norms whose ``P(norm < threshold)`` is reported, m^2.
    seed : root seed; detection probability ``k`` uses child ``k`` of it.
    """

    runs: int = 10_000
    horizons: int = 20
    horizon_s: float = 2.0
    detect_probs: tuple[float, ...] = (0.65, 0.75)
    accel_noise_q: float = CALIBRATED_ACCEL_NOISE_Q_M2_S3
    meas_std_m: float = CALIBRATED_MEAS_STD_M
    initial_velocity_std_m_s: float = 0.3
    predict_dt_s: float | None = None
    thresholds_m2: tuple[float, ...] = (0.1, 0.27)
    seed: int = 0

    def __post_init__(self) -> None:
        if not (isinstance(self.runs, int) and self.runs >= 1):
            raise ValueError(f"runs = {self.runs!r}: must be a positive integer")
        if not (isinstance(self.horizons, int) and self.horizons >= 1):
            raise ValueError(f"horizons = {self.horizons!r}: must be a positive integer")
        for name in ("horizon_s", "meas_std_m", "initial_velocity_std_m_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} = {v!r}: must be positive and finite")
        if not (math.isfinite(self.accel_noise_q) and self.accel_noise_q >= 0):
            raise ValueError(f"accel_noise_q = {self.accel_noise_q!r}: must be >= 0 and finite")
        if not self.detect_probs or not all(0 < p <= 1 for p in self.detect_probs):
            raise ValueError(f"detect_probs = {self.detect_probs!r}: each must lie in (0, 1]")
        if self.predict_dt_s is not None:
            k = self.horizon_s / self.predict_dt_s
            if not (self.predict_dt_s > 0 and abs(k - round(k)) < 1e-9):
                raise ValueError(f"predict_dt_s = {self.predict_dt_s!r}: must divide "
                                 f"horizon_s = {self.horizon_s}")

    def initial_cov(self) -> np.ndarray:
        """(4, 4) covariance at ``t = 0`` (state px, py, vx, vy)."""
        return np.diag([self.meas_std_m**2] * 2 + [self.initial_velocity_std_m_s**2] * 2)


def simulate_covariances(params: CovarianceStudyParams, detect_prob: float,
                         rng: np.random.Generator) -> np.ndarray:
    """Final covariances of ``params.runs`` Kalman filters with intermittent measurements.

    Each run starts at :meth:`CovarianceStudyParams.initial_cov`, then for each
    of ``params.horizons`` horizons predicts over ``T`` with the CV model
    (:class:`~jet_mj.motion_model.ConstantVelocityModel`, exact discretisation) and
    is measured (position, ``R = sigma^2 I``, Joseph-form update) with
    probability ``detect_prob``. Vectorised over the runs.

    Parameters
    ----------
    params : the study's parameters.
    detect_prob : probability ``p`` of a measurement at each horizon.
    rng : the random source of the Bernoulli draws.

    Returns
    -------
    (runs, 4, 4) covariances at ``t = horizons T``, after the last update chance.
    """
    n = params.runs
    dt = params.horizon_s if params.predict_dt_s is None else params.predict_dt_s
    n_sub = int(round(params.horizon_s / dt))
    model = ConstantVelocityModel(q=params.accel_noise_q, dt_s=dt)
    F, Q = model.F, model.Q
    R = params.meas_std_m**2 * np.eye(2)
    H = H_POSITION
    eye = np.eye(4)
    hits = rng.random((params.horizons, n)) < detect_prob
    P = np.broadcast_to(params.initial_cov(), (n, 4, 4)).copy()
    for k in range(params.horizons):
        for _ in range(n_sub):
            P = F @ P @ F.T + Q
        h = hits[k]
        if h.any():
            Ph = P[h]
            S = Ph[:, :2, :2] + R
            K = Ph[:, :, :2] @ np.linalg.inv(S)  # P H' S^-1, (k, 4, 2)
            A = eye - K @ H
            Pn = A @ Ph @ np.swapaxes(A, 1, 2) + K @ R @ np.swapaxes(K, 1, 2)
            P[h] = 0.5 * (Pn + np.swapaxes(Pn, 1, 2))
    return P


def axis_position_variance(q: float, meas_var_m2: float, hits: np.ndarray, *,
                           horizon_s: float = 2.0, initial_velocity_var: float = 0.09
                           ) -> np.ndarray:
    """Fast per-axis form of :func:`simulate_covariances`: the final position variance.

    With isotropic ``Q``, ``R`` and initial covariance the two axes decouple
    and stay identical, so the position block is ``a I`` and its spectral norm
    is ``a``. This runs the 2x2 (position, velocity) Riccati recursion of one
    axis in closed form (no matrix calls), for the calibration search.

    Parameters
    ----------
    q : process noise, m^2/s^3.
    meas_var_m2 : measurement variance ``sigma^2``, m^2.
    hits : (runs, horizons) booleans, measurement at the end of each horizon.
    horizon_s : ``T``, s.
    initial_velocity_var : velocity variance at ``t = 0``, m^2/s^2.

    Returns
    -------
    (runs,) position variance after the last update chance, m^2.
    """
    T, r = horizon_s, meas_var_m2
    h = np.asarray(hits, dtype=float)
    n = h.shape[0]
    a = np.full(n, r)  # var(p)
    b = np.zeros(n)  # cov(p, v)
    c = np.full(n, float(initial_velocity_var))  # var(v)
    qa, qb, qc = q * T**3 / 3, q * T**2 / 2, q * T
    for k in range(h.shape[1]):
        a, b, c = a + 2 * T * b + T * T * c + qa, b + T * c + qb, c + qc
        g = h[:, k] / (a + r)  # zero where there is no measurement
        a, b, c = a - g * a * a, b - g * a * b, c - g * b * b
    return a


def covariance_statistics(norms: np.ndarray, thresholds_m2: Sequence[float]) -> dict[str, Any]:
    """Fractions below each threshold and the mean, with Monte Carlo errors.

    Returns
    -------
    ``fraction_below_<t>``, ``fraction_below_<t>_se`` (binomial standard error
    ``sqrt(f (1 - f) / n)``) and ``fraction_below_<t>_ci95`` (Wilson) per
    threshold; ``mean_m2``, ``mean_m2_se`` (sample std / sqrt(n)); ``median_m2``,
    ``p95_m2``, ``max_m2`` and ``runs``.
    """
    x = np.asarray(norms, dtype=float)
    n = len(x)
    out: dict[str, Any] = {"runs": n}
    for t in thresholds_m2:
        k = int(np.sum(x < t))
        f = k / n
        key = f"fraction_below_{t:g}"
        out[key] = f
        out[f"{key}_se"] = math.sqrt(f * (1 - f) / n)
        out[f"{key}_ci95"] = list(wilson_interval(k, n))
    out["mean_m2"] = float(x.mean())
    out["mean_m2_se"] = float(x.std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan
    out["median_m2"] = float(np.median(x))
    out["p95_m2"] = float(np.quantile(x, 0.95))
    out["max_m2"] = float(x.max())
    return out


def _posterior(M: np.ndarray, R: np.ndarray, lam: float) -> np.ndarray:
    """``h_lam(M) = M - lam M H' (H M H' + R)^-1 H M``: the expected update of a prior ``M``."""
    S = M[:2, :2] + R
    MH = M[:, :2]
    out = M - lam * MH @ np.linalg.solve(S, MH.T)
    return 0.5 * (out + out.T)


@dataclass(frozen=True, kw_only=True)
class ExpectedCovarianceBounds:
    """Bounds on the expected covariance of Kalman filtering with intermittent observations.

    Sinopoli et al. (2004), "Kalman filtering with intermittent observations",
    IEEE TAC 49(9), Theorems 3-5, for the prediction covariance
    ``P_{t+1|t}`` with arrival probability ``lam``: the lower bound
    ``S = (1 - lam) A S A' + Q`` (Lyapunov) and the upper bound ``V = g_lam(V)``,
    the modified algebraic Riccati equation (MARE)
    ``g_lam(X) = A X A' + Q - lam A X C' (C X C' + R)^-1 C X A'``. They bound
    ``lim E[P_{t+1|t}]``. Because ``P_{t+1|t} = A P_{t|t} A' + Q`` is affine and
    monotone in ``P_{t|t}`` (``A`` invertible), they map one to one onto bounds
    of the filtered covariance ``P_{t|t}`` that the study reads:
    ``(1 - lam) S <= lim E[P_{t|t}] <= h_lam(V)``. The finite-horizon forms,
    from the study's initial covariance, are the recursions
    ``L_k = (1 - lam)(A L_{k-1} A' + Q)`` and ``U_k = h_lam(A U_{k-1} A' + Q)``;
    ``L_k <= E[P_{k|k}] <= U_k`` at every ``k`` (``P_{k|k} >= (1 - gamma_k) M_k``;
    ``h_lam`` is monotone and concave, so Jensen's inequality gives the upper one).

    Attributes
    ----------
    detect_prob : the arrival probability ``lam``.
    lower_limit, upper_limit : (4, 4) limit bounds of ``E[P_{t|t}]``.
    lower_final, upper_final : (4, 4) finite-horizon bounds at ``k = horizons``.
    lower_prior_limit, upper_prior_limit : (4, 4) Sinopoli's ``S`` and ``V`` themselves.
    mare_iterations : fixed-point iterations the MARE took.
    """

    detect_prob: float
    lower_limit: np.ndarray
    upper_limit: np.ndarray
    lower_final: np.ndarray
    upper_final: np.ndarray
    lower_prior_limit: np.ndarray
    upper_prior_limit: np.ndarray
    mare_iterations: int

    def norms(self) -> dict[str, float]:
        """Spectral norm of each bound's position block, m^2."""
        return {name: float(covariance_norm(getattr(self, name))) for name in (
            "lower_limit", "upper_limit", "lower_final", "upper_final",
            "lower_prior_limit", "upper_prior_limit")}


def expected_covariance_bounds(params: CovarianceStudyParams, detect_prob: float, *,
                               tol: float = 1e-13, max_iter: int = 100_000
                               ) -> ExpectedCovarianceBounds:
    """Sinopoli et al. (2004) bounds for the study's filter (see :class:`ExpectedCovarianceBounds`).

    Raises
    ------
    RuntimeError
        If the MARE iteration does not converge (``detect_prob`` at or below the
        critical arrival rate; it is 0 for the CV model, whose eigenvalues are 1).
    """
    from scipy.linalg import solve_discrete_lyapunov

    lam = float(detect_prob)
    model = ConstantVelocityModel(q=params.accel_noise_q, dt_s=params.horizon_s)
    A, Q = np.asarray(model.F), np.asarray(model.Q)
    R = params.meas_std_m**2 * np.eye(2)
    S = solve_discrete_lyapunov(math.sqrt(1.0 - lam) * A, Q)
    V = Q.copy()
    iterations = 0
    while True:
        iterations += 1
        V_new = A @ _posterior(V, R, lam) @ A.T + Q
        V_new = 0.5 * (V_new + V_new.T)
        done = np.max(np.abs(V_new - V)) <= tol * max(1.0, float(np.max(np.abs(V))))
        V = V_new
        if done:
            break
        if iterations >= max_iter:
            raise RuntimeError(f"MARE did not converge in {max_iter} iterations at "
                               f"detect_prob = {lam}")
    lo = up = params.initial_cov()
    for _ in range(params.horizons):
        lo = (1.0 - lam) * (A @ lo @ A.T + Q)
        up = _posterior(A @ up @ A.T + Q, R, lam)
    return ExpectedCovarianceBounds(
        detect_prob=lam, lower_limit=(1.0 - lam) * S, upper_limit=_posterior(V, R, lam),
        lower_final=0.5 * (lo + lo.T), upper_final=up, lower_prior_limit=S,
        upper_prior_limit=V, mare_iterations=iterations)


def covariance_loss(stats: Mapping[float, Mapping[str, float]],
                    paper: Mapping[float, Mapping[str, float]] = PAPER_COVARIANCE) -> float:
    """Calibration objective: squared misfits in units of the pass tolerances.

    ``sum_p [(df_0.1 / 1.5 pp)^2 + (df_0.27 / 1.5 pp)^2 + (dmean / (10 % mean_paper))^2]``;
    every statistic passes where each term is below one.
    """
    loss = 0.0
    for p, ref in paper.items():
        s = stats[p]
        for key in ("fraction_below_0.1", "fraction_below_0.27"):
            loss += ((s[key] - ref[key]) / FRACTION_TOLERANCE) ** 2
        loss += ((s["mean_m2"] - ref["mean_m2"]) / (MEAN_REL_TOLERANCE * ref["mean_m2"])) ** 2
    return float(loss)


@dataclass(frozen=True, kw_only=True)
class CalibrationGrid:
    """The search of :func:`calibrate_noise`.

    Attributes
    ----------
    q_m2_s3 : grid of the process noise ``q``, m^2/s^3 (log-spaced by default).
    meas_std_m : grid of the measurement std, m.
    runs : Monte Carlo runs per grid point (common random numbers: the same
        uniforms at every point, so the loss surface is not noisy across the grid).
    refine_runs : runs for the Nelder-Mead refinement from the best grid point.
    refine_max_evals : cap on the refinement's loss evaluations (0: no refinement).
    seed : root seed, independent of the study's seed (the study then checks the
        calibration on fresh draws).
    horizons, horizon_s, initial_velocity_std_m_s : as :class:`CovarianceStudyParams`.
    """

    q_m2_s3: tuple[float, ...] = tuple(float(v) for v in np.geomspace(0.002, 0.05, 15))
    meas_std_m: tuple[float, ...] = tuple(float(v) for v in np.linspace(0.05, 0.40, 15))
    runs: int = 20_000
    refine_runs: int = 100_000
    refine_max_evals: int = 120
    seed: int = 1
    horizons: int = 20
    horizon_s: float = 2.0
    initial_velocity_std_m_s: float = 0.3


@dataclass(frozen=True, kw_only=True)
class CalibrationResult:
    """What :func:`calibrate_noise` found.

    Attributes
    ----------
    grid : the search definition.
    grid_loss : (len(q), len(std)) loss at each grid point.
    grid_best : (q m^2/s^3, std m, loss) of the best grid point.
    refined : (q, std, loss) after the refinement (the grid point if none).
    refined_stats : per detection probability, the statistics at ``refined``
        (``refine_runs`` runs).
    """

    grid: CalibrationGrid
    grid_loss: np.ndarray
    grid_best: tuple[float, float, float]
    refined: tuple[float, float, float]
    refined_stats: Mapping[float, Mapping[str, float]]

    def profile(self) -> list[dict[str, float]]:
        """Per grid ``q``: the best grid ``sigma`` and its loss (the ridge of the loss)."""
        j = np.argmin(self.grid_loss, axis=1)
        return [{"q_m2_s3": float(q), "meas_std_m": float(self.grid.meas_std_m[jj]),
                 "loss": float(self.grid_loss[i, jj])}
                for i, (q, jj) in enumerate(zip(self.grid.q_m2_s3, j, strict=True))]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary."""
        g = asdict(self.grid)
        return {"grid": g, "grid_loss": self.grid_loss.tolist(), "profile": self.profile(),
                "grid_best": {"q_m2_s3": self.grid_best[0], "meas_std_m": self.grid_best[1],
                              "loss": self.grid_best[2]},
                "refined": {"q_m2_s3": self.refined[0], "meas_std_m": self.refined[1],
                            "loss": self.refined[2]},
                "refined_stats": {f"{p:g}": dict(s) for p, s in self.refined_stats.items()}}


def _axis_stats(q: float, std: float, uniforms: np.ndarray, grid: CalibrationGrid,
                paper: Mapping[float, Mapping[str, float]]) -> dict[float, dict[str, float]]:
    out = {}
    for p in paper:
        a = axis_position_variance(q, std**2, uniforms < p, horizon_s=grid.horizon_s,
                                   initial_velocity_var=grid.initial_velocity_std_m_s**2)
        out[p] = {"fraction_below_0.1": float(np.mean(a < 0.1)),
                  "fraction_below_0.27": float(np.mean(a < 0.27)),
                  "mean_m2": float(a.mean())}
    return out


def calibrate_noise(grid: CalibrationGrid | None = None, *,
                    paper: Mapping[float, Mapping[str, float]] = PAPER_COVARIANCE,
                    progress: Progress | None = None) -> CalibrationResult:
    """Search ``(q, sigma)`` so that the covariance study reproduces the paper.

    A grid search of :func:`covariance_loss` over ``grid.q_m2_s3 x
    grid.meas_std_m`` (``grid.runs`` runs, common random numbers), then a
    Nelder-Mead refinement over ``(ln q, sigma)`` from the best grid point with
    ``grid.refine_runs`` runs. Uses :func:`axis_position_variance` (exact for
    the isotropic model the study uses). With the default grid it takes about
    20 s; ``python -m jet_mj.experiments.studies calibrate`` prints the result.

    Returns
    -------
    The grid, its losses, the best grid point and the refined point.
    """
    from scipy.optimize import minimize

    grid = grid if grid is not None else CalibrationGrid()
    rng = np.random.default_rng(np.random.SeedSequence(grid.seed))
    u = rng.random((grid.runs, grid.horizons))
    losses = np.zeros((len(grid.q_m2_s3), len(grid.meas_std_m)))
    total = losses.size
    for i, q in enumerate(grid.q_m2_s3):
        for j, s in enumerate(grid.meas_std_m):
            losses[i, j] = covariance_loss(_axis_stats(q, s, u, grid, paper), paper)
        if progress is not None:
            progress((i + 1) * len(grid.meas_std_m), total)
    i, j = np.unravel_index(int(np.argmin(losses)), losses.shape)
    best = (float(grid.q_m2_s3[i]), float(grid.meas_std_m[j]), float(losses[i, j]))
    u_ref = np.random.default_rng(np.random.SeedSequence(grid.seed).spawn(1)[0]).random(
        (grid.refine_runs, grid.horizons))
    refined = best
    if grid.refine_max_evals > 0:
        def f(x: np.ndarray) -> float:
            if x[1] <= 0:
                return math.inf
            return covariance_loss(_axis_stats(math.exp(x[0]), float(x[1]), u_ref, grid,
                                               paper), paper)
        res = minimize(f, np.array([math.log(best[0]), best[1]]), method="Nelder-Mead",
                       options={"xatol": 1e-4, "fatol": 1e-6,
                                "maxfev": grid.refine_max_evals,
                                "initial_simplex": np.array([
                                    [math.log(best[0]), best[1]],
                                    [math.log(best[0]) + 0.2, best[1]],
                                    [math.log(best[0]), best[1] + 0.02]])})
        refined = (float(math.exp(res.x[0])), float(res.x[1]), float(res.fun))
    stats = _axis_stats(refined[0], refined[1], u_ref, grid, paper)
    return CalibrationResult(grid=grid, grid_loss=losses, grid_best=best, refined=refined,
                             refined_stats=stats)


def covariance_study(params: CovarianceStudyParams | None = None, *,
                     progress: Progress | None = None
                     ) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Run study 3 (no files).

    Returns
    -------
    The ``study.json`` dict, and the norm samples (``"p=0.65"`` -> (runs,) m^2)
    for the figure.
    """
    params = params if params is not None else CovarianceStudyParams()
    children = np.random.SeedSequence(params.seed).spawn(len(params.detect_probs))
    results: dict[str, Any] = {}
    samples: dict[str, np.ndarray] = {}
    checks: dict[str, bool] = {}
    for k, (p, child) in enumerate(zip(params.detect_probs, children, strict=True)):
        P = simulate_covariances(params, p, np.random.default_rng(child))
        norms = covariance_norm(P)
        stats = covariance_statistics(norms, params.thresholds_m2)
        # Every run's position block is a I (isotropic model): the norm is linear there,
        # so E[norm] equals the norm of E[position block], which the bounds bound.
        stats["position_block_anisotropy_max_m2"] = float(np.max(np.abs(
            P[:, 0, 0] - P[:, 1, 1]) + np.abs(P[:, 0, 1])))
        b = expected_covariance_bounds(params, p)
        bn = b.norms()
        mean = stats["mean_m2"]
        stats["bounds_m2"] = {
            "sinopoli_lower_limit": bn["lower_limit"], "sinopoli_upper_limit": bn["upper_limit"],
            "lower_at_final_horizon": bn["lower_final"],
            "upper_at_final_horizon": bn["upper_final"],
            "sinopoli_prior_lower_limit_S": bn["lower_prior_limit"],
            "sinopoli_prior_upper_limit_V": bn["upper_prior_limit"],
            "mare_iterations": b.mare_iterations,
            "mc_mean_within_final_bounds": bool(bn["lower_final"] <= mean <= bn["upper_final"]),
            "mc_mean_within_limit_bounds": bool(bn["lower_limit"] <= mean <= bn["upper_limit"]),
            # The Jensen upper bound is nearly tight here: how many MC standard errors away.
            "upper_final_minus_mean_in_se": (bn["upper_final"] - mean) / stats["mean_m2_se"],
            "mean_minus_lower_final_in_se": (mean - bn["lower_final"]) / stats["mean_m2_se"],
        }
        paper = PAPER_COVARIANCE.get(p)
        if paper is not None:
            diffs = {key: stats[key] - paper[key] for key in paper}
            ok = {
                "fraction_below_0.1": abs(diffs["fraction_below_0.1"]) <= FRACTION_TOLERANCE,
                "fraction_below_0.27": abs(diffs["fraction_below_0.27"]) <= FRACTION_TOLERANCE,
                "mean_m2": abs(diffs["mean_m2"]) <= MEAN_REL_TOLERANCE * paper["mean_m2"],
            }
            stats["paper"] = dict(paper)
            stats["minus_paper"] = diffs
            stats["pass"] = ok
            checks.update({f"{p:g}:{key}": v for key, v in ok.items()})
        checks[f"{p:g}:mc_mean_within_final_bounds"] = stats["bounds_m2"][
            "mc_mean_within_final_bounds"]
        results[f"{p:g}"] = stats
        samples[f"1 - alpha = {p:g}"] = norms
        if progress is not None:
            progress(k + 1, len(params.detect_probs))
    out = {
        "params": asdict(params),
        "model": {
            "state": "(px, py, vx, vy), 2-D near-constant-velocity, white-noise acceleration "
                     "q per axis, exact discretisation (jet_mj.motion_model.ConstantVelocityModel)",
            "measurement": "position, H = [I 0], R = meas_std_m^2 I, Joseph-form update",
            "schedule": "t = 0: track from a first detection, P0 = diag(sigma^2, sigma^2, "
                        "s_v^2, s_v^2); then for k = 1..horizons: predict over T (one step; "
                        "the same as T/dt steps of dt), measured with probability p "
                        "(independent Bernoulli per horizon and run)",
            "norm": "spectral norm (largest eigenvalue) of the 2x2 position block of P, m^2, "
                    "read at t = horizons T after the last update chance (a posterior)",
            "bounds": "Sinopoli et al. 2004 (IEEE TAC 49(9)): lower S = (1-p) A S A' + Q, "
                      "upper V = MARE g_p(V), bounds of lim E[P(t+1|t)]; mapped onto "
                      "E[P(t|t)] through P(t+1|t) = A P(t|t) A' + Q; plus the finite-horizon "
                      "recursions from P0. Position blocks are multiples of I, so the "
                      "spectral norm of E[P] equals the MC mean of the norm",
        },
        "calibration": {
            "accel_noise_q_m2_s3": params.accel_noise_q,
            "meas_std_m": params.meas_std_m,
            "committed": {"accel_noise_q_m2_s3": CALIBRATED_ACCEL_NOISE_Q_M2_S3,
                          "meas_std_m": CALIBRATED_MEAS_STD_M},
            "how": "calibrate_noise(): grid over q (15 log-spaced, 0.002-0.05 m^2/s^3) x "
                   "sigma (15, 0.05-0.40 m), 20,000 runs with common random numbers, then "
                   "Nelder-Mead on (ln q, sigma) with 100,000 runs, seed 1 (independent of "
                   "the study seed); objective covariance_loss(). Result q = 0.009246, "
                   "sigma = 0.2649, committed rounded to three digits. The two means pin "
                   "(q, sigma) only along a ridge (q 0.008-0.011 with sigma 0.29-0.23 "
                   "reproduce both within the paper's own Monte Carlo error)",
        },
        "tolerances": {"fraction_abs": FRACTION_TOLERANCE, "mean_rel": MEAN_REL_TOLERANCE},
        "results": results,
        "checks": checks,
        "passed": bool(all(checks.values())),
    }
    return out, samples


# ===========================================================================
# Shared episode helpers (studies 1 and 2)
# ===========================================================================


def _pool_map(fn: Callable[[Any], Any], items: Sequence[Any], workers: int,
              progress: Progress | None) -> list[Any]:
    """``[fn(x) for x in items]``, in a spawn process pool when ``workers > 1``."""
    out: list[Any] = [None] * len(items)
    if workers <= 1 or len(items) <= 1:
        for k, item in enumerate(items):
            out[k] = fn(item)
            if progress is not None:
                progress(k + 1, len(items))
        return out
    # The workers ignore SIGINT and SIGTERM: on either, this process stops them.
    pool = ProcessPoolExecutor(min(workers, len(items)), mp_context=get_context("spawn"),
                               initializer=interrupts.ignore)
    try:
        index = {pool.submit(fn, item): k for k, item in enumerate(items)}
        # Counted as they finish, so one slow run does not hold the progress bar.
        for done, fut in enumerate(as_completed(index), 1):
            out[index[fut]] = fut.result()
            if progress is not None:
                progress(done, len(items))
    except BaseException as exc:
        interrupts.stop_pool(pool)
        interrupts.reraise(exc)  # a pool broken by the same signal is the signal
        raise
    pool.shutdown()
    return out


def _default_workers(n: int) -> int:
    return max(1, min(n, os.cpu_count() or 1))


def _interp_xy(times: np.ndarray, xy: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(t, times, xy[:, 0]), np.interp(t, times, xy[:, 1])], -1)


def point_to_polyline_distance(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """Distance from each of ``points`` (k, 2) to the polyline ``polyline`` (s, 2), m."""
    p = np.asarray(points, dtype=float)
    a, b = np.asarray(polyline, dtype=float)[:-1], np.asarray(polyline, dtype=float)[1:]
    if len(a) == 0:
        return np.hypot(*(p - polyline[0]).T)
    ab = b - a
    L2 = np.maximum(np.sum(ab * ab, axis=1), 1e-18)
    best = np.full(len(p), np.inf)
    for lo in range(0, len(p), 256):
        q = p[lo:lo + 256, None, :]
        t = np.clip(np.sum((q - a) * ab, axis=2) / L2, 0.0, 1.0)
        d = np.hypot(*np.moveaxis(q - (a + t[..., None] * ab), -1, 0))
        best[lo:lo + 256] = d.min(axis=1)
    return best


def oi_path_crossings(robot_xy: np.ndarray, oi_xy: np.ndarray,
                      hysteresis_m: float = 0.05) -> int:
    """How many times the robot crosses the OI's path.

    The robot's side of the path is the sign of its distance to the nearest path
    segment, positive to the left of the OI's direction of travel there. A crossing
    is a change from more than ``hysteresis_m`` on one side to more than
    ``hysteresis_m`` on the other, so riding on the path does not count.

    Parameters
    ----------
    robot_xy : (k, 2) robot positions, m.
    oi_xy : (s, 2) the OI's path, m, in time order.
    hysteresis_m : half-width of the band around the path that is no side, m.
    """
    q = np.asarray(robot_xy, dtype=float)
    a, b = np.asarray(oi_xy, dtype=float)[:-1], np.asarray(oi_xy, dtype=float)[1:]
    ab = b - a
    moving = np.sum(ab * ab, axis=1) > 1e-18
    a, ab = a[moving], ab[moving]
    if len(a) == 0:
        return 0
    L2 = np.sum(ab * ab, axis=1)
    t = np.clip(np.sum((q[:, None] - a) * ab, axis=2) / L2, 0.0, 1.0)
    rel = q[:, None] - (a + t[..., None] * ab)
    k = np.argmin(np.hypot(rel[..., 0], rel[..., 1]), axis=1)
    r, d = rel[np.arange(len(q)), k], ab[k]
    signed = np.sign(d[:, 0] * r[:, 1] - d[:, 1] * r[:, 0]) * np.hypot(r[:, 0], r[:, 1])
    sides = np.sign(signed[np.abs(signed) > hysteresis_m])
    return int(np.count_nonzero(np.diff(sides) != 0))


# ===========================================================================
# Study 1: exploration as a function of control authority
# ===========================================================================


@dataclass(frozen=True, kw_only=True)
class ControlAuthorityParams:
    """Study 1 (Sec. V-A).

    Attributes
    ----------
    scenario : the scenario (``paper-single``).
    excess_authorities_m_s : robot top speed minus OI speed, m/s; the robot's
        ``robots.max_speed_m_s`` is set to the OI speed plus each.
    duration_s : simulated time per run, s. 60 s: the OI (0.2236 m/s from
        (-3, 2)) passes 2.5 m from the prior's peak at t = 43 s, bounces off the
        east wall at t = 44 s and passes 1.3 m from the peak at t = 53 s.
    quick_duration_s : the same with ``quick=True`` (tests).
    accel_noise_q : the tracking model's process noise, m^2/s^3 (``None`` keeps
        the scenario's); the OI itself moves deterministically.
    path_limits : scenario overrides that give JET's path OCP the robot's dynamic
        limits: wheel acceleration 2.8 m/s^2 (the motors' torque limit) and centripetal
        acceleration 4 m/s^2 (below the 6 m/s^2 at which an inner wheel lifts at
        2.5 m/s). Without them the 2.3 m/s run plans turns that lift a wheel, its
        odometry fails and it loses its OI (docs/studies.md); at 0.3 and 0.8 m/s they
        are nearly inactive. ``()`` gives the paper's kinematic OCP.
    seeds : root seeds; every authority runs once per seed (the OI's motion is the
        same, the seed moves sensing and localisation noise). The first seed's runs
        are ``runs`` and the figure. A quantity *grows with authority* if every step
        up passes a one-sided paired t-test at 5 % over the seeds
        (:func:`_paired_steps`): one deterministic run per level turned out to flip
        with any perturbation. Ten seeds: on a five-seed run (seeds 0-4) the per-seed
        steps of distance and mass had standard deviations of about 0.04 for mean
        rises of 0.03 to 0.04 (0.8 to 2.3 m/s), for which a one-sided 5 % test has
        about 80 % power at n = 8 to 10. ``quick=True`` runs the first seed only.
    extra_overrides : further ``KEY=VALUE`` scenario overrides.
    grid_cell_m : cell of the grid on which the prior's mass is integrated, m.
    peak_visit_radius_m : the robot *visits* the peak if it comes this close to
        it. 0.78 m = 1.5 sqrt(0.27 m^2), the sensor radius implied by the paper's
        Sec. V-C ("0.27 m^2 ... 99.7 % within two sensor radii"); the paper
        detector sees a point at that distance with probability 0.43.
    swept_radius_m : radius of the alternative, hard-disc mass-swept measure, m
        (the same 0.78 m).
    plan_every_s : planned paths drawn, and averaged in the every-0.5-s gap, at
        this period, s (the paper shows them every 0.5 s).
    workers : parallel episodes (``None``: one per core, at most one per run).
    """

    scenario: str = "paper-single"
    excess_authorities_m_s: tuple[float, ...] = (0.3, 0.8, 2.3)
    duration_s: float = 60.0
    quick_duration_s: float = 3.0
    accel_noise_q: float | None = CALIBRATED_ACCEL_NOISE_Q_M2_S3
    path_limits: tuple[str, ...] = ("planner.path_accel_limit_m_s2=2.8",
                                    "planner.path_lateral_accel_limit_m_s2=4.0")
    seeds: tuple[int, ...] = tuple(range(10))
    extra_overrides: tuple[str, ...] = ()
    grid_cell_m: float = 0.05
    peak_visit_radius_m: float = 0.78
    swept_radius_m: float = 0.78
    plan_every_s: float = 0.5
    workers: int | None = None

    def __post_init__(self) -> None:
        if not self.excess_authorities_m_s or any(a <= 0 for a in self.excess_authorities_m_s):
            raise ValueError(f"excess_authorities_m_s = {self.excess_authorities_m_s!r}: "
                             "need positive values")
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"seeds = {self.seeds!r}: need distinct seeds")
        for name in ("duration_s", "quick_duration_s", "grid_cell_m", "peak_visit_radius_m",
                     "swept_radius_m", "plan_every_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} = {v!r}: must be positive and finite")


@dataclass(frozen=True, kw_only=True)
class _EpisodeSpec:
    scenario: str
    overrides: tuple[str, ...]
    keep_snapshots_at_s: tuple[float, ...] = ()
    probe_xy: tuple[tuple[float, float], ...] = ()


class _PlanRecorder:
    """Keeps, per planning step, every robot's planned path and the planner's decisions.

    Implements :class:`jet_mj.record.snapshot.Recorder`; snapshots at the
    requested times are kept whole (for the study-2 figure). With ``probe_xy``
    it also keeps, at every step, the untracked belief's density at those points
    (``untracked_scale * untracked.pdf``, m^-2).
    """

    def __init__(self, keep_at_s: Sequence[float] = (), dt_s: float = 0.1,
                 probe_xy: Sequence[Sequence[float]] = ()) -> None:
        self.t_s: list[float] = []
        self.plans: list[list[tuple[np.ndarray, np.ndarray]]] = []
        self.roles: list[tuple[str, ...]] = []
        self.nbv_goals: list[np.ndarray | None] = []
        self.assignment: list[dict[int, int]] = []
        self.tracks: list[list[tuple[int, np.ndarray]]] = []
        self.targets_true: list[np.ndarray] = []
        self.kept: dict[float, Any] = {}
        self._keep = tuple(float(t) for t in keep_at_s)
        self._half = 0.5 * dt_s
        self._probe = np.asarray(probe_xy, dtype=float).reshape(-1, 2)
        self.probe_density: list[np.ndarray] = []

    def log_step(self, snapshot: Any) -> None:
        t = float(snapshot.t_s)
        self.t_s.append(t)
        self.plans.append([(np.array(r.times_s), np.array(r.states[:, :2]))
                           for r in snapshot.references])
        self.roles.append(tuple(snapshot.roles))
        self.nbv_goals.append(None if snapshot.nbv_goals is None
                              else np.array(snapshot.nbv_goals, dtype=float))
        self.assignment.append(dict(snapshot.assignment))
        self.tracks.append([(int(tr.id), np.array(tr.mean[:2])) for tr in snapshot.tracks])
        self.targets_true.append(np.array(snapshot.target_states_true[:, :2]))
        if len(self._probe):
            self.probe_density.append(snapshot.untracked_scale
                                      * snapshot.untracked.pdf(self._probe))
        for tk in self._keep:
            if abs(t - tk) < self._half and tk not in self.kept:
                self.kept[tk] = snapshot

    def on_tick(self, world: Any, t_s: float) -> None:
        return None

    def close(self) -> None:
        return None

    def abort(self) -> None:
        return None


def _run_recorded_episode(spec: _EpisodeSpec) -> dict[str, Any]:
    """One episode with a :class:`_PlanRecorder` (process-pool worker)."""
    from jet_mj.episode import run_episode

    scenario = load_scenario(spec.scenario, list(spec.overrides))
    rec = _PlanRecorder(spec.keep_snapshots_at_s, scenario.planner.dt_s, spec.probe_xy)
    result = run_episode(scenario, recorders=[rec])
    return {"result": result, "recorder": rec}


def ideal_oi_path(start: np.ndarray, velocity: np.ndarray, times_s: np.ndarray,
                  bounds: Sequence[float], radius_m: float) -> np.ndarray:
    """Constant-velocity path reflected specularly at the walls (what the deterministic
    driver commands, without contacts), (k, 2), m."""
    out = np.empty((len(times_s), 2))
    for ax in range(2):
        lo, hi = bounds[2 * ax] + radius_m, bounds[2 * ax + 1] - radius_m
        span = hi - lo
        u = (start[ax] - lo + velocity[ax] * np.asarray(times_s)) % (2 * span)
        out[:, ax] = lo + np.where(u <= span, u, 2 * span - u)
    return out


def _prior_grid(scenario: Any, cell_m: float) -> tuple[np.ndarray, np.ndarray, tuple[
        float, float, float, float]]:
    """The untracked prior the episode starts from, on a grid of cell centres.

    Returns
    -------
    points (ny * nx, 2), density (ny, nx) in m^-2 (row 0 at ymin), extent.
    """
    from jet_mj.belief.team_belief import TeamBelief
    from jet_mj.sensing.detector import DetectionModel

    belief = TeamBelief(scenario, DetectionModel.from_config(scenario.sensor))
    xmin, xmax, ymin, ymax = scenario.arena.bounds
    nx, ny = int(round((xmax - xmin) / cell_m)), int(round((ymax - ymin) / cell_m))
    xs = xmin + (np.arange(nx) + 0.5) * (xmax - xmin) / nx
    ys = ymin + (np.arange(ny) + 0.5) * (ymax - ymin) / ny
    gx, gy = np.meshgrid(xs, ys)
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    dens = belief.untracked.pdf(pts).reshape(ny, nx)
    return pts, dens, (xmin, xmax, ymin, ymax)


def swept_survival(poses: np.ndarray, points: np.ndarray, detector: Any,
                   chunk: int = 4096) -> np.ndarray:
    """``prod_k (1 - D(x_k, a))`` at every point ``a``: the chance a static OI there
    was never detected by the scans from ``poses`` (k, 3) (range gate included)."""
    pts = np.asarray(points, dtype=float)
    out = np.empty(len(pts))
    poses = np.asarray(poses, dtype=float)
    for lo in range(0, len(pts), chunk):
        p = pts[lo:lo + chunk]
        d = detector.prob(poses, p) * detector.in_view(poses, p)  # (k, chunk)
        out[lo:lo + chunk] = np.exp(np.sum(np.log1p(-np.minimum(d, 1.0 - 1e-15)), axis=0))
    return out


def planned_realised_gap(plans: Sequence[tuple[float, np.ndarray, np.ndarray]],
                         times_s: np.ndarray, realised_xy: np.ndarray) -> np.ndarray:
    """Per re-plan, the mean distance between the planned path and the realised one.

    Parameters
    ----------
    plans : (t_plan, knot times (s,), knot positions (s, 2)) per re-plan.
    times_s, realised_xy : the realised path, (K,) and (K, 2).

    Returns
    -------
    (len(plans),) mean over the plan's knots after ``t_plan`` (up to the end of
    the episode) of ``|planned(t) - realised(t)|``, m (NaN if none).
    """
    out = np.full(len(plans), np.nan)
    t_end = float(times_s[-1])
    for k, (t0, kt, kxy) in enumerate(plans):
        sel = (kt > t0 + 1e-9) & (kt <= t_end + 1e-9)
        if sel.any():
            real = _interp_xy(times_s, realised_xy, kt[sel])
            out[k] = float(np.mean(np.hypot(*(kxy[sel] - real).T)))
    return out


def _authority_metrics(res: Any, rec: _PlanRecorder, excess: float, oi_speed: float,
                       prior_pts: np.ndarray, prior: np.ndarray, cell_area: float,
                       peak_xy: np.ndarray, peak_density: np.ndarray,
                       params: ControlAuthorityParams) -> dict[str, Any]:
    from jet_mj.sensing.detector import DetectionModel

    sc = res.scenario
    detector = DetectionModel.from_config(sc.sensor)
    t = res.times_s
    rxy, rth = res.robot_poses[:, 0, :2], res.robot_poses[:, 0, 2]
    oxy = res.target_states[:, 0, :2]
    to_path = point_to_polyline_distance(rxy, oxy)
    same_time = np.hypot(*(rxy - oxy).T)
    # Scans happen at the first K - 1 logged instants (the last row is the final state).
    scan_poses = np.column_stack([rxy[:-1], rth[:-1]])
    survive = swept_survival(scan_poses, prior_pts, detector).reshape(prior.shape)
    swept = float(np.sum(prior * (1.0 - survive)) * cell_area)
    total = float(np.sum(prior) * cell_area)
    near = point_to_polyline_distance(prior_pts, rxy).reshape(prior.shape)
    within = float(np.sum(prior[near <= params.swept_radius_m]) * cell_area)
    peak_swept = float(np.sum(peak_density * (1.0 - survive)) / np.sum(peak_density))
    d_peak = np.hypot(*(rxy - peak_xy).T)
    k_peak = int(np.argmin(d_peak))
    # The belief the planner saw at the peak when the robot came closest: what was left
    # there to draw it in (the recorder logs every planning step, at t_s). The belief is
    # a pdf with unit mass in the free arena, so its mean there is 1 / free area.
    j = int(np.argmin(np.abs(np.asarray(rec.t_s) - t[k_peak]))) if rec.probe_density else None
    xmin, xmax, ymin, ymax = sc.arena.bounds
    free_m2 = (xmax - xmin) * (ymax - ymin) - sum(4.0 * ob.half_size_m[0] * ob.half_size_m[1]
                                                  for ob in sc.obstacles)
    probe = {} if j is None else {
        "peak_belief_density_initial_m2": float(rec.probe_density[0][0]),
        "peak_belief_density_at_closest_m2": float(rec.probe_density[j][0]),
        "mean_belief_density_m2": 1.0 / free_m2}
    plans = [(rec.t_s[k], rec.plans[k][0][0], rec.plans[k][0][1]) for k in range(len(rec.t_s))]
    gaps = planned_realised_gap(plans, t, rxy)
    every = max(1, int(round(params.plan_every_s / sc.planner.dt_s)))
    ref_gap = np.hypot(*(rxy - res.reference_positions[:, 0]).T)[:-1]
    plan_len = [float(np.sum(np.hypot(*np.diff(xy, axis=0).T))) for _, _, xy in plans]
    speed = np.hypot(*np.diff(rxy, axis=0).T) / np.diff(t)
    ideal = ideal_oi_path(np.asarray(sc.targets.states[0][:2], dtype=float),
                          np.asarray(sc.targets.states[0][2:], dtype=float), t,
                          sc.arena.bounds, sc.targets.radius_m)
    roles = [r[0] for r in rec.roles]
    contact = sc.robots.footprint_radius_m + sc.targets.radius_m + 0.01
    touching = same_time <= contact
    m = res.metrics
    return {
        "excess_authority_m_s": excess,
        "robot_max_speed_m_s": sc.robots.max_speed_m_s,
        "oi_speed_m_s": oi_speed,
        "mean_distance_to_oi_path_m": float(to_path.mean()),
        "oi_path_crossings": oi_path_crossings(rxy, oxy),
        "horizons": float(t[-1] / sc.planner.horizon_s),
        "max_distance_to_oi_path_m": float(to_path.max()),
        "mean_distance_to_oi_m": float(same_time.mean()),
        "max_distance_to_oi_m": float(same_time.max()),
        "prior_mass_swept": swept,
        "prior_mass_swept_of_total": swept / total,
        "prior_mass_within_radius": within,
        "peak_mass_swept": peak_swept,
        "min_distance_to_peak_m": float(d_peak[k_peak]),
        "min_distance_to_peak_at_s": float(t[k_peak]),
        "visits_peak": bool(d_peak[k_peak] <= params.peak_visit_radius_m),
        **probe,
        "planned_realised_gap_m": float(np.nanmean(gaps)),
        "planned_realised_gap_every_plan_period_m": float(np.nanmean(gaps[::every])),
        "planned_realised_gap_max_m": float(np.nanmax(gaps)),
        "reference_gap_m": float(ref_gap.mean()),
        "reference_gap_max_m": float(ref_gap.max()),
        "planned_path_length_mean_m": float(np.mean(plan_len)),
        "realised_speed_p50_m_s": float(np.median(speed)),
        "realised_speed_max_m_s": float(speed.max()),
        "oi_path_deviation_from_ideal_max_m": float(np.max(np.hypot(*(oxy - ideal).T))),
        "robot_oi_contact_distance_m": contact,
        "first_contact_s": float(t[np.argmax(touching)]) if touching.any() else None,
        "share_of_time_in_contact": float(np.mean(touching)),
        "share_of_steps_pursuit": float(np.mean([r.startswith("pursuit") for r in roles])),
        "share_of_steps_tracking": float(np.mean([r.startswith("tracking") for r in roles])),
        "episode_metrics": {key: m.get(key) for key in (
            "hybrid_fallbacks", "infeasible_pairs", "horizon_checks", "horizon_detect_rate",
            "track_losses", "tracks_confirmed", "cov_norm_mean_m2", "controller_rmse_m",
            "solver_failures", "mujoco_warnings", "wall_time_s")},
    }


@dataclass(frozen=True)
class _PriorMeasures:
    """The untracked prior on the study's grid, and its peak (see :func:`_prior_grid`)."""

    pts: np.ndarray
    prior: np.ndarray
    extent: tuple[float, float, float, float]
    cell_area: float
    peak_xy: np.ndarray
    peak_density: np.ndarray


def riding_reference(scenario: Any, pm: _PriorMeasures, duration_s: float
                     ) -> dict[str, Any]:
    """What a robot riding exactly on its OI would have seen: the baseline of pure tracking.

    The sensor is carried along the OI's untouched path (:func:`ideal_oi_path`, what
    its deterministic driver commands), facing along it, with a scan every ``dt``
    as the robot's. Its prior mass swept, the peak's mass swept and its closest
    approach to the peak are what tracking alone gives; a robot that explores, and
    *attempts to sense the peak* (the paper's words), beats them.

    Returns
    -------
    dict with ``prior_mass_swept``, ``peak_mass_swept``, ``min_distance_to_peak_m``
    and ``min_distance_to_peak_at_s``.
    """
    from jet_mj.sensing.detector import DetectionModel

    dt = scenario.planner.dt_s
    t = np.arange(int(round(duration_s / dt)) + 1) * dt
    st = scenario.targets.states[0]
    xy = ideal_oi_path(np.asarray(st[:2], float), np.asarray(st[2:], float), t,
                       scenario.arena.bounds, scenario.targets.radius_m)
    step = np.diff(xy, axis=0)
    heading = np.arctan2(step[:, 1], step[:, 0])  # the scans at the first K - 1 instants
    survive = swept_survival(np.column_stack([xy[:-1], heading]), pm.pts,
                             DetectionModel.from_config(scenario.sensor)
                             ).reshape(pm.prior.shape)
    d_peak = np.hypot(*(xy - pm.peak_xy).T)
    k = int(np.argmin(d_peak))
    return {"prior_mass_swept": float(np.sum(pm.prior * (1.0 - survive)) * pm.cell_area),
            "peak_mass_swept": float(np.sum(pm.peak_density * (1.0 - survive))
                                     / np.sum(pm.peak_density)),
            "min_distance_to_peak_m": float(d_peak[k]),
            "min_distance_to_peak_at_s": float(t[k])}


def _beyond_riding(seed_runs: Sequence[dict[str, Any]], levels: Sequence[float],
                   reference: Mapping[str, float]) -> dict[str, Any]:
    """Per authority, the robot against the riding baseline, over seeds.

    For ``prior_mass_swept`` and ``peak_mass_swept`` the robot beats the baseline
    if the per-seed excess over it is positive by a one-sided t-test at 5 %; for
    ``min_distance_to_peak_m`` if the robot comes closer (the same test on the
    baseline minus the robot). With one seed, or no spread, the sign decides.
    """
    out: dict[str, Any] = {}
    for a in levels:
        rows = [r for r in seed_runs if r["excess_authority_m_s"] == a]
        entry: dict[str, Any] = {}
        for key, sign in (("prior_mass_swept", 1.0), ("peak_mass_swept", 1.0),
                          ("min_distance_to_peak_m", -1.0)):
            d = sign * (np.array([r[key] for r in rows], dtype=float) - reference[key])
            se, _, _, beats = _mean_exceeds_zero(d)
            entry[key] = {"robot_mean": float(np.mean([r[key] for r in rows])),
                          "riding": float(reference[key]), "advantage_mean": float(d.mean()),
                          "standard_error": se, "seeds_better": int(np.sum(d > 0)),
                          "beats_riding": beats}
        out[str(a)] = entry
    return out


def _prior_measures(scenario: Any, cell_m: float) -> _PriorMeasures:
    pts, prior, extent = _prior_grid(scenario, cell_m)
    cell_area = ((extent[1] - extent[0]) / prior.shape[1]) * ((extent[3] - extent[2])
                                                              / prior.shape[0])
    k_max = int(np.argmax(prior))
    comps = scenario.prior.components
    if comps:  # the peak's own Gaussian (heaviest component), for the peak-mass measure
        c = max(comps, key=lambda c_: c_.weight)
        mu, S = np.asarray(c.mean_m, float), np.asarray(c.cov_m2, float)
        e = pts - mu
        peak_density = np.exp(-0.5 * np.einsum("pi,ij,pj->p", e, np.linalg.inv(S), e))
    else:
        peak_density = np.where(np.arange(len(pts)) == k_max, 1.0, 0.0)
    return _PriorMeasures(pts=pts, prior=prior, extent=extent, cell_area=cell_area,
                          peak_xy=pts[k_max], peak_density=peak_density.reshape(prior.shape))


@dataclass(frozen=True)
class _AuthorityJob:
    spec: _EpisodeSpec
    excess: float
    oi_speed: float
    params: ControlAuthorityParams
    prior: _PriorMeasures  # the same for every run: built once (about 2 s)


def _run_authority_episode(job: _AuthorityJob) -> dict[str, Any]:
    """One study-1 episode and its metrics (process-pool worker).

    The mass integrals over the 5 cm grid cost about as much as the episode, so
    they run in the worker too, beside the others, and the progress bar counts them.
    The prior's grid comes with the job.
    """
    out = _run_recorded_episode(job.spec)
    pm = job.prior
    out["metrics"] = _authority_metrics(out["result"], out["recorder"], job.excess,
                                        job.oi_speed, pm.pts, pm.prior, pm.cell_area,
                                        pm.peak_xy, pm.peak_density, job.params)
    return out


def control_authority_study(params: ControlAuthorityParams | None = None, *,
                            quick: bool = False, progress: Progress | None = None
                            ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Run study 1 (no files).

    Returns
    -------
    The ``study.json`` dict and, per run, the arrays the figure needs.
    """
    params = params if params is not None else ControlAuthorityParams()
    base = load_scenario(params.scenario, [*params.path_limits, *params.extra_overrides])
    state0 = np.asarray(base.targets.states, dtype=float).reshape(-1, 4)[0]
    oi_speed = float(math.hypot(state0[2], state0[3]))
    duration = params.quick_duration_s if quick else params.duration_s
    common = [f"duration_s={duration}", *params.path_limits, *params.extra_overrides]
    if params.accel_noise_q is not None:
        common.append(f"targets.accel_noise_q={params.accel_noise_q}")
    seeds = params.seeds[:1] if quick else params.seeds
    levels = params.excess_authorities_m_s
    specs = [_EpisodeSpec(scenario=params.scenario, overrides=(
        *common, f"seed={seed}", f"robots.max_speed_m_s={oi_speed + a!r}"))
        for seed in seeds for a in levels]
    workers = params.workers if params.workers is not None else _default_workers(len(specs))
    # The prior every run starts from, on the first run's resolved scenario (as
    # run_episode resolves it); only the seed and the top speed differ between runs.
    from jet_mj.episode import spawn_rngs
    from jet_mj.scenario import resolve

    first = load_scenario(specs[0].scenario, list(specs[0].overrides))
    first = resolve(first, spawn_rngs(first.seed)["scenario"])
    pm = _prior_measures(first, params.grid_cell_m)
    riding = riding_reference(first, pm, duration)
    specs = [replace(spec, probe_xy=(tuple(pm.peak_xy.tolist()),))
             for spec in specs]
    prior, extent, peak_xy = pm.prior, pm.extent, pm.peak_xy
    jobs = [_AuthorityJob(spec=spec, excess=levels[k % len(levels)], oi_speed=oi_speed,
                          params=params, prior=pm) for k, spec in enumerate(specs)]
    every_out = _pool_map(_run_authority_episode, jobs, workers, progress)
    outs = every_out[:len(levels)]  # the first seed: runs and the figure

    runs, arrays = [], []
    for a, out in zip(params.excess_authorities_m_s, outs, strict=True):
        res, rec = out["result"], out["recorder"]
        runs.append(out["metrics"])
        every = max(1, int(round(params.plan_every_s / res.scenario.planner.dt_s)))
        st = res.scenario.targets
        ideal = ideal_oi_path(np.asarray(st.states[0][:2], float), np.asarray(
            st.states[0][2:], float), res.times_s, res.scenario.arena.bounds, st.radius_m)
        arrays.append({"excess": a, "robot_xy": res.robot_poses[:, 0, :2],
                       "oi_xy": res.target_states[:, 0, :2], "oi_ideal_xy": ideal,
                       "planned": [rec.plans[k][0][1] for k in range(0, len(rec.t_s), every)],
                       "prior": prior, "extent": extent})

    seed_runs = list(runs)
    seed_runs += [out["metrics"] for out in every_out[len(levels):]]
    for k, r in enumerate(seed_runs):
        r["seed"] = int(seeds[k // len(levels)])
    by_level = _by_authority(seed_runs, levels)
    steps = {key: _paired_steps(seed_runs, levels, key)
             for key in ("mean_distance_to_oi_path_m", "prior_mass_swept")}
    claims = {
        "mean_distance_grows_with_authority": all(
            st["grows"] for st in steps["mean_distance_to_oi_path_m"]),
        "mass_swept_grows_with_authority": all(st["grows"] for st in steps["prior_mass_swept"]),
        "visits_peak_in_every_run": bool(all(r["visits_peak"] for r in seed_runs)),
    }
    beyond = _beyond_riding(seed_runs, levels, riding)
    result = {
        "params": asdict(params),
        "duration_s": duration,
        "oi_initial_state": state0.tolist(),
        "oi_speed_m_s": oi_speed,
        "prior_peak_xy_m": peak_xy.tolist(),
        "prior_peak_density_m2": float(prior.max()),
        "prior_total_mass_on_grid": float(np.sum(prior) * pm.cell_area),
        "definitions": {
            "excess_authority": "robots.max_speed_m_s minus the OI speed |(vx, vy)|",
            "mean_distance_to_oi_path_m": "time mean of the distance from the robot's true "
                                          "position to the nearest point of the OI's whole "
                                          "realised path (polyline); mean_distance_to_oi_m is "
                                          "the same-time robot-OI distance",
            "prior_mass_swept": "int p0(a) [1 - prod_k (1 - D(x_k, a))] da over the arena: the "
                                "probability that an OI drawn from the untracked prior p0 and "
                                "standing still would have been detected at least once by "
                                "the scans (every dt, true poses, paper detector with its "
                                "range gate) along the realised path; = 1 - the prior mass "
                                "surviving the negative updates computed with the prior only "
                                "and no motion model. Grid of grid_cell_m cells",
            "prior_mass_within_radius": "the prior's mass within swept_radius_m of the "
                                        "realised path (hard-disc alternative)",
            "peak_mass_swept": "the prior_mass_swept integral for the peak's Gaussian alone, "
                               "as a share of it",
            "visits_peak": "min over time of |robot - prior peak| <= peak_visit_radius_m; the "
                           "peak is the prior density's maximum on the grid",
            "peak_belief_density_at_closest_m2": "the untracked belief's density at the "
                                                 "peak (m^-2, a pdf of unit mass) at the "
                                                 "planning step nearest the robot's "
                                                 "closest approach; _initial_ at t = 0, and "
                                                 "mean_belief_density_m2 its mean over the "
                                                 "free arena (1 / area: a pdf of unit mass)",
            "riding_reference": "the same measures for a sensor carried along the OI's "
                                "untouched path, facing along it, scanning every dt: what "
                                "tracking alone sees (riding_reference())",
            "beyond_riding": "per authority, the robot's advantage over riding_reference "
                             "(more mass swept, a closer approach to the peak), mean over "
                             "seeds; beats_riding: one-sided t-test at 5 % over the seeds",
            "planned_realised_gap_m": "for every re-plan (every dt) the mean over its knots "
                                      "after the plan time (to the end of its horizon) of "
                                      "|planned(t) - realised(t)|, averaged over the re-plans; "
                                      "the plans are the references each StepSnapshot carries "
                                      "(a recorder passed to run_episode). The _every_plan_"
                                      "period_ variant uses the plans drawn (every 0.5 s)",
            "oi_path_deviation_from_ideal_max_m": "max over time of |OI - the path it would "
                                                  "have taken untouched| (constant velocity, "
                                                  "specular wall reflections): how far the "
                                                  "robot pushed it",
            "first_contact_s": "first time the robot-OI distance <= footprint + OI radius "
                               "+ 1 cm (robot_oi_contact_distance_m)",
            "reference_gap_m": "mean |reference(t_k) - robot(t_k)| from "
                               "EpisodeResult.reference_positions (the reference at its own "
                               "step: a controller error, the start of each plan)",
        },
        "runs": runs,
        "seeds": [int(x) for x in seeds],
        "seed_runs": [{key: r[key] for key in _SEED_RUN_KEYS} for r in seed_runs],
        "by_authority": by_level,
        "authority_steps": steps,
        "riding_reference": riding,
        "beyond_riding": beyond,
        "claims": claims,
        "passed": bool(all(claims.values())),
    }
    return result, arrays


_SEED_RUN_KEYS = ("seed", "excess_authority_m_s", "mean_distance_to_oi_path_m",
                  "prior_mass_swept", "peak_mass_swept", "min_distance_to_peak_m",
                  "visits_peak", "peak_belief_density_initial_m2",
                  "peak_belief_density_at_closest_m2", "mean_belief_density_m2",
                  "planned_realised_gap_m", "reference_gap_m", "oi_path_crossings")


def _paired_steps(seed_runs: Sequence[dict[str, Any]], levels: Sequence[float],
                  key: str) -> list[dict[str, Any]]:
    """Each step up in authority: does ``key`` grow, seed by seed?

    The same seeds run at every level, so each step is judged on the per-seed
    differences ``d_s = key(b, s) - key(a, s)``: it grows if their mean exceeds
    ``t_{0.95, n-1}`` standard errors (a one-sided paired t-test at 5 %). With one
    seed, or differences all equal, there is no spread, and a step grows if its mean
    difference is positive.
    """
    value = {(r["excess_authority_m_s"], r["seed"]): r[key] for r in seed_runs}
    seeds = sorted({r["seed"] for r in seed_runs})
    out = []
    ordered = sorted(levels)
    for a, b in zip(ordered, ordered[1:], strict=False):
        d = np.array([value[(b, s)] - value[(a, s)] for s in seeds], dtype=float)
        se, t_stat, t_crit, grows = _mean_exceeds_zero(d)
        out.append({"from_m_s": a, "to_m_s": b, "mean_difference": float(d.mean()),
                    "standard_error": se, "t": t_stat, "t_critical_95": t_crit,
                    "seeds_up": int(np.sum(d > 0)), "grows": grows})
    return out


def _mean_exceeds_zero(d: np.ndarray) -> tuple[float | None, float | None, float | None, bool]:
    """One-sided t-test at 5 % that the mean of the per-seed values ``d`` is positive.

    Returns
    -------
    (standard error, t, t_{0.95, n-1}, verdict). With one value, or all equal, there is
    no spread: the errors and t are None (t_crit too for one value) and the sign decides.
    """
    from scipy.stats import t as student_t

    n = len(d)
    se = float(d.std(ddof=1) / math.sqrt(n)) if n > 1 else None
    t_crit = float(student_t.ppf(0.95, n - 1)) if n > 1 else None
    if not se:
        return se, None, t_crit, bool(d.mean() > 0)
    t_stat = float(d.mean() / se)
    return se, t_stat, t_crit, bool(t_stat > t_crit)


def _by_authority(seed_runs: Sequence[dict[str, Any]], levels: Sequence[float]
                  ) -> dict[str, Any]:
    """Per authority: mean, standard error (n - 1) and values over seeds of the claims' keys."""
    out: dict[str, Any] = {}
    for a in levels:
        rows = [r for r in seed_runs if r["excess_authority_m_s"] == a]
        entry: dict[str, Any] = {"runs": len(rows), "visits_peak_share": float(
            np.mean([r["visits_peak"] for r in rows]))}
        for key in ("mean_distance_to_oi_path_m", "prior_mass_swept", "min_distance_to_peak_m"):
            v = np.array([r[key] for r in rows], dtype=float)
            se = float(v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 else None
            entry[key] = {"mean": float(v.mean()), "standard_error": se,
                          "values": [float(x) for x in v]}
        out[str(a)] = entry
    return out


# ===========================================================================
# Study 2: behaviour of the hierarchical approach (five robots, three OIs)
# ===========================================================================


@dataclass(frozen=True, kw_only=True)
class MultiParams:
    """Study 2 (Sec. V-B).

    Attributes
    ----------
    scenario : the scenario (``paper-multi``).
    duration_s : simulated time, s.
    quick_duration_s : with ``quick=True`` (just past the last snapshot).
    snapshot_times_s : the paper's snapshots, s.
    accel_noise_q : OI process noise (truth and filters), m^2/s^3; ``None`` keeps
        the scenario's.
    extra_overrides : further ``KEY=VALUE`` scenario overrides.
    separation_tol_m : slack in the separation check (the NLP's tolerance), m.
    """

    scenario: str = "paper-multi"
    duration_s: float = 40.0
    quick_duration_s: float = 8.2
    snapshot_times_s: tuple[float, ...] = (0.0, 2.0, 8.0)
    accel_noise_q: float | None = CALIBRATED_ACCEL_NOISE_Q_M2_S3
    extra_overrides: tuple[str, ...] = ()
    separation_tol_m: float = 1e-3

    def __post_init__(self) -> None:
        for name in ("duration_s", "quick_duration_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} = {v!r}: must be positive and finite")


def _nearest_oi(track_xy: np.ndarray, true_xy: np.ndarray) -> tuple[int, float]:
    d = np.hypot(*(true_xy - track_xy).T)
    j = int(np.argmin(d))
    return j, float(d[j])


def separation_check(rec: _PlanRecorder, separation_m: float, tol_m: float) -> dict[str, Any]:
    """Whether the NBV goals of unassigned robots stayed ``separation_m`` apart.

    Checked at every planning step whose NBV goals changed (each NBV solve), over
    every pair of robots that the assignment leaves unassigned
    (eq. ExplorationSeparation applies to ``i, j`` not in ``A``).
    """
    solves, violations = [], []
    last = None
    min_sep = math.inf
    for t, goals, assign in zip(rec.t_s, rec.nbv_goals, rec.assignment, strict=True):
        if goals is None or (last is not None and np.array_equal(goals, last)):
            continue
        last = goals
        free = [i for i in range(len(goals)) if i not in assign]
        sep = math.inf
        pair = None
        for a in range(len(free)):
            for b in range(a + 1, len(free)):
                d = float(np.hypot(*(goals[free[a]] - goals[free[b]])))
                if d < sep:
                    sep, pair = d, (free[a], free[b])
        solves.append({"t_s": t, "exploring": free,
                       "min_separation_m": None if pair is None else sep})
        if pair is not None:
            min_sep = min(min_sep, sep)
            if sep < separation_m - tol_m:
                violations.append({"t_s": t, "robots": list(pair), "separation_m": sep})
    return {"separation_m": separation_m, "tolerance_m": tol_m, "nbv_solves": len(solves),
            "solves_with_two_or_more_exploring": sum(
                s["min_separation_m"] is not None for s in solves),
            "min_separation_m": None if math.isinf(min_sep) else min_sep,
            "violations": violations, "held": not violations, "per_solve": solves}


def multi_study(params: MultiParams | None = None, *, quick: bool = False,
                progress: Progress | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """Run study 2 (no files).

    Returns
    -------
    The ``study.json`` dict, and the episode result and recorder for the figures.
    """
    params = params if params is not None else MultiParams()
    duration = params.quick_duration_s if quick else params.duration_s
    overrides = [f"duration_s={duration}", *params.extra_overrides]
    if params.accel_noise_q is not None:
        overrides.append(f"targets.accel_noise_q={params.accel_noise_q}")
    spec = _EpisodeSpec(scenario=params.scenario, overrides=tuple(overrides),
                        keep_snapshots_at_s=params.snapshot_times_s)
    out = _pool_map(_run_recorded_episode, [spec], 1, progress)[0]
    res, rec = out["result"], out["recorder"]
    sc = res.scenario
    m = res.metrics

    step_of = {round(t, 6): k for k, t in enumerate(rec.t_s)}

    def oi_of(track_id: int | None, t_s: float, backwards: bool) -> dict[str, Any] | None:
        """The true OI nearest to the track's mean at the switch, or at the last step the
        track existed before it (``before``: a lost track) / the first one after (``after``)."""
        if track_id is None:
            return None
        k = step_of.get(round(t_s, 6))
        if k is None:
            k = int(np.argmin(np.abs(np.asarray(rec.t_s) - t_s)))
        steps = range(k, -1, -1) if backwards else range(k, len(rec.t_s))
        for kk in steps:
            for tid, xy in rec.tracks[kk]:
                if tid == track_id:
                    j, d = _nearest_oi(xy, rec.targets_true[kk])
                    return {"track_id": int(track_id), "oi": j, "track_to_oi_m": d,
                            "seen_at_s": float(rec.t_s[kk])}
        return {"track_id": int(track_id), "oi": None, "track_to_oi_m": None,
                "seen_at_s": None}

    switches = [{"t_s": float(s.t_s), "robot": int(s.robot),
                 "before": oi_of(s.before, s.t_s, backwards=True),
                 "after": oi_of(s.after, s.t_s, backwards=False)}
                for s in res.role_switches]
    snapshots = {}
    for tk in params.snapshot_times_s:
        snap = rec.kept.get(float(tk))
        if snap is None:
            snapshots[f"{tk:g}"] = None
            continue
        snapshots[f"{tk:g}"] = {
            "t_s": float(snap.t_s), "roles": list(snap.roles),
            "assignment": {str(k): int(v) for k, v in snap.assignment.items()},
            "nbv_goals_m": None if snap.nbv_goals is None else np.asarray(
                snap.nbv_goals).tolist(),
            "robot_xy_m": np.asarray(snap.robot_poses_true)[:, :2].tolist(),
            "oi_xy_m": np.asarray(snap.target_states_true)[:, :2].tolist(),
            "tracks": [{"id": int(tr.id), "mean_xy_m": np.asarray(tr.mean[:2]).tolist()}
                       for tr in snap.tracks],
        }
    sep = separation_check(rec, float(sc.planner.separation_m), params.separation_tol_m)
    result = {
        "params": asdict(params),
        "duration_s": duration,
        "n_robots": sc.robots.count,
        "n_targets": sc.targets.count,
        "seed": int(sc.seed),
        "discovery_time_s": list(m.get("discovery_time_s", [])),
        "all_discovered_time_s": m.get("all_discovered_time_s"),
        "role_switches": switches,
        "n_role_switches": len(switches),
        "separation": sep,
        "snapshots": snapshots,
        "definitions": {
            "discovery_time_s": "per true OI, when a confirmed track was first associated "
                                "with it (EpisodeMetrics); null = never",
            "role_switches": "EpisodeResult.role_switches: a robot's assigned track changed; "
                             "before/after give the track id and the true OI nearest to that "
                             "track's mean at the switch (for a track already lost, at the "
                             "last step it existed: seen_at_s); null = exploring",
            "separation": "at each NBV solve (a step whose NBV goals changed), the smallest "
                          "distance between the goals of two unassigned robots; held = none "
                          "below separation_m - tolerance_m",
        },
        "episode_metrics": {key: m.get(key) for key in (
            "tracks_confirmed", "track_losses", "track_loss_rate_per_min", "horizon_checks",
            "horizon_detect_rate", "role_switches", "hybrid_fallbacks", "infeasible_pairs",
            "solver_failures", "tracking_rmse_m", "cov_norm_mean_m2",
            "planner_ms_p50", "planner_ms_p95", "mujoco_warnings", "wall_time_s")},
        "passed": bool(sep["held"]),
    }
    return result, {"result": res, "recorder": rec}


# ===========================================================================
# Figures
# ===========================================================================


def _figures_control_authority(out_dir: Path, study: dict[str, Any],
                               arrays: list[dict[str, Any]]) -> list[str]:
    from jet_mj.record import figures as F

    panels = [F.SingleRobotPanel(
        title=f"Excess authority: {a['excess']:g} m/s", prior=a["prior"],
        extent=tuple(a["extent"]), robot_xy=a["robot_xy"], oi_xy=a["oi_xy"],
        planned=a["planned"]) for a in arrays]
    fig = F.plot_single_robot(panels)
    peak = study["prior_peak_xy_m"]
    for ax, a in zip(fig.axes[:len(panels)], arrays, strict=True):
        ax.plot(*peak, marker="*", color="C1", ms=10, zorder=7, ls="none")
        # Where the OI would have gone untouched: robots push it (no OI avoidance).
        ax.plot(*a["oi_ideal_xy"].T, color="m", ls=":", lw=1.0, zorder=4)
    fig.axes[0].plot([], [], color="m", ls=":", label="OI, no contact")
    fig.axes[0].legend(fontsize=7, loc="upper left")
    paths = F.save_figure(fig, out_dir / "control_authority")
    fig2 = F.new_figure(10.0, 3.0)
    axes = fig2.subplots(1, 3)
    series = [("mean_distance_to_oi_path_m", "mean distance to OI path (m)"),
              ("prior_mass_swept", "prior mass swept"),
              ("min_distance_to_peak_m", "closest approach to the peak (m)")]
    levels = sorted(study["by_authority"], key=float)
    for ax, (key, label) in zip(axes, series, strict=True):
        # Every seed as a dot, the seeds' mean with one standard error.
        for r in study["seed_runs"]:
            ax.plot(r["excess_authority_m_s"], r[key], ".", color="0.6", zorder=2)
        mean = [study["by_authority"][a][key]["mean"] for a in levels]
        se = [study["by_authority"][a][key]["standard_error"] or 0.0 for a in levels]
        ax.errorbar([float(a) for a in levels], mean, yerr=se, fmt="o-", capsize=3,
                    label=f"mean of {len(study['seeds'])} seeds, 1 s.e.")
        ax.set_xlabel("excess authority (m/s)")
        ax.set_ylabel(label)
    axes[2].axhline(study["params"]["peak_visit_radius_m"], color="C1", ls="--", lw=1.0,
                    label="visit radius")
    riding = study["riding_reference"]
    for ax, key in ((axes[1], "prior_mass_swept"), (axes[2], "min_distance_to_peak_m")):
        ax.axhline(riding[key], color="m", ls=":", lw=1.0, label="riding on the OI")
    # Head room for the legend above the riding line.
    axes[2].set_ylim(0.0, 1.5 * max(riding["min_distance_to_peak_m"], axes[2].get_ylim()[1]))
    axes[0].legend(fontsize=7)
    axes[2].legend(fontsize=7, loc="upper right")
    paths += F.save_figure(fig2, out_dir / "control_authority_metrics")
    return [p.name for p in paths]


def _figures_multi(out_dir: Path, study: dict[str, Any], data: dict[str, Any],
                   snapshot_times: Sequence[float]) -> list[str]:
    from jet_mj.record import figures as F

    res, rec = data["result"], data["recorder"]
    start = res.robot_poses[0, :, :2]
    snaps = [F.multi_robot_snapshot_from_step(rec.kept[float(t)], res.scenario,
                                              robot_start_xy=start)
             for t in snapshot_times if float(t) in rec.kept]
    paths = []
    if snaps:
        paths += F.save_figure(F.plot_multi_robot(snaps), out_dir / "multi_snapshots")
    # Timeline: each robot's role over time, discoveries and switches.
    fig = F.new_figure(8.0, 3.6)
    ax = fig.add_subplot()
    t = np.asarray(rec.t_s)
    n = len(rec.roles[0]) if rec.roles else 0
    colours = {"exploring": "#2878e6", "tracking": "#28b45a", "pursuit": "#e63c32"}
    for i in range(n):
        kinds = [r[i].split(" ", 1)[0] for r in rec.roles]
        for kind, col in colours.items():
            sel = np.array([k == kind for k in kinds])
            ax.scatter(t[sel], np.full(sel.sum(), i), s=4, color=col, marker="s",
                       label=kind if i == 0 else None)
    for j, td in enumerate(study["discovery_time_s"]):
        if td is not None:
            ax.axvline(td, color="0.3", ls="--", lw=0.8)
            ax.text(td, n - 0.4, f"OI {j}", fontsize=7, rotation=90, va="bottom")
    for s in study["role_switches"]:
        ax.plot(s["t_s"], s["robot"], "kx", ms=6)
    ax.set_yticks(range(n))
    ax.set_xlabel("time (s)")
    ax.set_ylabel("robot")
    ax.set_title("roles (x: role switch; dashed: discovery)")
    ax.legend(fontsize=7, loc="lower right")
    paths += F.save_figure(fig, out_dir / "multi_timeline")
    return [p.name for p in paths]


def _figures_covariance(out_dir: Path, samples: dict[str, np.ndarray]) -> list[str]:
    from jet_mj.record import figures as F

    fig = F.plot_covariance_distribution(samples)
    return [p.name for p in F.save_figure(fig, out_dir / "covariance")]


# ===========================================================================
# Entry point
# ===========================================================================


def _to_json(obj: Any) -> Any:
    """numpy scalars and arrays, tuples and NaN made JSON-safe (NaN/inf -> None)."""
    if isinstance(obj, dict):
        return {str(k): _to_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_to_json(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _to_json(obj.tolist())
    if isinstance(obj, np.bool_ | bool):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating | float):
        v = float(obj)
        return v if math.isfinite(v) else None
    return obj


@dataclass(frozen=True, kw_only=True)
class StudyParams:
    """Parameters of all three studies (defaults: the ones documented in docs/studies.md)."""

    control_authority: ControlAuthorityParams = field(default_factory=ControlAuthorityParams)
    multi: MultiParams = field(default_factory=MultiParams)
    covariance: CovarianceStudyParams = field(default_factory=CovarianceStudyParams)
    quick_covariance_runs: int = 2_000


def run_study(name: str, out_dir: Path, *, quick: bool = False,
              progress: Progress | None = None, params: StudyParams | None = None,
              command: str | None = None) -> dict[str, Any]:
    """Run study ``name``, write ``out_dir/study.json`` and its figures, return the dict.

    Parameters
    ----------
    name : one of :data:`STUDIES`.
    out_dir : output folder (created).
    quick : short episodes / fewer Monte Carlo runs (tests); recorded in the JSON.
        Without it the covariance study also reruns :func:`calibrate_noise` and
        records its result under ``calibration.search`` (about 15 s).
    progress : ``progress(done, total)`` as episodes or Monte Carlo batches finish.
    params : study parameters (defaults: :class:`StudyParams`).
    command : the command line, for the ``provenance`` section
        (:mod:`jet_mj.experiments.provenance`).

    Raises
    ------
    ScenarioError
        For an unknown ``name`` (the message names it and lists :data:`STUDIES`).

    Notes
    -----
    ``study.json`` is written (atomically) before the figures are drawn, so a
    figure failure leaves the numbers behind; it is rewritten with the figure
    list once they are saved.
    """
    if name not in STUDIES:
        raise ScenarioError(f"study = {name!r}: must be one of {', '.join(STUDIES)}")
    from jet_mj.experiments.provenance import provenance

    origin = provenance(command)
    params = params if params is not None else StudyParams()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if name == "covariance":
        cp = params.covariance
        if quick:
            cp = CovarianceStudyParams(**{**asdict(cp), "runs": params.quick_covariance_runs})
        body, samples = covariance_study(cp, progress=progress)
        if not quick:
            # The noise search behind the committed constants (its own seed: no study
            # number depends on it), recorded beside them; the loss grid is left out.
            search = calibrate_noise().to_dict()
            search.pop("grid_loss")
            body["calibration"]["search"] = search

        def draw() -> list[str]:
            return _figures_covariance(out, samples)
    elif name == "control-authority":
        body, arrays = control_authority_study(params.control_authority, quick=quick,
                                               progress=progress)

        def draw() -> list[str]:
            return _figures_control_authority(out, body, arrays)
    else:
        body, data = multi_study(params.multi, quick=quick, progress=progress)

        def draw() -> list[str]:
            return _figures_multi(out, body, data, params.multi.snapshot_times_s)
    doc = _to_json({"study": name, "schema_version": STUDY_SCHEMA_VERSION, "quick": quick,
                    **body, "figures": [], "provenance": origin})
    interrupts.pending()  # results a signal disturbed are not written
    write_json_atomic(out / "study.json", doc)
    doc["figures"] = sorted(draw())
    write_json_atomic(out / "study.json", doc)
    return doc


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m jet_mj.experiments.studies calibrate``: rerun the noise search and print it."""
    import argparse
    import json
    import sys

    ap = argparse.ArgumentParser(prog="python -m jet_mj.experiments.studies")
    ap.add_argument("command", choices=["calibrate"])
    args = ap.parse_args(argv)
    if args.command == "calibrate":
        res = calibrate_noise(progress=lambda d, t: print(f"\r{d}/{t}", end="",
                                                          file=sys.stderr))
        print(file=sys.stderr)
        summary = res.to_dict()
        summary.pop("grid_loss")
        print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
