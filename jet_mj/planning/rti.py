r"""Real-time iterations (Diehl, Bock and Schloeder, 2005) for the path NLP.

A path OCP re-solved every ``dt`` differs little from the last one: the start
moved by one step along the plan and the belief by one update. A real-time
iteration (RTI) takes one (or a few) full SQP steps from the shifted previous
primal and dual solution instead of a converged interior-point solve.

One step
--------
At the iterate ``w`` with multipliers ``lambda``, with ``J = dg/dw`` and ``H``
the Hessian of the Lagrangian ``f + lambda_g' g + lambda_x' w``, the QP

    min_dw  1/2 dw' H dw + grad f' dw
    s.t.    lbg <= g + J dw <= ubg,   lbx <= w + dw <= ubx

is condensed: the dynamics rows ``D`` (``x_{k+1} = arc(x_k, u_k)``) are
solved for the free states ``S`` (all knots but the fixed start),

    dw_S = M_S du + m_S,   M_S = -J_DS^-1 J_DU,   m_S = -J_DS^-1 (g_D + J_D0 d_0),

with ``J_DS`` unit lower triangular (stage ``k``'s rows hold ``x_{k+1}``
with an identity), and ``u`` the wheel rates and terminal slacks, 2 N + 4
variables instead of 5 N + 7. The reduced Hessian ``M' H M`` is convexified
by clipping its eigenvalues at ``margin`` (the exact Hessian is indefinite
where ``J_LL`` is not concave, and a QP needs it positive definite); the
states' bounds and the other rows (speed sign, keep-out discs, limits,
terminal) become dense rows of the condensed QP, solved by qpOASES (dense
active set). The dynamics multipliers follow from stationarity in the
states, ``J_DS' lambda_D = -(grad f + H dw + J_OS' lambda_O + lambda_xS)``,
one triangular solve, so the next step's Hessian has its curvature terms.

Stopping and acceptance
-----------------------
After each step the KKT residual is evaluated at the new iterate: primal
infeasibility (the worst bound or constraint violation, metres or radians) and
stationarity ``|grad f + J' lambda_g + lambda_x|_inf`` (over the free
variables; the fixed start's multipliers take up the rest, as in IPOPT).
The iterations stop once both are below the caller's thresholds, after at
most ``iterations`` steps; the caller keeps the result when they are, and
otherwise solves the call with IPOPT from the same warm start.

The QP solver hot-starts from its own previous call's active set, so each
:class:`RealTimeIteration` belongs to one robot's optimiser (its plans then
depend on its own calls only), and a QP that fails replaces the solver, whose
state a failure leaves broken.
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Iterator
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.linalg import solve_triangular
from threadpoolctl import threadpool_limits

__all__ = ["BufferCall", "RealTimeIteration", "RtiStep"]


class BufferCall:
    """A CasADi function called on NumPy buffers (no DM conversions, tens of microseconds).

    Inputs and outputs are the functions' nonzeros, column-major for dense matrices.
    """

    def __init__(self, fn: ca.Function) -> None:
        self.fn = fn
        self._buf, self._eval = fn.buffer()
        self.args = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self.res = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        for i, a in enumerate(self.args):
            self._buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            self._buf.set_res(i, memoryview(r))

    def __call__(self, *args: np.ndarray | float) -> list[np.ndarray]:
        for dst, src in zip(self.args, args, strict=True):
            dst[...] = src
        self._eval()
        return self.res

    def stats(self) -> dict:
        """The function's statistics of the last call."""
        return self._buf.stats()


def _dense(fn: ca.Function, out: int) -> tuple[tuple[int, int], np.ndarray, np.ndarray]:
    """Shape and (row, column) of each nonzero of ``fn``'s output ``out``."""
    sp = fn.sparsity_out(out)
    rows, cols = sp.get_triplet()
    return sp.shape, np.array(rows, dtype=int), np.array(cols, dtype=int)


@dataclass(frozen=True)
class RtiStep:
    """The result of :meth:`RealTimeIteration.step`.

    Attributes
    ----------
    w, lam_x, lam_g : the new iterate and its multipliers (CasADi's signs: the
        Lagrangian is ``f + lam_g' g + lam_x' w``).
    f : objective at ``w``.
    primal : worst violation of a bound or constraint at ``w``.
    dual : ``|grad f + J' lam_g + lam_x|_inf`` over the variables that are not fixed.
    qp_ok : every QP of the step solved.
    iterations : SQP steps taken.
    """

    w: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    f: float
    primal: float
    dual: float
    qp_ok: bool
    iterations: int


_BLAS_LIMITED = False


class _Discard(io.TextIOBase):
    def write(self, text: str) -> int:
        return len(text)


