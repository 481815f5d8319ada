r"""Low-level path planner: the direct-transcription OCP of eqs. CostLL / Objective_LowLevel.

Each robot, every ``dt``, re-plans from its pose estimate to its Next-Best-View
point ``x*(T)`` (eq. Terminal_State_Constr), maximising the line integral of
the probability of detecting an untracked OI (eq. CostLL).

Problem
-------
With the robot pose ``x = (p, theta)``, ``p = (x, y)``, and the unicycle
``p' = v (cos theta, sin theta)``, ``theta' = omega``,

    max_{v, omega}  J_LL - rho_omega int omega^2 dt - rho_a int v'^2 dt - rho_alpha int omega'^2 dt
    J_LL = int_{t0}^{t0+T} P_D(x(t)) dt                         (eq. CostLL, seconds)
    s.t.  p(t0 + T) = x*(T)           (eq. Terminal_State_Constr; position only, heading free)
          x(t0) = the start pose
          |v +- omega L / 2| / r <= w_max      (both WHEEL rates, not v and omega apart)
          v >= 0                       (unless ``allow_reverse``: Kanayama needs v_r >= 0)
          p(t) inside the arena box (optional, interior knots);
          wheel and centripetal acceleration bounds (optional, "Acceleration limit").

The regulariser keeps the problem well posed where ``P_D`` is flat (the
paper's near-zero-gradient case, Sec. VI); its weights are small next to
``J_LL``.

Detection probability (eqs. GM_Sensor, intProbDetect, GM_Unknown): detector
mixand ``l`` is ``zeta_l exp(-1/2 d' (R S_Ol R')^-1 d)``, ``d = a - (p + R c_l)``
(``c_l``, ``S_Ol`` in the robot frame, ``R = R(theta)``, as in
:class:`jet_mj.sensing.DetectionModel`), the untracked belief is
``s sum_k w_k N(a; mu_k, S_k)`` (``s`` = ``mixture_scale``) and the robot
position ``N(p, S_x)``. Integrating the detector against both Gaussians,

    P_D(x) = s sum_k w_k sum_l zeta_l sqrt(|S_Ol| / |S_kl|) exp(-1/2 e_kl' S_kl^-1 e_kl),
    S_kl = R S_Ol R' + S_k + S_x,     e_kl = mu_k - p - R c_l,

which is ``s`` times :meth:`DetectionModel.expected_prob_mixture`. For an
isotropic ``S_Ol`` the matrix ``S_kl`` does not depend on theta, and each term
is ``exp(-Q/2)`` with ``Q`` a quadratic in the mixand centre ``m = p + R c_l``,
whose six coefficients (including ``-2 ln`` of the term's weight) are computed
in NumPy and passed as parameters. A rotating anisotropic ``S_Ol`` (the
forward camera) is handled in closed form too (:meth:`PathOptimizer._aniso_terms`).

Transcription
-------------
``N`` intervals of length ``h = T / N`` (``T`` = ``time_to_go_s``; ``h`` is a
parameter, so the NLP keeps its size while the horizon shrinks), states at the
``N + 1`` knots, controls piecewise constant and parameterised by the wheel
rates ``(w_L, w_R)``, so the wheel limits are simple bounds
(``v = r (w_R + w_L)/2``, ``omega = r (w_R - w_L)/L``). Between knots the
unicycle is integrated exactly, along an arc:

    p_{k+1} = p_k + v h sinc(z) (cos(theta_k + z), sin(theta_k + z)),  z = omega h / 2,
    theta_{k+1} = theta_k + omega h,

so the reference is the robot's kinematics, not a discretisation of them
(``sinc`` switches to its Taylor polynomial below ``|z| = 0.1``).

``J_LL`` uses Simpson's rule on each interval with the exact arc midpoint
(the integrand is smooth inside an interval; the controls jump only at knots):

    J_LL ~= sum_k h/6 (P_D(x_k) + 4 P_D(x_{k+1/2}) + P_D(x_{k+1})),

with error ``-(h^5 / 2880) d^4 P_D/dt^4`` per interval. If ``u`` bounds the
speed of every mixand centre (``v + |omega| |c_l|``; the robot speed for the
ring sensor) and ``sigma`` the smallest standard deviation of any ``S_kl``,
a Gaussian term's fourth time derivative is about ``3 (u / sigma)^4`` times its
height at most, so

    |error| <~ T h^4 / 960 (u / sigma)^4 sum_kl (s w_k zeta_l sqrt(|S_Ol| / |S_kl|)),

1.6e-6 s times that sum for T = 2 s, h = 0.1 s, u = 1 m/s, sigma = 0.6 m
(the paper preset); tests/test_path.py checks the returned ``objective``
against a 1000-point integral of ``DetectionModel.expected_prob_mixture``.
Regulariser: ``int omega^2 dt = h sum_k omega_k^2`` exactly, and
``int v'^2 dt ~= sum_k (v_k - v_{k-1})^2 / h`` (a jump spread over one
interval), the same for omega.

The terminal constraint carries an exact L1 penalty,
``p_N - x* = s+ - s-``, ``s+-`` >= 0 at cost ``terminal_penalty (s+ + s-)``:
when the goal is reachable and the penalty exceeds the constraint's
multiplier the slacks are zero (to IPOPT's tolerance, far below
``terminal_tolerance_m``); when tracking error has made the goal just out of
reach, the solve still returns the closest wheel-feasible path (status
``"relaxed"`` within ``relaxed_tolerance_m``, ``"retargeted"`` beyond) instead
of failing. Retargeting here, and not by moving the goal in the caller, keeps
the goal fixed through the horizon, so the next call still continues this one
(projecting the goal onto the reachable disc every step would change it, and a
changed goal starts cold).

Keep-out
--------
The paper's robots and OIs are points; here they are bodies, and a path that
runs through its OI pushes it, which breaks the tracking filter's motion
model. Up to ``keepout_bodies`` moving discs (the nearest tracked OIs'
predicted means, radius robot + OI + margin) are kept out of at every knot,

    |p_k - (a_j + t_k v_j)|^2 >= r_j^2,      k = 1..N,

stage by stage, so the warm start's multiplier shift is unchanged. A goal
inside a disc is then out of reach, and the terminal L1 penalty gives the
closest point outside it ("retargeted").

Acceleration limit
------------------
The unicycle above changes speed and turns as fast as its wheel rates allow.
The MuJoCo robot cannot: its motors are torque-limited (about 2.8 m/s^2,
models/diff_drive/README.md; 0.9 s from rest to 2.5 m/s), and a fast tight
turn lifts a wheel. Both are negligible at ``paper-multi``'s 1 m/s and decisive
at 2.5 m/s (study 1 at 2.3 m/s of excess authority: without limits, a mean
reference gap of 0.6 m and the OI lost; docs/studies.md). With
``wheel_accel_max_rad_s2 = a`` set, each stage adds two linear rows

    -a <= (w_k - w_{k-1}) / h <= a    (both wheels),    w_{-1} = the measured rates,

stage by stage like the keep-out rows, so the warm start's multiplier shift
is unchanged. Without measured rates the first stage is free. A robot at
speed may be unable to brake in time for a wall margin or a keep-out disc;
if the problem is infeasible without the keep-out too, it is solved once more
with every limit row zeroed by a parameter (``PathStats.limits_dropped``).
The terminal constraint fixes where a horizon ends, not how fast: a plan could
reach a goal near a wall at full speed, and the next horizon, held to ``a``,
could not stop before it (study 1 at 2.3 m/s, seed 7: 2.2 m/s into the east
wall at a horizon's end, a 0.5 m localisation error after it). So with
arena bounds the last stage's wheel rates are bounded by
``sqrt(2 a d / r)``, ``d`` the goal's distance to the edge of the margin box:
each wheel, and so the robot, can then stop within ``d``. The bound is on
only where a stop from the top wheel rate ``w_max`` does not fit in the
margin, ``(w_max r)^2 / (2 a r) > arena_margin_m``: 0.92 m at study 1's
2.27 m/s, against 0.15 m at 0.9 m/s. At 1 m/s it would bind at every NBV
point on the NBV's own 0.3 m arena margin and make the robot arrive there at
rest; on 20-seed ``paper-multi`` sweeps with the limits on, a bound at every
speed costs 0.04 to 0.05 of horizon detection rate on both root seeds.
Turns are the second limit. The wheel-rate bounds ``|v| + |omega| L / 2 <=
v_max`` allow a centripetal acceleration ``|v omega|`` of up to ``v_max^2 /
(2 L)`` (at ``v = v_max / 2``): 1.7 m/s^2 at 1 m/s, but 10.4 m/s^2 at
2.5 m/s. In MuJoCo the inner wheel lifts on steady circles from about 6 m/s^2
at 2.5 m/s (8 m/s^2 at 1 to 2 m/s; ``jet-mj validate-physics``, section
``wheel_lift``), and odometry then integrates a wheel
that is not on the floor (study 1 at 2.3 m/s: a 0.5 m localisation error
within a second, then the OI lost). With
``lateral_accel_max_m_s2 = a_lat`` each stage also keeps

    -a_lat <= v_k omega_k <= a_lat.

Off by default: at ``paper-multi``'s 1 m/s the plans are flown with a
reference gap of about 2 cm without them, and the published sweeps use the
kinematic problem (docs/design.md, "Dynamic limits for the path OCP").

Multi-start
-----------
``J_LL`` is not concave, and where the belief is nearly flat along the straight
line to the goal its gradient there is nearly zero (the paper's Sec. VI): a
solve started from the straight path stays on it, and the robot never leaves
its OI's path to explore. Cold solves therefore also start from a path through
the densest belief component the robot can pass on its way
(:meth:`PathOptimizer._via_point`) and keep the solution with the lower NLP
objective. Warm starts continue the chosen one.

Derivatives
-----------
Automatic differentiation of the sum over (point, component) terms applies
the chain rule through the arcs once per term. Here the integrand's gradient
``G_i`` and Hessian ``H_i`` with respect to the pose ``z_i`` of each
quadrature point are formed in closed form, vectorised over points x
components (CasADi MX matrix operations), and the chain rule is applied once
per point (SX): with Simpson weights ``q_i`` and ``J_i = dz_i/dw``,

    grad J_LL = sum_i q_i J_i' G_i,
    hess J_LL = sum_i q_i (J_i' H_i J_i + sum_j G_ij d2 z_ij / dw2),

passed to IPOPT as ``grad_f`` and ``hess_lag``. On the benchmark below that
took one Hessian evaluation from 1.2 ms (AD of the expanded sum, SX) to
0.07 ms. ``grad_f``, ``jac_g`` and ``hess_lag`` are then compiled to C
(:mod:`jet_mj.codegen`; the same operations in the same order, so the
solutions are bit-identical, ``PathOptimizer.codegen`` says whether it
happened): a warm solve of a recorded episode's problems goes from 4.10 to
3.13 ms. ``f`` and ``g`` are compiled too, which needs ``no_nlp_grad``
(nlpsol would otherwise differentiate them at set-up), and the solvers skip
``lam_p``, the parameters' multipliers, which nothing reads: CasADi
computed them after every solve from the Lagrangian's gradient in all
6 n_s K + ... parameters. On 380 replayed warm solves that is 5 % of a
solve (2.90 -> 2.75 ms median), with identical outputs.

Pruning
-------
A component can contribute only where the robot can be: every point ``q`` of
a feasible path has ``|q - x0| + |q - x*| <= v_max T`` (an ellipse with foci at
the start and the goal), so ``|q - mu_k| >= d_k = (|mu_k - x0| + |mu_k - x*|
- v_max T) / 2``. Hence term ``(k, l)`` is at most ``b_kl = s w_k zeta_l
sqrt(|S_Ol|/|S_kl|) exp(-(d_k - |c_l|)_+^2 / (2 lambda_max(S_kl)))`` anywhere
on any feasible path (the square root is bounded by 1 where ``S_kl``
rotates). The ``max_components`` components with the largest ``sum_l b_kl``
are kept, and ``T sum b_kl`` over the dropped ones bounds the ``J_LL`` they
would add (:attr:`PathSolution.pruned_bound_s`). Unused slots get zero
weight, so they contribute exactly nothing.

Warm starts and failures
------------------------
A call *continues* the previous usable solve when the goal and the terminal
time ``t0 + T`` are the same and ``t0`` has advanced inside the old horizon.
The previous primal solution (states resampled along the old arcs, each new
interval taking the old control at its midpoint) and its multipliers are then
shifted onto the new knots and IPOPT starts from them
(``warm_start_init_point``), or, with ``solver = "rti"``, real-time
iterations start from them (:mod:`jet_mj.planning.rti`; a call whose keep-out
discs changed goes to IPOPT, since its active set is new). Otherwise the
initial guess is the turn-then-drive path below.

A failed solve never raises. In order it returns the rest of the previous
usable trajectory (continuations only: its goal is still the goal), else a
turn-then-drive path (turn on the spot, at half the top turn rate when time
allows, then drive straight at the constant speed that arrives at
``t0 + T``; if the goal is out of reach, at top speed, stopping short). Both
are wheel-feasible. :attr:`PathOptimizer.stats` counts every outcome.

Solver notes
------------
On a same-size NLP with trivial functions IPOPT (MUMPS) takes roughly 1 to
1.5 ms per call plus 0.3 ms per iteration, so iterations and calls matter
more than the integrand here. Measured on a receding-horizon benchmark (64-component belief
in the 12 m x 12 m arena, T = 2 s shrinking to 0.2 s in 0.1 s steps, N = 20,
K = 24, ring sensor, 3 mm / 9 mrad of pose noise per step; CPU time on a
2-core machine shared with other jobs, lightly / heavily loaded): cold starts
median 9.6 / 12.4 ms, p95 16 / 18 ms, 12 iterations (p95 17-22); warm
starts median 4.9 / 6.3 ms, p95 7.1 / 9.8 ms, 5 iterations (3 without
noise); all calls p95 9.2 / 11.9 ms. The forward camera (three rotating
anisotropic mixands) takes about 2.5 times longer. Fatrop (CasADi's
structure detection, ``x(t0)`` as a stage-0 equality) was measured on the
same problems: median 38 iterations and 25 ms cold against IPOPT's 13 and
10 ms, and it accepts no custom derivative functions, so it is not offered.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from typing import Literal

import casadi as ca
import numpy as np

from controllers import DiffDriveLimits, Reference, wrap_angle
from jet_mj import interrupts
from jet_mj.codegen import compile_functions, settings
from jet_mj.gaussians import GaussianMixture, det, inv
from jet_mj.planning.build_cache import BuildCache, array_key
from jet_mj.planning.rti import BufferCall, RealTimeIteration, RtiStep
from jet_mj.sensing.detector import DetectionModel

__all__ = ["PathOptimizer", "PathParams", "PathSolution", "PathStats"]

_SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


@dataclass(frozen=True, kw_only=True)
class PathParams:
    """Parameters of the low-level path OCP.

    Attributes
    ----------
    n_knots : number of intervals ``N`` (states at ``N + 1`` knots ``t0 + j T / N``).
    max_components : belief components kept per robot after pruning (``K``).
    omega_weight : ``rho_omega`` on ``int omega^2 dt``, s^2 / rad^2 (``J_LL`` is in s).
    accel_weight : ``rho_a`` on ``int v'^2 dt``, s^4 / m^2.
    angular_accel_weight : ``rho_alpha`` on ``int omega'^2 dt``, s^4 / rad^2.
    solver : ``"rti"`` (the default): a continuation call takes ``rti_iterations`` real-time
        iterations from the shifted previous solution (:mod:`jet_mj.planning.rti`), and
        IPOPT solves cold starts, calls whose keep-out discs changed, and steps whose KKT
        residual stays above the thresholds below; ``"ipopt"``: IPOPT on every call
        (Fatrop was measured and is slower here, see the module notes).
    max_iter : iteration limit of the NLP solver.
    tolerance : NLP convergence tolerance (IPOPT ``tol``; ``acceptable_tol`` is 100 times it).
    constraint_tolerance_m : allowed violation of the dynamics, metres / radians; a solution
        worse than this is treated as a failure.
    terminal_penalty : L1 penalty on missing the goal, s/m (exact when it exceeds the
        terminal multiplier; 100 s/m is far above ``J_LL``'s sensitivities, about 1 s/m).
    terminal_tolerance_m : a solve that ends within this of the goal is ``"solved"``.
    relaxed_tolerance_m : a solve that ends farther than ``terminal_tolerance_m`` but within
        this is ``"relaxed"``, farther ``"retargeted"`` (both usable, not a success).
    wheel_speed_fraction : plan with wheel rates up to this fraction of the limit (< 1 leaves
        the tracker authority for corrections; 1 plans at the limit).
    allow_reverse : allow ``v < 0``. Off by default: the Kanayama tracker is stable only for
        forward references.
    arena_margin_m : clearance from the arena bounds kept by interior knots, metres.
    warm_start : shift the previous solution on continuation calls.
    multistart : cold solves also start from a path through the densest belief component
        the robot can visit on its way (module notes, "Multi-start"), and keep the better.
    via_min_offset_m : ... when that component lies at least this far from the straight
        line to the goal (closer, the straight guess already covers it), m.
    keepout_bodies : number of moving keep-out discs (``solve(keepout=...)``) the knots
        respect, nearest first; 0 removes the constraints.
    wheel_accel_max_rad_s2 : if set, every wheel's rate changes by at most this much per
        second between stages, and the first stage starts from the measured rates
        (``solve(start_wheel_rates_rad_s=...)``), rad/s^2 (module notes, "Acceleration
        limit"). ``None`` (the default) is the paper's kinematic unicycle.
    rti_iterations : at most this many full SQP steps per real-time iteration; it stops
        once the KKT thresholds below hold.
    rti_primal_tolerance_m : a real-time iteration is kept when its worst constraint
        violation is at most this, metres (radians for headings) ...
    rti_dual_tolerance : ... and its stationarity residual ``|grad f + J' lambda|_inf`` at
        most this (``f`` in seconds; the gradient is per rad/s of wheel rate or per metre);
        otherwise IPOPT solves the step (``PathStats.rti_fallbacks``).
    rti_hessian_margin : smallest eigenvalue of the condensed QP's Hessian (its negative
        and small eigenvalues are clipped to this).
    lateral_accel_max_m_s2 : if set, every stage keeps ``|v omega|``, the centripetal
        acceleration, at most this, m/s^2 (module notes, "Acceleration limit"); ``None``
        (the default) leaves turns limited by the wheel rates only.
    """

    n_knots: int = 20
    max_components: int = 24
    omega_weight: float = 1e-4
    accel_weight: float = 1e-4
    angular_accel_weight: float = 1e-5
    solver: Literal["rti", "ipopt"] = "rti"
    max_iter: int = 100
    tolerance: float = 1e-6
    constraint_tolerance_m: float = 1e-7
    terminal_penalty: float = 100.0
    terminal_tolerance_m: float = 1e-6
    relaxed_tolerance_m: float = 0.05
    wheel_speed_fraction: float = 1.0
    allow_reverse: bool = False
    arena_margin_m: float = 0.3
    warm_start: bool = True
    multistart: bool = True
    via_min_offset_m: float = 0.3
    keepout_bodies: int = 2
    wheel_accel_max_rad_s2: float | None = None
    lateral_accel_max_m_s2: float | None = None
    rti_iterations: int = 4
    rti_primal_tolerance_m: float = 1e-3
    rti_dual_tolerance: float = 1e-2
    rti_hessian_margin: float = 1e-5

    def __post_init__(self) -> None:
        for name in ("wheel_accel_max_rad_s2", "lateral_accel_max_m_s2"):
            a = getattr(self, name)
            if a is not None and not (isinstance(a, int | float) and not isinstance(a, bool)
                                      and math.isfinite(a) and a > 0):
                raise ValueError(f"PathParams.{name} = {a!r}: must be None or a positive "
                                 "number")
        for name in ("n_knots", "max_components", "max_iter", "rti_iterations"):
            value = getattr(self, name)
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= 1):
                raise ValueError(f"PathParams.{name} = {value!r}: must be a positive integer")
        if not (isinstance(self.keepout_bodies, int) and not isinstance(self.keepout_bodies, bool)
                and self.keepout_bodies >= 0):
            raise ValueError(f"PathParams.keepout_bodies = {self.keepout_bodies!r}: must be an "
                             "integer >= 0")
        if self.n_knots < 2:
            raise ValueError(f"PathParams.n_knots = {self.n_knots!r}: must be at least 2")
        for name in ("omega_weight", "accel_weight", "angular_accel_weight", "arena_margin_m",
                     "via_min_offset_m"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"PathParams.{name} = {value!r}: must be a finite number >= 0")
        for name in ("tolerance", "constraint_tolerance_m", "terminal_penalty",
                     "terminal_tolerance_m", "relaxed_tolerance_m", "rti_primal_tolerance_m",
                     "rti_dual_tolerance", "rti_hessian_margin"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"PathParams.{name} = {value!r}: must be positive")
        if not (isinstance(self.wheel_speed_fraction, int | float)
                and 0 < self.wheel_speed_fraction <= 1):
            raise ValueError(f"PathParams.wheel_speed_fraction = {self.wheel_speed_fraction!r}: "
                             "must be in (0, 1]")
        if self.solver not in ("rti", "ipopt"):
            raise ValueError(f"PathParams.solver = {self.solver!r}: must be 'rti' or 'ipopt'")


@dataclass(frozen=True, kw_only=True, eq=False)
class PathSolution:
    """Result of one :meth:`PathOptimizer.solve` call.

    Attributes
    ----------
    reference : the trajectory for the tracker, from ``t0_s`` to ``t0_s + time_to_go_s``,
        sampled every ``dt_out_s`` and at the end (columns x, y, theta, v, omega).
    status : ``"solved"``; ``"relaxed"`` (the NLP converged but the goal was just out of
        reach: the closest path, ending within ``relaxed_tolerance_m``); ``"retargeted"``
        (the goal is out of reach: the NLP's path ends at the closest point it can reach);
        or, when the NLP did not deliver, ``"fallback_previous"`` / ``"fallback_straight"``.
    success : ``status == "solved"``: converged, every constraint met.
    objective : ``J_LL`` of ``reference`` (Simpson on the knots for solves; a fine
        trapezoid for fallbacks), seconds; the pruned components are not counted.
    iterations : NLP iterations, or the SQP steps of a kept real-time iteration (0 when
        no solver ran).
    solve_ms : wall time of the whole call, milliseconds (not part of determinism).
    solver_status : ``"rti"`` for a kept real-time iteration, else IPOPT's return status,
        or why no solver ran (``"forced"``, ``"exception: ..."``).
    warm_started : the NLP started from the shifted previous solution.
    n_components : belief components passed to the NLP (after pruning).
    pruned_bound_s : upper bound on the ``J_LL`` of the dropped components, seconds.
    knot_states : (N + 1, 3) knot poses (theta unwrapped) of the plan behind ``reference``;
        for ``"fallback_previous"`` those of the previous plan, on its own knot times.
    knot_controls : (N, 2) piecewise-constant ``(v m/s, omega rad/s)`` per interval.
    rti_residual : ``(primal, dual)`` KKT residual after the call's real-time iterations,
        kept or not (``solver_status == "rti"`` when kept); ``None`` when none ran.
    """

    reference: Reference
    status: str
    success: bool
    objective: float
    iterations: int
    solve_ms: float
    solver_status: str
    warm_started: bool
    n_components: int
    pruned_bound_s: float
    knot_states: np.ndarray
    knot_controls: np.ndarray
    rti_residual: tuple[float, float] | None = None


@dataclass(kw_only=True)
class PathStats:
    """Counters over the life of a :class:`PathOptimizer` (mutable on purpose).

    ``rti_steps`` counts continuation calls answered by real-time iterations and
    ``rti_fallbacks`` those whose iterations missed the KKT thresholds, so IPOPT solved
    them from the same warm start (``solver = "rti"`` only).
    ``solves`` counts calls; each ends as one of ``successes``, ``relaxed``,
    ``retargeted`` or ``failures`` (the NLP did not deliver: solver failure, forced
    failure, exception), and each failure as exactly one of ``fallback_previous``
    and ``fallback_straight``. ``keepout_dropped`` counts solves re-run without the
    keep-out discs after they made the problem infeasible, ``limits_dropped`` those
    re-run without the dynamic limits (and the keep-out) after that failed too.
    """

    solves: int = 0
    successes: int = 0
    failures: int = 0
    forced_failures: int = 0
    relaxed: int = 0
    retargeted: int = 0
    keepout_dropped: int = 0
    limits_dropped: int = 0
    warm_starts: int = 0
    rti_steps: int = 0
    rti_fallbacks: int = 0
    fallback_previous: int = 0
    fallback_straight: int = 0

    def as_dict(self) -> dict[str, int]:
        """The counters as a plain dict (for metrics)."""
        return asdict(self)


@dataclass(frozen=True)
class _Plan:
    """A trajectory on a knot grid: what the warm start and the fallbacks keep."""

    t0_s: float
    h_s: float
    states: np.ndarray  # (N + 1, 3), theta unwrapped
    controls: np.ndarray  # (N, 2) v, omega
    goal_xy: np.ndarray
    lam_x: np.ndarray | None = None
    lam_g: np.ndarray | None = None
    keepout_active: tuple[bool, ...] = ()

    @property
    def t_end_s(self) -> float:
        return self.t0_s + self.h_s * self.controls.shape[0]


# ---------------------------------------------------------------------------
# Exact arcs (NumPy and CasADi)
# ---------------------------------------------------------------------------


def _arc_np(pose: np.ndarray, v: np.ndarray, omega: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Exact unicycle pose after ``tau`` s at constant ``(v, omega)``; theta not wrapped."""
    z = 0.5 * omega * tau
    chord = v * tau * np.sinc(z / np.pi)
    mid = pose[..., 2] + z
    return np.stack([pose[..., 0] + chord * np.cos(mid), pose[..., 1] + chord * np.sin(mid),
                     pose[..., 2] + 2.0 * z], axis=-1)


def _sinc_sx(z: ca.SX) -> ca.SX:
    """``sin(z) / z``, with its Taylor polynomial (error < 1e-17) where ``|z| < 0.1``."""
    z2 = z * z
    taylor = 1.0 - z2 / 6.0 * (1.0 - z2 / 20.0 * (1.0 - z2 / 42.0 * (1.0 - z2 / 72.0)))
    # Both branches are evaluated; if_else keeps the 0/0 of the unused one out.
    return ca.if_else(z2 < 0.01, taylor, ca.sin(z) / z)


def _arc_sx(pose: ca.SX, v: ca.SX, omega: ca.SX, tau: ca.SX) -> ca.SX:
    z = 0.5 * omega * tau
    chord = v * tau * _sinc_sx(z)
    mid = pose[2] + z
    return ca.vertcat(pose[0] + chord * ca.cos(mid), pose[1] + chord * ca.sin(mid),
                      pose[2] + 2.0 * z)


def _sample_plan(plan: _Plan, times_s: np.ndarray) -> np.ndarray:
    """States (x, y, theta unwrapped, v, omega) of a knot plan at ``times_s`` (exact arcs)."""
    n = plan.controls.shape[0]
    s = (np.asarray(times_s, dtype=float) - plan.t0_s) / plan.h_s
    k = np.clip(np.floor(s).astype(int), 0, n - 1)
    tau = np.clip(s - k, 0.0, 1.0) * plan.h_s
    u = plan.controls[k]
    pose = _arc_np(plan.states[k], u[:, 0], u[:, 1], tau)
    # Snap exact knot times to the stored knots (identical values, no rounding drift).
    at_end = s >= n - 1e-12
    pose[at_end] = plan.states[n]
    return np.column_stack([pose, u])


# ---------------------------------------------------------------------------
# The optimiser
# ---------------------------------------------------------------------------


#: Built path NLPs by (params, limits, detector, codegen settings), shared by every
#: robot and every later episode of the process (:mod:`jet_mj.planning.build_cache`).
BUILT_PATH_NLPS: BuildCache[dict[str, object]] = BuildCache(size=8)


class PathOptimizer:
    """Per-robot solver of eq. Objective_LowLevel; the NLP is built once per process.

    Parameters
    ----------
    params : OCP size, weights and solver settings.
    limits : the robot's wheel geometry and wheel-rate limit.
    detector : the detection model shared with the camera (eq. GM_Sensor).

    Attributes
    ----------
    stats : solve, warm-start and fallback counters (:class:`PathStats`).
    codegen : ``"compiled"`` or ``"cached"`` when IPOPT's functions (``f``, ``g`` and
        the derivatives) run as compiled C, otherwise why not
        (:func:`jet_mj.codegen.compile_functions`).

    Notes
    -----
    Keeps the last usable (``"solved"`` or ``"relaxed"``) solution, primal and dual,
    for warm starts and the ``fallback_previous`` path: use one instance per robot.
    The built NLP (solvers, derivative functions, bounds) is shared with every
    optimiser of the same parameters, limits and detector (:data:`BUILT_PATH_NLPS`),
    so optimisers are not thread-safe even as distinct instances.
    """

    def __init__(self, params: PathParams, limits: DiffDriveLimits,
                 detector: DetectionModel) -> None:
        self.params = params
        self.limits = limits
        self.detector = detector
        self.stats = PathStats()
        self._prev: _Plan | None = None
        n = params.n_knots
        self._n = n
        self._w_max = params.wheel_speed_fraction * limits.max_wheel_speed_rad_s
        self._v_max = limits.wheel_radius_m * self._w_max
        self._omega_max = 2.0 * self._v_max / limits.track_width_m
        zeta = detector.weights
        s_o = detector.covs
        self._iso = np.array([abs(c[0, 1]) < 1e-15 and abs(c[0, 0] - c[1, 1]) < 1e-15
                              for c in s_o])
        self._c_norm = np.hypot(detector.offsets[:, 0], detector.offsets[:, 1])
        # The ring sensor (isotropic, c = 0) ignores the heading: 2-D derivative blocks.
        self._theta_free = bool(np.all(self._iso) and np.all(self._c_norm == 0.0))
        self._zeta = zeta
        self._s_o = s_o
        self._det_o = det(s_o)
        key = (params, limits, array_key(zeta, detector.offsets, s_o), detector.range_m,
               detector.fov_rad, settings())
        self.__dict__.update(BUILT_PATH_NLPS.get(key, self._build))
        # Per optimiser: the QP solver hot-starts from its own last call, so a robot's
        # plans depend on its own calls only (serial and pooled runs agree).
        self._rti = RealTimeIteration(self._jac_fg, self._hess_lag, lbg=self._lbg,
                                      ubg=self._ubg, margin=params.rti_hessian_margin,
                                      **self._rti_structure)
        self._j_ll = BufferCall(self._j_fn)

    # -- NLP construction (once) -----------------------------------------------

    def _build(self) -> dict[str, object]:
        """Build the NLP and its derivative functions (see "Derivatives" in the module notes).

        Returns the attributes it set, which :data:`BUILT_PATH_NLPS` shares with
        every later optimiser of the same key (none of them is mutated by a solve).
        """
        before = set(vars(self))
        p, lim = self.params, self.limits
        n, k_max, n_s = self._n, p.max_components, self.detector.n_mixands
        r, track = lim.wheel_radius_m, lim.track_width_m
        nw = 5 * n + 7  # N stages (pose, wheels), the final pose, 4 terminal slacks
        self._nw = nw
        n_pts = 2 * n + 1
        # Parameters: h, goal (2), start pose (3; its position is the origin o of the GM
        # columns), a (6, n_s K) block of GM columns, then per keep-out body (ax, ay, vx,
        # vy, r^2) in the world frame.
        n_keep = p.keepout_bodies
        accel = p.wheel_accel_max_rad_s2
        self._limited = accel is not None or p.lateral_accel_max_m_s2 is not None
        # The terminal speed bound (module notes, "Acceleration limit"): only where a stop
        # from the top speed does not fit in the arena margin.
        self._terminal_brake = accel is not None and (
            self._w_max ** 2 * self.limits.wheel_radius_m / (2.0 * accel) > p.arena_margin_m)
        # Dynamic limits: (on, on at stage 0, w_L, w_R of the start), between the GM and
        # keep-out blocks; on = 0 zeroes every limit row (the limits-dropped attempt).
        self._par_acc = 6 + 6 * n_s * k_max
        self._par_keep = self._par_acc + (4 if self._limited else 0)
        n_par = self._par_keep + 5 * n_keep
        w_sx, p_sx = ca.SX.sym("w", nw), ca.SX.sym("p", n_par)
        h_sx = p_sx[0]

        def vw(k: int) -> tuple[ca.SX, ca.SX]:
            wl, wr = w_sx[5 * k + 3], w_sx[5 * k + 4]
            return r * (wr + wl) / 2.0, r * (wr - wl) / track

        # Quadrature points: knots 0..N then interval midpoints (exact arcs).
        knots = [w_sx[5 * k:5 * k + 3] for k in range(n + 1)]
        mids, g, lbg, ubg = [], [], [], []
        reg = 0
        on = p_sx[self._par_acc] if self._limited else None
        for k in range(n):
            v, om = vw(k)
            # Stage order: the gap, then the stage's path constraint v >= 0.
            g.append(knots[k + 1] - _arc_sx(knots[k], v, om, h_sx))
            lbg += [0.0] * 3
            ubg += [0.0] * 3
            if not p.allow_reverse:
                g.append(v)
                lbg.append(0.0)
                ubg.append(ca.inf)
            for j in range(n_keep):  # |p_{k+1} - a_j(t_{k+1})|^2 >= r_j^2
                b = p_sx[self._par_keep + 5 * j:self._par_keep + 5 * j + 5]
                d = knots[k + 1][:2] - b[:2] - (k + 1) * h_sx * b[2:4]
                g.append(ca.dot(d, d) - b[4])
                lbg.append(0.0)
                ubg.append(ca.inf)
            if accel is not None:  # |w_k - w_{k-1}| / h <= a, w_{-1} the measured rates
                if k == 0:
                    prev = p_sx[self._par_acc + 2:self._par_acc + 4]
                    g.append(on * p_sx[self._par_acc + 1] * (w_sx[3:5] - prev) / h_sx)
                else:
                    g.append(on * (w_sx[5 * k + 3:5 * k + 5] - w_sx[5 * k - 2:5 * k]) / h_sx)
                lbg += [-accel] * 2
                ubg += [accel] * 2
            if p.lateral_accel_max_m_s2 is not None:  # |v omega| <= a_lat (no wheel lift)
                g.append(on * v * om)
                lbg.append(-p.lateral_accel_max_m_s2)
                ubg.append(p.lateral_accel_max_m_s2)
            mids.append(_arc_sx(knots[k], v, om, 0.5 * h_sx))
            reg = reg + p.omega_weight * h_sx * om * om
            if k > 0:
                v0, om0 = vw(k - 1)
                reg = reg + (p.accel_weight * (v - v0) ** 2
                             + p.angular_accel_weight * (om - om0) ** 2) / h_sx
        slack = w_sx[5 * n + 3:]
        # Eq. Terminal_State_Constr with an exact L1 penalty: slacks are zero whenever the
        # goal is reachable, and otherwise give the closest reachable end point.
        g.append(knots[n][:2] - p_sx[1:3] - slack[:2] + slack[2:])
        lbg += [0.0, 0.0]
        ubg += [0.0, 0.0]
        reg = reg + p.terminal_penalty * ca.sum1(slack)  # reg: every term but -J_LL
        g_sx = ca.vertcat(*g)
        self._lbg, self._ubg = np.array(lbg), np.array(ubg)
        self._ng = g_sx.numel()
        self._ng_stage = (self._ng - 2) // n
        pts_sx = ca.horzcat(*knots, *mids).T  # (2N+1, 3)
        # Simpson weights over the points, in units of h.
        qhat = np.zeros(n_pts)
        qhat[:n + 1] = 2.0 / 6.0
        qhat[[0, n]] = 1.0 / 6.0
        qhat[n + 1:] = 4.0 / 6.0

        nd = 2 if self._theta_free else 3  # pose coordinates the integrand depends on
        nh = nd * (nd + 1) // 2
        z_flat = ca.vec(pts_sx[:, :nd].T)
        gb, hb = ca.SX.sym("gb", n_pts * nd), ca.SX.sym("hb", n_pts * nh)
        blocks = []
        for i in range(n_pts):
            e = hb[i * nh:(i + 1) * nh]
            if nd == 2:
                blocks.append(ca.blockcat([[e[0], e[1]], [e[1], e[2]]]))
            else:
                blocks.append(ca.blockcat([[e[0], e[1], e[2]], [e[1], e[3], e[4]],
                                           [e[2], e[4], e[5]]]))
        jz = ca.jacobian(z_flat, w_sx)
        h_chain = ca.mtimes([jz.T, ca.diagcat(*blocks), jz]) + ca.hessian(
            ca.dot(gb, z_flat), w_sx)[0]
        # sum_i J_i' G_i and sum_i (J_i' H_i J_i + sum_j G_ij d2 z_ij): the chain rule once per
        # point instead of once per (point, component) term, which AD of the sum would do.
        chain = ca.Function("chain", [w_sx, p_sx, gb, hb],
                            [ca.mtimes(jz.T, gb), ca.triu(h_chain)])
        reg_h, reg_g = ca.hessian(reg, w_sx)
        reg_fn = ca.Function("reg", [w_sx, p_sx], [reg, reg_g, ca.triu(reg_h)])
        lam_g_sx = ca.SX.sym("lam_g", self._ng)
        hess_g = ca.Function("hess_g", [w_sx, p_sx, lam_g_sx],
                             [ca.triu(ca.hessian(ca.dot(lam_g_sx, g_sx), w_sx)[0])])
        jac_g = ca.Function("path_jac_g", [w_sx, p_sx], [g_sx, ca.jacobian(g_sx, w_sx)])
        g_fn = ca.Function("g", [w_sx, p_sx], [g_sx])
        pts_fn = ca.Function("points", [w_sx, p_sx], [pts_sx])

        # MX level: the integrand, vectorised over points x components.
        w_mx, p_mx = ca.MX.sym("w", nw), ca.MX.sym("p", n_par)
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", self._ng)
        h_mx = p_mx[0]
        qv = h_mx * ca.DM(qhat)
        pts = pts_fn(w_mx, p_mx)
        prob, grad_z, hess_z = self._integrand(pts, p_mx, n_pts, derivatives=2)
        reg_v, reg_grad, reg_hess = reg_fn(w_mx, p_mx)
        f = -ca.dot(qv, prob) + reg_v
        gb_mx = -ca.vec((grad_z * ca.repmat(qv, 1, nd)).T)
        hb_mx = -ca.vec((hess_z * ca.repmat(qv, 1, nh)).T)
        grad_chain, hess_chain = chain(w_mx, p_mx, gb_mx, hb_mx)
        grad_f = ca.Function("path_grad_f", [w_mx, p_mx], [f, grad_chain + reg_grad])
        hess_lag = ca.Function("path_hess_lag", [w_mx, p_mx, lam_f, lam_g],
                               [lam_f * (hess_chain + reg_hess) + hess_g(w_mx, p_mx, lam_g)])
        nlp = {"x": w_mx, "p": p_mx, "f": f, "g": g_fn(w_mx, p_mx)}
        # IPOPT's functions compiled to C (bit-identical results, jet_mj.codegen); nlpsol
        # never differentiates f and g itself (no_nlp_grad below).
        f_fn = ca.Function("path_f", [w_mx, p_mx], [f])
        g_c = ca.Function("path_g", [w_sx, p_sx], [g_sx])
        compiled, self.codegen = compile_functions([f_fn, g_c, grad_f, jac_g, hess_lag],
                                                   "path")
        if compiled is not None:
            grad_f, jac_g, hess_lag = (compiled[k.name()] for k in (grad_f, jac_g, hess_lag))
            nlp = {"x": w_mx, "p": p_mx, "f": compiled["path_f"](w_mx, p_mx),
                   "g": compiled["path_g"](w_mx, p_mx)}
        self._j_fn = ca.Function("J_LL", [w_mx, p_mx], [ca.dot(qv, prob)])
        n_fb = 8 * n + 1
        z_fb = ca.MX.sym("z", n_fb, 3)
        self._prob_fb = ca.Function("P_D", [z_fb, p_mx],
                                    [self._integrand(z_fb, p_mx, n_fb, derivatives=0)[0]])
        self._n_fb = n_fb
        # No lam_p: CasADi would evaluate the Lagrangian's gradient in p (6 n_s K + ...
        # entries) after every solve for a multiplier nothing reads; 5 % of a warm solve.
        common = {"print_time": False, "error_on_fail": False, "grad_f": grad_f,
                  "jac_g": jac_g, "hess_lag": hess_lag, "calc_lam_p": False,
                  "no_nlp_grad": True}
        ipopt = {"print_level": 0, "sb": "yes", "max_iter": p.max_iter,
                 "tol": p.tolerance, "acceptable_tol": 100.0 * p.tolerance,
                 "constr_viol_tol": p.constraint_tolerance_m,
                 "acceptable_constr_viol_tol": p.constraint_tolerance_m,
                 "mu_strategy": "adaptive", "linear_solver": "mumps"}
        self._solver_cold = ca.nlpsol("path_cold", "ipopt", nlp, {**common, "ipopt": ipopt})
        # Warm starts: start from the shifted duals with a small barrier parameter.
        warm = {**ipopt, "warm_start_init_point": "yes", "warm_start_bound_push": 1e-6,
                "warm_start_mult_bound_push": 1e-6, "mu_init": 1e-4}
        self._solver_warm = ca.nlpsol("path_warm", "ipopt", nlp, {**common, "ipopt": warm})
        self._jac_fg = ca.Function("path_jac_fg", [w_mx, p_mx], [*grad_f(w_mx, p_mx),
                                                                 *jac_g(w_mx, p_mx)])
        self._hess_lag = hess_lag
        self._rti_structure = dict(
            fixed=np.arange(3), states=(5 * np.arange(1, n + 1)[:, None]
                                        + np.arange(3)[None]).ravel(),
            dynamics=(self._ng_stage * np.arange(n)[:, None] + np.arange(3)[None]).ravel())

        lbx = np.full(nw, -np.inf)
        ubx = np.full(nw, np.inf)
        for k in range(n):
            lbx[5 * k + 3:5 * k + 5] = -self._w_max
            ubx[5 * k + 3:5 * k + 5] = self._w_max
        lbx[5 * n + 3:] = 0.0  # slacks
        self._lbx0, self._ubx0 = lbx, ubx
        # CasADi converts every NumPy argument to a DM on each call (tens of microseconds
        # each, whatever the size): the constant ones are converted once here.
        self._lbg_dm, self._ubg_dm = ca.DM(self._lbg), ca.DM(self._ubg)
        built = {k: v for k, v in vars(self).items() if k not in before}
        for v in built.values():
            if isinstance(v, np.ndarray):
                v.flags.writeable = False  # shared between optimisers
        return built

    def _integrand(self, pts: ca.MX, par: ca.MX, m: int, derivatives: int):
        """``P_D`` at ``m`` poses (m, 3) and, if asked, its gradient and Hessian in the pose.

        Returns MX ``(m, 1)``, ``(m, nd)``, ``(m, nh)`` with ``nd = 2`` (x, y) when the
        integrand ignores the heading (isotropic mixands at ``c = 0``), else ``nd = 3``;
        Hessians as ``(xx, xy, yy)`` or ``(xx, xy, xt, yy, yt, tt)``.
        """
        k_max, n_s = self.params.max_components, self.detector.n_mixands
        blocks = ca.reshape(par[6:self._par_acc], 6, n_s * k_max)
        z = pts - ca.repmat(ca.horzcat(par[3], par[4], 0), m, 1)  # about the origin o
        px, py, th = z[:, 0], z[:, 1], z[:, 2]
        ones_k, ones_m = ca.DM.ones(k_max, 1), ca.DM.ones(m, 1)
        nd = 2 if self._theta_free else 3
        prob = ca.MX.zeros(m, 1)
        grad = [ca.MX.zeros(m, 1) for _ in range(nd)]
        hess = [ca.MX.zeros(m, 1) for _ in range(nd * (nd + 1) // 2)]
        for l in range(n_s):  # 1 to 3 mixands
            cols = blocks[:, l * k_max:(l + 1) * k_max]
            if not self._iso[l]:
                pl, gl, hl = self._aniso_terms(l, z, cols, m, derivatives)
                prob += pl
                if derivatives:
                    for i in range(3):
                        grad[i] += gl[i]
                    for i in range(6):
                        hess[i] += hl[i]
                continue
            cx, cy = (float(v) for v in self.detector.offsets[l])
            if cx == 0.0 and cy == 0.0:
                sx, sy = px, py
            else:
                rx = ca.cos(th) * cx - ca.sin(th) * cy
                ry = ca.sin(th) * cx + ca.cos(th) * cy
                sx, sy = px + rx, py + ry
            # Q = alpha sx^2 + 2 beta sx sy + gamma sy^2 + delta sx + eps sy + phi (m, K).
            basis = ca.horzcat(sx * sx, sx * sy, sy * sy, sx, sy, ones_m)
            e = ca.exp(-0.5 * ca.mtimes(basis, cols))
            prob += ca.mtimes(e, ones_k)
            if derivatives == 0:
                continue
            lin = ca.horzcat(sx, sy, ones_m)
            dqx = ca.mtimes(lin, ca.vertcat(2.0 * cols[0, :], cols[1, :], cols[3, :]))
            dqy = ca.mtimes(lin, ca.vertcat(cols[1, :], 2.0 * cols[2, :], cols[4, :]))
            edx, edy = e * dqx, e * dqy
            gsx, gsy = -0.5 * ca.mtimes(edx, ones_k), -0.5 * ca.mtimes(edy, ones_k)
            hxx = 0.25 * ca.mtimes(edx * dqx, ones_k) - ca.mtimes(e, cols[0, :].T)
            hxy = 0.25 * ca.mtimes(edx * dqy, ones_k) - 0.5 * ca.mtimes(e, cols[1, :].T)
            hyy = 0.25 * ca.mtimes(edy * dqy, ones_k) - ca.mtimes(e, cols[2, :].T)
            grad[0] += gsx
            grad[1] += gsy
            if nd == 2:
                hess[0] += hxx
                hess[1] += hxy
                hess[2] += hyy
                continue
            # Sensor point s = p + R(theta) c: ds/dtheta = (-ry, rx), d2s/dtheta2 = -(rx, ry).
            if cx == 0.0 and cy == 0.0:
                hess[0] += hxx
                hess[1] += hxy
                hess[3] += hyy
                continue
            dx, dy = -ry, rx
            grad[2] += gsx * dx + gsy * dy
            hess[0] += hxx
            hess[1] += hxy
            hess[2] += hxx * dx + hxy * dy
            hess[3] += hyy
            hess[4] += hxy * dx + hyy * dy
            hess[5] += dx * dx * hxx + 2.0 * dx * dy * hxy + dy * dy * hyy - (gsx * rx + gsy * ry)
        return prob, ca.horzcat(*grad), ca.horzcat(*hess)

    def _aniso_terms(self, l: int, z: ca.MX, cols: ca.MX, m: int, derivatives: int):
        """``P_D`` terms of a rotating, anisotropic mixand ``l``, closed form, (m, K) at once.

        With ``S = R S_O R' + B_k`` (``B_k = S_k + S_x``), ``V = S^-1``, ``r = R c``,
        ``e = mu_k - p - r`` and ``f = ln(term)``: ``dS/dth = J Ro - Ro J`` (``J`` the
        quarter turn, ``Ro = R S_O R'``), ``de/dth = -J r``, ``d2e/dth2 = r``,
        ``dV = -V S' V``, ``d2V = 2 V S' V S' V - V S'' V``, and

            f_p = V e,   f_pp = -V,   f_pth = V e_th + V' e,
            f_th = -(tr(V S') + 2 e_th' V e + e' V' e) / 2,
            f_thth = -(tr(V S'') - tr(V S' V S') + 2 r' V e + 2 e_th' V e_th
                       + 4 e_th' V' e + e' V'' e) / 2;

        the term's gradient is ``term * grad f`` and its Hessian
        ``term * (grad f grad f' + hess f)``.
        """
        k_max = self.params.max_components
        s_o = self._s_o[l]
        cx, cy = (float(v) for v in self.detector.offsets[l])
        px, py, th = z[:, 0], z[:, 1], z[:, 2]
        c, s = ca.cos(th), ca.sin(th)
        c2, s2 = c * c - s * s, 2.0 * s * c
        mean, half, off = 0.5 * (s_o[0, 0] + s_o[1, 1]), 0.5 * (s_o[0, 0] - s_o[1, 1]), s_o[0, 1]
        # Ro = R S_O R' from the double angle, and its theta derivatives (all (m, 1)).
        ro = (mean + half * c2 - off * s2, half * s2 + off * c2, mean - half * c2 + off * s2)

        def turn(a):  # J A - A J for a symmetric A = (xx, xy, yy)
            return (-2.0 * a[1], a[0] - a[2], 2.0 * a[1])

        d1 = turn(ro)
        d2 = turn(d1)
        rx, ry = c * cx - s * cy, s * cx + c * cy

        def col(v):  # (m, 1) -> (m, K)
            return ca.repmat(v, 1, k_max)

        def row(v):  # (1, K) -> (m, K)
            return ca.repmat(v, m, 1)

        sxx, sxy, syy = (col(ro[0]) + row(cols[3, :]), col(ro[1]) + row(cols[4, :]),
                         col(ro[2]) + row(cols[5, :]))
        det_s = sxx * syy - sxy * sxy
        vxx, vxy, vyy = syy / det_s, -sxy / det_s, sxx / det_s
        ex = row(cols[1, :]) - col(px + rx)
        ey = row(cols[2, :]) - col(py + ry)
        vex, vey = vxx * ex + vxy * ey, vxy * ex + vyy * ey
        q = ex * vex + ey * vey
        term = row(cols[0, :]) * ca.sqrt(self._det_o[l] / det_s) * ca.exp(-0.5 * q)
        ones_k = ca.DM.ones(k_max, 1)
        prob = ca.mtimes(term, ones_k)
        if derivatives == 0:
            return prob, None, None
        s1xx, s1xy, s1yy = col(d1[0]), col(d1[1]), col(d1[2])
        # W = V S' (general 2x2), V' = -W V (symmetric).
        wxx, wxy = vxx * s1xx + vxy * s1xy, vxx * s1xy + vxy * s1yy
        wyx, wyy = vxy * s1xx + vyy * s1xy, vxy * s1xy + vyy * s1yy
        v1xx = -(wxx * vxx + wxy * vxy)
        v1xy = -(wxx * vxy + wxy * vyy)
        v1yy = -(wyx * vxy + wyy * vyy)
        # W W V - and V S'' V, for V''.
        uxx, uxy = wxx * wxx + wxy * wyx, wxx * wxy + wxy * wyy
        uyx, uyy = wyx * wxx + wyy * wyx, wyx * wxy + wyy * wyy
        s2xx, s2xy, s2yy = col(d2[0]), col(d2[1]), col(d2[2])
        txx, txy = vxx * s2xx + vxy * s2xy, vxx * s2xy + vxy * s2yy  # V S''
        tyx, tyy = vxy * s2xx + vyy * s2xy, vxy * s2xy + vyy * s2yy
        v2xx = 2.0 * (uxx * vxx + uxy * vxy) - (txx * vxx + txy * vxy)
        v2xy = 2.0 * (uxx * vxy + uxy * vyy) - (txx * vxy + txy * vyy)
        v2yy = 2.0 * (uyx * vxy + uyy * vyy) - (tyx * vxy + tyy * vyy)
        etx, ety = col(ry), col(-rx)  # de/dtheta = -J r
        v1ex, v1ey = v1xx * ex + v1xy * ey, v1xy * ex + v1yy * ey
        vetx, vety = vxx * etx + vxy * ety, vxy * etx + vyy * ety
        tr_vs1 = wxx + wyy
        tr_vs2 = txx + tyy
        tr_ww = uxx + uyy
        q_th = 2.0 * (etx * vex + ety * vey) + ex * v1ex + ey * v1ey
        q_thth = (2.0 * (col(rx) * vex + col(ry) * vey) + 2.0 * (etx * vetx + ety * vety)
                  + 4.0 * (etx * v1ex + ety * v1ey)
                  + ex * (v2xx * ex + v2xy * ey) + ey * (v2xy * ex + v2yy * ey))
        fx, fy = vex, vey
        ft = -0.5 * (tr_vs1 + q_th)
        fxx, fxy, fyy = -vxx, -vxy, -vyy
        fxt, fyt = vetx + v1ex, vety + v1ey
        ftt = -0.5 * (tr_vs2 - tr_ww + q_thth)
        grad = [ca.mtimes(term * gi, ones_k) for gi in (fx, fy, ft)]
        hess = [ca.mtimes(term * (a * b + hab), ones_k) for a, b, hab in (
            (fx, fx, fxx), (fx, fy, fxy), (fx, ft, fxt), (fy, fy, fyy), (fy, ft, fyt),
            (ft, ft, ftt))]
        return prob, grad, hess

    # -- public -------------------------------------------------------------------

    def solve(self, *, t0_s: float, start_pose: np.ndarray, start_cov_xy: np.ndarray,
              goal_xy: np.ndarray, time_to_go_s: float, mixture: GaussianMixture,
              mixture_scale: float = 1.0, dt_out_s: float = 0.1,
              arena_bounds_m: tuple[float, float, float, float] | None = None,
              force_failure: bool = False,
              keepout: np.ndarray | None = None,
              start_wheel_rates_rad_s: np.ndarray | None = None) -> PathSolution:
        """Plan from ``start_pose`` at ``t0_s`` to ``goal_xy`` at ``t0_s + time_to_go_s``.

        Parameters
        ----------
        t0_s : current time ``t^k``, seconds.
        start_pose : (3,) pose estimate ``(x m, y m, theta rad)``.
        start_cov_xy : (2, 2) position covariance ``S_x`` of the robot, m^2.
        goal_xy : (2,) NBV point ``x*(T)``, metres.
        time_to_go_s : remaining horizon ``T - t^k``, seconds (> 0).
        mixture : untracked-OI belief (eq. GM_Unknown), 2-D.
        mixture_scale : multiplies the belief (e.g. the expected number of untracked OIs,
            or ``PlanningInfo.untracked_scale``).
        dt_out_s : spacing of the returned reference samples, seconds.
        arena_bounds_m : optional ``(xmin, xmax, ymin, ymax)``; interior knots keep
            ``params.arena_margin_m`` from them (widened to contain start and goal).
        force_failure : skip the solver and act as if it had failed (tests, fault injection).
        keepout : optional (k, 5) moving discs the knots keep out of, each
            ``(x m, y m, vx m/s, vy m/s, radius m)`` at ``t0_s`` (e.g. tracked OIs' means,
            radius robot + OI + margin); the ``params.keepout_bodies`` nearest are used.
        start_wheel_rates_rad_s : optional (2,) measured (left, right) wheel rates, rad/s;
            with ``params.wheel_accel_max_rad_s2`` the first stage starts from them
            (clipped to the planning limits). Ignored without an acceleration limit;
            ``None`` leaves the first stage free.

        Returns
        -------
        PathSolution
            Never raises for a solver failure or an unreachable goal; only malformed inputs
            raise ``ValueError`` naming the argument.
        """
        tic = time.perf_counter()
        start, s_x, goal = self._check(t0_s, start_pose, start_cov_xy, goal_xy, time_to_go_s,
                                       mixture, mixture_scale, dt_out_s)
        self.stats.solves += 1
        n, t_end = self._n, t0_s + time_to_go_s
        h = time_to_go_s / n
        cols, n_used, pruned = self._prune(start, goal, time_to_go_s, s_x, mixture,
                                           float(mixture_scale))
        par = np.concatenate([[h], goal, start, cols.ravel(order="F"),
                              self._accel_params(start_wheel_rates_rad_s),
                              self._keepout_params(start, time_to_go_s, keepout)])
        active = tuple(bool(r2 > 0) for r2 in par[self._par_keep + 4::5])
        cont = self._continuation(t0_s, t_end, goal)
        if cont is not None:
            # The heading is free modulo 2 pi, the warm start is not: unwrap next to it.
            th_prev = _sample_plan(cont, np.array([t0_s]))[0, 2]
            start = start.copy()
            start[2] = th_prev + wrap_angle(start[2] - th_prev)

        p = self.params
        gap_m = float(np.hypot(*(goal - start[:2]))) - self._v_max * time_to_go_s
        if force_failure:
            reason = "forced"
            self.stats.forced_failures += 1
        else:
            reason = None
        warm, iters, rti_residual = False, 0, None
        if reason is None:
            lbx, ubx = self._bounds(start, goal, arena_bounds_m)
            straight = None  # the turn-then-drive guess, built when a cold attempt needs it
            if cont is not None and p.warm_start:
                guesses = [self._shift(cont, t0_s, h, start)]
                solver, warm = self._solver_warm, True
                self.stats.warm_starts += 1
                # A real-time iteration continues the same problem: same goal, same end
                # time and the same keep-out discs (a new disc changes the active set).
                rti = p.solver == "rti" and cont.keepout_active == active
            else:
                rti = False
                straight = self._straight(start, goal, time_to_go_s)
                guesses = [(straight, 0.0, 0.0)]
                via = self._via_point(start, goal, time_to_go_s, mixture) \
                    if p.multistart and gap_m <= 0.0 else None
                if via is not None:
                    guesses.append((self._pack_w(*_via_path(start, via, goal, time_to_go_s, n,
                                                            self._v_max, self._omega_max),
                                                 goal), 0.0, 0.0))
                solver = self._solver_cold
            attempts: list = [(solver, None, *g) for g in guesses]  # None: par itself
            keep = par[self._par_keep:].reshape(-1, 5)
            if np.any(keep[:, 4] > 0):
                # An OI driving at a robot that cannot reverse can make the keep-out
                # infeasible: then plan without it (the collision guard still acts).
                attempts.append("keepout")  # built below only if it runs
            if self._limited:
                # A robot at speed near a wall or a body may be unable to brake in time
                # within the limits: then plan without them, and without the keep-out.
                attempts.append("limits")
            best = None
            if rti:
                step = self._rti_step(guesses[0], par, lbx, ubx)
                if step is not None:
                    rti_residual = (step.primal, step.dual)
                if step is None or not self._rti_accepts(step):
                    self.stats.rti_fallbacks += 1  # to IPOPT from the same warm start
                else:
                    self.stats.rti_steps += 1
                    iters += step.iterations
                    best = (step.f, step.w, step.lam_x, step.lam_g, "rti")
            dms = None  # the arguments shared by the IPOPT attempts, as DM, once
            for k_try, attempt in enumerate(attempts):
                if best is not None and (rti or k_try >= len(guesses)):
                    break  # the fuller problem was feasible
                if isinstance(attempt, str):
                    inert = par.copy()
                    inert[self._par_keep:] = self._keepout_params(start, time_to_go_s, None)
                    if attempt == "keepout":
                        self.stats.keepout_dropped += 1
                    else:
                        self.stats.limits_dropped += 1
                        inert[self._par_acc] = 0.0
                    if straight is None:
                        straight = self._straight(start, goal, time_to_go_s)
                    attempt = (self._solver_cold, ca.DM(inert), straight, 0.0, 0.0)
                solver, par_try, x0, lam_x, lam_g = attempt
                if dms is None:
                    dms = ca.DM(par), ca.DM(lbx), ca.DM(ubx)
                par_dm, lbx_dm, ubx_dm = dms
                if par_try is None:
                    par_try = par_dm
                try:
                    # A signal during the solve is raised here, never counted as a failure.
                    with interrupts.solving():
                        out = solver(x0=np.clip(x0, lbx, ubx), p=par_try, lbx=lbx_dm,
                                     ubx=ubx_dm, lbg=self._lbg_dm, ubg=self._ubg_dm,
                                     lam_x0=lam_x, lam_g0=lam_g)
                    st = solver.stats()
                    iters += int(st.get("iter_count", 0))
                    status = str(st.get("return_status", "unknown"))
                    w_opt = _dm_vec(out["x"])
                    ok = status in _SUCCESS and self._feasible(w_opt, _dm_vec(out["g"]),
                                                               lbx, ubx)
                except RuntimeError as err:  # CasADi evaluation errors: a failure like any other
                    status, ok = f"exception: {err}", False
                if ok:
                    f_opt = float(out["f"])
                    if best is None or f_opt < best[0]:
                        best = (f_opt, w_opt, _dm_vec(out["lam_x"]), _dm_vec(out["lam_g"]),
                                status)
                elif best is None:
                    reason = status
            if best is not None:
                _, w_opt, lam_x_opt, lam_g_opt, reason = best
                xs, us = self._unpack_w(w_opt)
                plan = _Plan(t0_s=t0_s, h_s=h, states=xs, controls=us, goal_xy=goal.copy(),
                             lam_x=lam_x_opt, lam_g=lam_g_opt, keepout_active=active)
                self._prev = plan
                # Out of reach, the L1 penalty makes the end point the closest reachable
                # one (up to J_LL / terminal_penalty), so every converged solve is usable.
                miss = float(np.hypot(*(xs[n, :2] - goal)))
                if miss <= p.terminal_tolerance_m:
                    status = "solved"
                    self.stats.successes += 1
                elif miss <= p.relaxed_tolerance_m:
                    status = "relaxed"
                    self.stats.relaxed += 1
                else:
                    status = "retargeted"
                    self.stats.retargeted += 1
                j_ll = float(self._j_ll(w_opt, par)[0][0])
                return self._solution(plan, t0_s, t_end, dt_out_s, status, status == "solved",
                                      j_ll, iters, tic, reason, warm, n_used, pruned,
                                      rti_residual)

        self.stats.failures += 1
        if cont is not None:
            self.stats.fallback_previous += 1
            plan, status = cont, "fallback_previous"
        else:
            self.stats.fallback_straight += 1
            xs, us = _turn_then_drive(start, goal, time_to_go_s, n, self._v_max,
                                      self._omega_max)
            plan = _Plan(t0_s=t0_s, h_s=h, states=xs, controls=us, goal_xy=goal.copy())
            status = "fallback_straight"
        fine = np.linspace(t0_s, t_end, self._n_fb)
        pd = np.asarray(self._prob_fb(_sample_plan(plan, fine)[:, :3], par)).ravel()
        j_ll = float(np.sum(0.5 * (pd[1:] + pd[:-1]) * np.diff(fine)))  # trapezoid, 8 N
        return self._solution(plan, t0_s, t_end, dt_out_s, status, False, j_ll, iters, tic,
                              reason, warm, n_used, pruned, rti_residual)

    def _rti_step(self, guess, par, lbx, ubx) -> RtiStep | None:
        """At most ``rti_iterations`` SQP iterations from the shifted solution (None when
        CasADi raised)."""
        x0, lam_x, lam_g = guess
        try:
            with interrupts.solving():
                step = self._rti.step(x0, lam_x, lam_g, par, lbx, ubx,
                                      self.params.rti_iterations,
                                      primal_tol=self.params.rti_primal_tolerance_m,
                                      dual_tol=self.params.rti_dual_tolerance)
        except RuntimeError:  # CasADi evaluation errors: fall back like a failed step
            return None
        return step

    def _rti_accepts(self, step: RtiStep) -> bool:
        """Every QP solved and the KKT residual is small: primal infeasibility at most
        ``rti_primal_tolerance_m``, stationarity ``|grad f + J' lam_g + lam_x|_inf`` at most
        ``rti_dual_tolerance`` (:mod:`jet_mj.planning.rti`)."""
        return bool(step.qp_ok and step.primal <= self.params.rti_primal_tolerance_m
                    and step.dual <= self.params.rti_dual_tolerance)

    def reset(self) -> None:
        """Forget the previous solution (the next call starts cold)."""
        self._prev = None

    # -- helpers --------------------------------------------------------------------

    def _check(self, t0_s, start_pose, start_cov_xy, goal_xy, time_to_go_s, mixture,
               mixture_scale, dt_out_s):
        for name, value in (("t0_s", t0_s), ("time_to_go_s", time_to_go_s),
                            ("dt_out_s", dt_out_s), ("mixture_scale", mixture_scale)):
            if not (isinstance(value, int | float) and math.isfinite(value)):
                raise ValueError(f"{name} = {value!r}: must be a finite number")
        if not time_to_go_s > 0:
            raise ValueError(f"time_to_go_s = {time_to_go_s!r}: must be positive")
        if not dt_out_s > 0:
            raise ValueError(f"dt_out_s = {dt_out_s!r}: must be positive")
        if not mixture_scale >= 0:
            raise ValueError(f"mixture_scale = {mixture_scale!r}: must be >= 0")
        start = np.array(start_pose, dtype=float)
        if start.shape != (3,) or not np.all(np.isfinite(start)):
            raise ValueError(f"start_pose: expected a finite (3,) array, got {start_pose!r}")
        goal = np.array(goal_xy, dtype=float)
        if goal.shape != (2,) or not np.all(np.isfinite(goal)):
            raise ValueError(f"goal_xy: expected a finite (2,) array, got {goal_xy!r}")
        s_x = np.array(start_cov_xy, dtype=float)
        if (s_x.shape != (2, 2) or not np.all(np.isfinite(s_x))
                or abs(s_x[0, 1] - s_x[1, 0]) > 1e-9 * max(1.0, np.abs(s_x).max())
                or min(s_x[0, 0], s_x[1, 1]) < -1e-12
                or s_x[0, 0] * s_x[1, 1] - s_x[0, 1] * s_x[1, 0] < -1e-12):
            raise ValueError("start_cov_xy: expected a finite symmetric PSD (2, 2) array")
        if not isinstance(mixture, GaussianMixture) or mixture.dim != 2:
            raise ValueError("mixture: expected a 2-D GaussianMixture")
        return start, 0.5 * (s_x + s_x.T), goal

    def _prune(self, start, goal, horizon_s, s_x, mixture, scale):
        """GM parameter columns (6, n_s K), the number kept, and the pruning bound (s)."""
        k_max, n_s = self.params.max_components, self.detector.n_mixands
        mu, wts = mixture.means, mixture.weights * scale
        b_cov = mixture.covs + s_x  # S_k + S_x, (n, 2, 2)
        reach = self._v_max * horizon_s
        d_s = np.hypot(*(mu - start[:2]).T)
        d_g = np.hypot(*(mu - goal).T)
        if reach >= np.hypot(*(goal - start[:2])):
            dist = np.maximum(0.0, 0.5 * (d_s + d_g - reach))  # outside the ellipse
        else:
            dist = np.maximum(0.0, d_s - reach)  # goal out of reach: the disc of the start
        s_tot = self._s_o[None] + b_cov[:, None]  # (n, l, 2, 2); R S_O R' has the same spectrum
        lam_max = _lam_max(self._s_o)[None] + _lam_max(b_cov)[:, None]  # >= lam_max(S_kl)
        factor = np.where(self._iso[None], np.sqrt(self._det_o[None] / det(s_tot)), 1.0)
        gap = np.maximum(0.0, dist[:, None] - self._c_norm[None])
        bound = wts[:, None] * self._zeta[None] * factor * np.exp(-0.5 * gap**2 / lam_max)
        score = bound.sum(axis=1)
        order = np.argsort(-score, kind="stable")
        keep, drop = order[:k_max], order[k_max:]
        pruned = float(horizon_s * score[drop].sum())
        nk = keep.size
        mu_o = mu[keep] - start[:2]  # about the origin o = start (better conditioned)
        cols = np.zeros((6, n_s, k_max))
        for l in range(n_s):  # n_s is 1 to 3: a loop over mixands, not components
            if self._iso[l]:
                s_kl = s_tot[keep, l]
                a = inv(s_kl)
                coef = wts[keep] * self._zeta[l] * np.sqrt(self._det_o[l] / det(s_kl))
                a_mu = np.einsum("kij,kj->ki", a, mu_o)
                with np.errstate(divide="ignore"):
                    log_c = np.where(coef > 0, np.log(np.maximum(coef, 1e-300)), -1e4)
                cols[:, l, :nk] = np.stack([
                    a[:, 0, 0], 2.0 * a[:, 0, 1], a[:, 1, 1], -2.0 * a_mu[:, 0],
                    -2.0 * a_mu[:, 1], np.einsum("ki,ki->k", mu_o, a_mu) - 2.0 * log_c])
                cols[5, l, nk:] = 2e4  # padding: exp(-1e4) == 0
            else:
                cols[:, l, :nk] = np.stack([
                    wts[keep] * self._zeta[l], mu_o[:, 0], mu_o[:, 1], b_cov[keep, 0, 0],
                    b_cov[keep, 0, 1], b_cov[keep, 1, 1]])
                cols[3, l, nk:] = cols[5, l, nk:] = 1.0  # padding: zero weight, unit cov
        return cols.reshape(6, n_s * k_max), nk, pruned

    def _accel_params(self, wheel_rates: np.ndarray | None) -> np.ndarray:
        """(4,) ``(on, on at stage 0, w_L, w_R)`` for the dynamic-limit rows; () without."""
        if not self._limited:
            return np.zeros(0)
        if wheel_rates is None:
            return np.array([1.0, 0.0, 0.0, 0.0])  # stage 0 free
        w = np.array(wheel_rates, dtype=float).reshape(2)
        if not np.all(np.isfinite(w)):
            raise ValueError(f"start_wheel_rates_rad_s: expected a finite (2,) array, got "
                             f"{wheel_rates!r}")
        # Projected onto what stage 0 may command (|w| <= w_max, and v >= 0 unless reverse
        # is allowed), so that w_0 = w_{-1} is always feasible for the rows themselves.
        w = np.clip(w, -self._w_max, self._w_max)
        if not self.params.allow_reverse and w.sum() < 0:
            w -= 0.5 * w.sum()
        return np.concatenate([[1.0, 1.0], w])

    def _keepout_params(self, start: np.ndarray, horizon_s: float,
                        keepout: np.ndarray | None) -> np.ndarray:
        """(5 M,) keep-out parameters: the nearest bodies the robot can meet, else inert.

        A body the robot is already inside (estimates drift, OIs move) keeps only 90 % of
        the current distance, so the first knot is never infeasible by construction. An
        unused slot is an ``r = 0`` disc farther than the robot can drive over the
        horizon: inert, and far from active. (At the start pose, as it once was, the
        barrier of ``|p_1 - start|^2 >= 0`` pulled on the first knot, and warm solves
        took about 30 % more IPOPT iterations.)
        """
        m = self.params.keepout_bodies
        out = np.zeros((m, 5))
        out[:, :2] = start[:2]
        out[:, 0] += 2.0 * self._v_max * horizon_s + 10.0
        if keepout is None or m == 0:
            return out.ravel()
        bodies = np.asarray(keepout, dtype=float).reshape(-1, 5)
        bodies = bodies[np.all(np.isfinite(bodies), axis=1)]
        if len(bodies) == 0:
            return out.ravel()
        dist = np.hypot(*(bodies[:, :2] - start[:2]).T)
        speed = np.hypot(*bodies[:, 2:4].T)
        near = dist <= (self._v_max + speed) * horizon_s + bodies[:, 4]
        for row, j in enumerate(np.flatnonzero(near)[np.argsort(dist[near], kind="stable")][:m]):
            r = min(bodies[j, 4], 0.9 * dist[j])
            out[row] = (*bodies[j, :4], r * r)
        return out.ravel()

    def _via_point(self, start: np.ndarray, goal: np.ndarray, horizon_s: float,
                   mixture: GaussianMixture) -> np.ndarray | None:
        """The densest component mean a path can pass through on its way to the goal.

        Candidates lie inside the ellipse ``|q - x0| + |q - x*| <= 0.8 v_max T`` (a
        fifth of the time left for turning) and at least ``via_min_offset_m`` from the
        segment start-goal; density is the component's peak ``w_k / (2 pi sqrt|S_k|)``.
        """
        mu = mixture.means
        d_s = np.hypot(*(mu - start[:2]).T)
        d_g = np.hypot(*(mu - goal).T)
        seg = goal - start[:2]
        t = np.clip((mu - start[:2]) @ seg / max(float(seg @ seg), 1e-12), 0.0, 1.0)
        off = np.hypot(*(mu - start[:2] - t[:, None] * seg).T)
        ok = (d_s + d_g <= 0.8 * self._v_max * horizon_s) & (off >= self.params.via_min_offset_m)
        if not np.any(ok):
            return None
        peak = mixture.weights / np.sqrt(np.maximum(det(mixture.covs), 1e-300))
        return mu[np.flatnonzero(ok)[np.argmax(peak[ok])]].copy()

    def _continuation(self, t0_s: float, t_end_s: float, goal: np.ndarray) -> _Plan | None:
        """The previous plan if this call continues it (same goal and end time, later t0)."""
        prev = self._prev
        if prev is None:
            return None
        tol = 1e-6 * max(1.0, abs(t_end_s))
        same_goal = np.all(np.abs(prev.goal_xy - goal) <= 1e-9 * max(1.0, np.abs(goal).max()))
        if (same_goal and abs(prev.t_end_s - t_end_s) <= tol
                and prev.t0_s - tol <= t0_s < prev.t_end_s - tol):
            return prev
        return None

    def _bounds(self, start, goal, arena):
        lbx, ubx = self._lbx0.copy(), self._ubx0.copy()
        n = self._n
        if arena is not None:
            xmin, xmax, ymin, ymax = (float(v) for v in arena)
            mg = self.params.arena_margin_m
            lo = np.minimum([xmin + mg, ymin + mg], np.minimum(start[:2], goal))
            hi = np.maximum([xmax - mg, ymax - mg], np.maximum(start[:2], goal))
            idx = 5 * np.arange(1, n)[:, None] + np.arange(2)[None]  # interior knot x, y
            lbx[idx], ubx[idx] = lo, hi
            if self._terminal_brake:
                # Arrive able to stop inside the margin box: the horizon ends at the goal
                # with a free speed, and the next horizon can only brake at alpha.
                alpha = self.params.wheel_accel_max_rad_s2
                room = max(0.0, float(np.min(np.concatenate([goal - lo, hi - goal]))))
                w_end = min(self._w_max, math.sqrt(2.0 * alpha * room
                                                    / self.limits.wheel_radius_m))
                lbx[5 * (n - 1) + 3:5 * n], ubx[5 * (n - 1) + 3:5 * n] = -w_end, w_end
        lbx[0:3] = ubx[0:3] = start  # x(t0) fixed through its bounds
        return lbx, ubx

    def _straight(self, start: np.ndarray, goal: np.ndarray, horizon_s: float) -> np.ndarray:
        """The turn-then-drive initial guess as an NLP vector."""
        return self._pack_w(*_turn_then_drive(start, goal, horizon_s, self._n, self._v_max,
                                              self._omega_max), goal)

    def _feasible(self, w, g, lbx, ubx) -> bool:
        if not (np.isfinite(w).all() and np.isfinite(g).all()):
            return False
        # max(0, worst violation) <= tol with tol > 0, i.e. every violation <= tol.
        tol = 10.0 * self.params.constraint_tolerance_m
        return bool((lbx - w).max() <= tol and (w - ubx).max() <= tol
                    and (self._lbg - g).max() <= tol and (g - self._ubg).max() <= tol)

    def _pack_w(self, xs: np.ndarray, us: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """(N+1, 3) poses and (N, 2) (v, omega) -> NLP vector (wheel rates, slacks)."""
        n, lim = self._n, self.limits
        w = np.empty(self._nw)
        stage = w[:5 * n].reshape(n, 5)
        stage[:, :3] = xs[:n]
        half = 0.5 * lim.track_width_m
        stage[:, 3] = (us[:, 0] - us[:, 1] * half) / lim.wheel_radius_m
        stage[:, 4] = (us[:, 0] + us[:, 1] * half) / lim.wheel_radius_m
        w[5 * n:5 * n + 3] = xs[n]
        miss = xs[n, :2] - goal
        w[5 * n + 3:] = np.concatenate([np.maximum(miss, 0.0), np.maximum(-miss, 0.0)])
        return w

    def _unpack_w(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n, lim = self._n, self.limits
        stage = w[:5 * n].reshape(n, 5)
        xs = np.vstack([stage[:, :3], w[5 * n:5 * n + 3][None]])
        wl, wr = stage[:, 3], stage[:, 4]
        us = np.column_stack([0.5 * lim.wheel_radius_m * (wr + wl),
                              lim.wheel_radius_m * (wr - wl) / lim.track_width_m])
        return xs, us

    def _shift(self, prev: _Plan, t0_s: float, h: float, start: np.ndarray):
        """Previous primal and dual solution moved onto the knots ``t0 + j h``."""
        n = self._n
        t_knots = t0_s + h * np.arange(n + 1)
        xs = _sample_plan(prev, t_knots)[:, :3]
        xs[0] = start
        # Controls: the old ones averaged over each new interval. Heading then matches
        # exactly (theta is the integral of omega), positions to second order, and
        # averages of wheel-feasible controls are wheel-feasible.
        knots_old = prev.t0_s + prev.h_s * np.arange(n + 1)
        cum = np.vstack([np.zeros(2), np.cumsum(prev.controls * prev.h_s, axis=0)])
        k = np.clip(np.searchsorted(knots_old, t_knots, side="right") - 1, 0, n - 1)
        integral = cum[k] + prev.controls[k] * (t_knots - knots_old[k])[:, None]
        us = np.diff(integral, axis=0) / h
        w0 = self._pack_w(xs, us, prev.goal_xy)
        # Multipliers: each new interval takes those of the old interval at its midpoint.
        src = np.clip(np.floor((t_knots[:-1] + 0.5 * h - prev.t0_s) / prev.h_s).astype(int),
                      0, n - 1)
        lam_x = np.concatenate([prev.lam_x[:5 * n].reshape(n, 5)[src].ravel(),
                                prev.lam_x[5 * n:]])
        lam_g = np.concatenate([prev.lam_g[:-2].reshape(n, self._ng_stage)[src].ravel(),
                                prev.lam_g[-2:]])
        return w0, lam_x, lam_g

    def _solution(self, plan, t0_s, t_end, dt_out_s, status, success, j_ll, iters, tic,
                  reason, warm, n_used, pruned, rti_residual) -> PathSolution:
        times = _out_times(t0_s, t_end, dt_out_s)
        states = _sample_plan(plan, times)
        states[:, 2] = wrap_angle(states[:, 2])
        return PathSolution(
            reference=Reference(times_s=times, states=states), status=status, success=success,
            objective=j_ll, iterations=iters, solve_ms=1e3 * (time.perf_counter() - tic),
            solver_status=reason, warm_started=warm, n_components=n_used,
            pruned_bound_s=pruned, knot_states=plan.states.copy(),
            knot_controls=plan.controls.copy(), rti_residual=rti_residual)


def _dm_vec(x: ca.DM) -> np.ndarray:
    """A dense CasADi column as a 1-D array (the same values as ``np.asarray(x).ravel()``)."""
    return np.array(x.nonzeros(), dtype=float)


def _lam_max(cov: np.ndarray) -> np.ndarray:
    """Largest eigenvalue of a stack of symmetric 2x2 matrices (closed form)."""
    mean = 0.5 * (cov[..., 0, 0] + cov[..., 1, 1])
    half = 0.5 * (cov[..., 0, 0] - cov[..., 1, 1])
    return mean + np.hypot(half, cov[..., 0, 1])


def _out_times(t0: float, t_end: float, dt: float) -> np.ndarray:
    """``t0, t0 + dt, ...`` strictly before ``t_end`` (by more than 1e-9 s), then ``t_end``."""
    n = int(math.floor((t_end - t0) / dt + 1e-9))
    t = t0 + dt * np.arange(n + 1)
    t = t[t < t_end - 1e-9]
    return np.append(t, t_end)


def _via_path(start: np.ndarray, via: np.ndarray, goal: np.ndarray, horizon_s: float, n: int,
              v_max: float, omega_max: float) -> tuple[np.ndarray, np.ndarray]:
    """Two turn-then-drive legs, start to ``via`` then to ``goal``; intervals split by length.

    Knot poses (N+1, 3) and controls (N, 2) on the same grid as :func:`_turn_then_drive`,
    wheel-feasible; an initial guess only (the second leg starts where the first ended).
    """
    h = horizon_s / n
    l1 = float(np.hypot(*(via - start[:2])))
    l2 = float(np.hypot(*(goal - via)))
    n1 = min(max(round(n * l1 / max(l1 + l2, 1e-9)), 1), n - 1)
    xs1, us1 = _turn_then_drive(start, via, n1 * h, n1, v_max, omega_max)
    xs2, us2 = _turn_then_drive(xs1[-1], goal, (n - n1) * h, n - n1, v_max, omega_max)
    return np.vstack([xs1, xs2[1:]]), np.vstack([us1, us2])


def _turn_then_drive(start: np.ndarray, goal: np.ndarray, horizon_s: float, n: int,
                     v_max: float, omega_max: float) -> tuple[np.ndarray, np.ndarray]:
    """Knot poses (N+1, 3) and controls (N, 2): turn on the spot, then drive straight.

    The turn takes whole intervals, at half the top turn rate when the drive still fits
    (gentler for the tracker), otherwise as fast as needed; the drive runs at the constant
    speed that arrives at ``t0 + T``, capped at ``v_max`` (then it stops short of the goal).
    Each phase uses one wheel-rate pair the limits allow (turn: ``|omega| <= omega_max``,
    ``v = 0``; drive: ``v <= v_max``, ``omega = 0``), so the path is wheel-feasible.
    """
    h = horizon_s / n
    d = goal - start[:2]
    dist = float(np.hypot(*d))
    us = np.zeros((n, 2))
    if dist > 1e-9:
        dth = float(wrap_angle(math.atan2(d[1], d[0]) - start[2]))
        n_turn = n
        for rate in (0.5 * omega_max, omega_max):
            n_turn = min(n, math.ceil(abs(dth) / (rate * h) - 1e-9))
            if n_turn < n and dist <= v_max * (n - n_turn) * h:
                break
        if n_turn > 0:
            us[:n_turn, 1] = np.clip(dth / (n_turn * h), -omega_max, omega_max)
        if n_turn < n:
            us[n_turn:, 0] = min(v_max, dist / ((n - n_turn) * h))
    # Pure turns then a pure straight: the arcs reduce to cumulative sums.
    theta = start[2] + np.concatenate([[0.0], np.cumsum(us[:, 1] * h)])
    run = np.concatenate([[0.0], np.cumsum(us[:, 0] * h)])
    xs = np.column_stack([start[0] + run * math.cos(theta[-1]),
                          start[1] + run * math.sin(theta[-1]), theta])
    if dist > 1e-9 and np.hypot(*(xs[n, :2] - goal)) <= 1e-9 + 1e-9 * dist:
        xs[n, :2] = goal  # exact terminal position when it was reachable
    return xs, us