@contextlib.contextmanager
def _quiet_casadi() -> Iterator[None]:
    """Discard what CasADi's plugins print meanwhile (CasADi routes it to ``sys.stdout``).

    qpOASES prints its licence on construction and its failures (an infeasible QP,
    which the caller handles by falling back) whatever its ``printLevel``.
    """
    null = _Discard()
    with contextlib.redirect_stdout(null), contextlib.redirect_stderr(null):
        yield


def single_threaded_blas() -> None:
    """Run NumPy's BLAS on one thread in this process (once).

    Every matrix here is at most about 120 x 120: OpenBLAS's threads cost more than
    they save (an ``eigh`` of 44 x 44 takes 0.13 ms on one thread and 4 to 6 ms with two
    threads on a 2-core machine that also runs MuJoCo and IPOPT).
    """
    global _BLAS_LIMITED
    if not _BLAS_LIMITED:
        threadpool_limits(limits=1, user_api="blas")
        _BLAS_LIMITED = True


class RealTimeIteration:
    """Condensed full SQP steps on an NLP whose dynamics rows give the states.

    Parameters
    ----------
    jac_fg : ``(w, p) -> (f, grad f, g, dg/dw)``.
    hess_lag : ``(w, p, lam_f, lam_g) -> `` the upper triangle of the Lagrangian's Hessian.
    fixed : indices of the variables fixed by their bounds (the start pose).
    states : indices of the free states, in the order of ``dynamics``' rows.
    dynamics : rows of ``g`` that define ``states`` (one per state, equalities).
    lbg, ubg : bounds of ``g``.
    margin : smallest eigenvalue of the convexified reduced Hessian.
    """

    def __init__(self, jac_fg: ca.Function, hess_lag: ca.Function, *, fixed: np.ndarray,
                 states: np.ndarray, dynamics: np.ndarray, lbg: np.ndarray, ubg: np.ndarray,
                 margin: float) -> None:
        single_threaded_blas()
        self._jac_fg, self._hess = BufferCall(jac_fg), BufferCall(hess_lag)
        self._jac_sp = _dense(jac_fg, 3)
        self._hess_sp = _dense(hess_lag, 0)
        nw = jac_fg.size1_in(0)
        ng = lbg.size
        self._fixed = np.asarray(fixed, dtype=int)
        self._s = np.asarray(states, dtype=int)
        self._d = np.asarray(dynamics, dtype=int)
        taken = np.zeros(nw, dtype=bool)
        taken[self._fixed] = taken[self._s] = True
        self._u = np.flatnonzero(~taken)
        other = np.ones(ng, dtype=bool)
        other[self._d] = False
        self._o = np.flatnonzero(other)
        self._lbg, self._ubg = lbg, ubg
        self._margin = margin
        self._free = np.ones(nw, dtype=bool)
        self._free[self._fixed] = False
        self._qp_shape = (self._u.size, self._o.size + self._s.size)
        self._new_qp()

    def _new_qp(self) -> None:
        """A fresh QP solver: qpOASES hot-starts every call from the last one's active set,
        and after a failure from a broken one, so a failure starts over."""
        nu, na = self._qp_shape
        with _quiet_casadi():  # the solver object is made with the call buffer
            qp = ca.conic("path_rti_qp", "qpoases",
                          {"h": ca.Sparsity.dense(nu, nu), "a": ca.Sparsity.dense(na, nu)},
                          {"printLevel": "none", "error_on_fail": False})
            self._qp = BufferCall(qp)
        self._qp_in = {k: qp.index_in(k) for k in ("h", "g", "a", "lba", "uba", "lbx", "ubx")}
        self._qp_out = {k: qp.index_out(k) for k in ("x", "lam_a", "lam_x")}

    def step(self, w: np.ndarray, lam_x: np.ndarray, lam_g: np.ndarray, par: np.ndarray,
             lbx: np.ndarray, ubx: np.ndarray, iterations: int, *, primal_tol: float = 0.0,
             dual_tol: float = 0.0) -> RtiStep:
        """Full SQP steps from ``(w, lam_x, lam_g)``: at most ``iterations``, fewer once the
        KKT residual is at most ``primal_tol`` and ``dual_tol`` (0: always ``iterations``)."""
        w = np.clip(np.asarray(w, dtype=float), lbx, ubx)
        lam_x, lam_g = np.asarray(lam_x, dtype=float), np.asarray(lam_g, dtype=float)
        f, grad, g, jac = self._eval(w, par)
        qp_ok, done = True, 0
        while done < iterations:
            w, lam_x, lam_g, ok = self._sqp_step(w, lam_g, par, lbx, ubx, grad, g, jac)
            qp_ok &= ok
            done += 1
            f, grad, g, jac = self._eval(w, par)
            lam_x, primal, dual = self._residual(w, lam_x, lam_g, lbx, ubx, grad, g, jac)
            if qp_ok and primal <= primal_tol and dual <= dual_tol:
                break
        if done == 0:
            lam_x, primal, dual = self._residual(w, lam_x, lam_g, lbx, ubx, grad, g, jac)
        return RtiStep(w=w, lam_x=lam_x, lam_g=lam_g, f=f, primal=primal, dual=dual,
                       qp_ok=qp_ok, iterations=done)

    def _residual(self, w, lam_x, lam_g, lbx, ubx, grad, g, jac):
        """``lam_x`` with the fixed variables' entries, and the primal and dual residuals."""
        # The fixed variables' multipliers are free: they absorb their stationarity rows.
        r = grad + jac.T @ lam_g
        lam_x = lam_x.copy()
        lam_x[self._fixed] = -r[self._fixed]
        dual = float(np.abs((r + lam_x)[self._free]).max()) if w.size else 0.0
        primal = float(max(0.0, (lbx - w).max(), (w - ubx).max(), (self._lbg - g).max(),
                           (g - self._ubg).max()))
        if not (np.isfinite(w).all() and np.isfinite(g).all() and np.isfinite(dual)):
            primal = dual = float("inf")
        return lam_x, primal, dual

    def _eval(self, w: np.ndarray, par: np.ndarray):
        f, grad, g, nz = self._jac_fg(w, par)
        shape, rows, cols = self._jac_sp
        jac = np.zeros(shape)
        jac[rows, cols] = nz
        return float(f[0]), grad.copy(), g.copy(), jac

    def _hessian(self, w: np.ndarray, par: np.ndarray, lam_g: np.ndarray) -> np.ndarray:
        (nz,) = self._hess(w, par, 1.0, lam_g)
        shape, rows, cols = self._hess_sp
        h = np.zeros(shape)
        h[rows, cols] = nz
        h[cols, rows] = nz  # the upper triangle mirrored
        return h

    def _solve_qp(self, **kw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
        args = [np.zeros(a.size) for a in self._qp.args]
        for name, value in kw.items():
            args[self._qp_in[name]] = np.asarray(value).ravel(order="F")
        with _quiet_casadi():
            res = self._qp(*args)
        ok = bool(self._qp.stats().get("success", False))
        out = tuple(res[self._qp_out[k]].copy() for k in ("x", "lam_a", "lam_x"))
        if not ok:
            self._new_qp()
        return (*out, ok)

    def _convexified(self, h: np.ndarray) -> np.ndarray:
        """``h`` with its eigenvalues clipped at ``margin`` (on the episodes' problems the
        condensed Hessian is never positive definite to that margin, so no cheaper test
        comes first)."""
        evals, evecs = np.linalg.eigh(h)
        return (evecs * np.maximum(evals, self._margin)) @ evecs.T

    def _sqp_step(self, w, lam_g, par, lbx, ubx, grad, g, jac):
        s, u, d, o, fx = self._s, self._u, self._d, self._o, self._fixed
        h = self._hessian(w, par, lam_g)
        # Far mixture terms leave entries near underflow: no curvature, and subnormal
        # arithmetic is slow on most CPUs.
        h[np.abs(h) < 1e-150] = 0.0
        j_ds = jac[np.ix_(d, s)]
        d0 = lbx[fx] - w[fx]  # zero after the clip; kept for exactness
        rhs = np.column_stack([jac[np.ix_(d, u)], g[d] + jac[np.ix_(d, fx)] @ d0])
        sol = -solve_triangular(j_ds, rhs, lower=True, unit_diagonal=True, check_finite=False)
        nw, nu = w.size, u.size
        mat = np.zeros((nw, nu))
        mat[u, np.arange(nu)] = 1.0
        mat[s] = sol[:, :nu]
        off = np.zeros(nw)
        off[fx] = d0
        off[s] = sol[:, nu]
        hm = h @ mat
        h_red = mat.T @ hm
        g_red = mat.T @ (grad + h @ off)
        h_red = self._convexified(0.5 * (h_red + h_red.T))
        j_o = jac[o]
        a = np.vstack([j_o @ mat, mat[s]])
        base = np.concatenate([g[o] + j_o @ off, w[s] + off[s]])
        lba = np.concatenate([self._lbg[o], lbx[s]]) - base
        uba = np.concatenate([self._ubg[o], ubx[s]]) - base
        du, lam_a, lam_xu, ok = self._solve_qp(h=h_red, g=g_red, a=a, lba=lba, uba=uba,
                                                lbx=lbx[u] - w[u], ubx=ubx[u] - w[u])
        dw = mat @ du + off
        lam_xn = np.zeros(nw)
        lam_xn[u] = lam_xu
        lam_xn[s] = lam_a[o.size:]
        lam_gn = np.zeros_like(lam_g)
        lam_gn[o] = lam_a[:o.size]
        # Dynamics multipliers from stationarity in the free states.
        r = grad + h @ dw + j_o.T @ lam_gn[o] + lam_xn
        lam_gn[d] = -solve_triangular(j_ds, r[s], lower=True, unit_diagonal=True, trans="T",
                                      check_finite=False)
        return w + dw, lam_xn, lam_gn, ok
