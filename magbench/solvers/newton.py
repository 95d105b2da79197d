"""Gauss-Newton and Newton steps with an exact line search, for objectives that are quartics.

The TI objectives in moment form (ti_moments.MomentObjective) are sums of squares of quadratics
in the unknowns, so along any direction d, f(w + t d) is a quartic in t whose five coefficients
cost a few matrix-vector products. Each iteration takes a direction from a Cholesky solve
(the Gauss-Newton J^T J for the first `gauss_newton_steps`, then the exact Hessian, shifted just
enough to be positive definite where it is not: TI's valley is curved and the Hessian is
indefinite on the way along it) and moves to the minimum of that quartic over t > 0.

The TI residuals are not small next to their curvature, so Gauss-Newton needs the line search
and the exact Hessian at the end (measurements: docs/design-notes.md, 'Measurements behind the code's defaults').

Curved steps (accelerate=True, ti-sym): a straight step leaves a curved valley along its
tangent, and the line search then cuts it short; ti-sym's 25 unknowns took 50-200 such steps
along two weak directions (Hessian eigenvalues ~50 against up to 3e12). With the objective's
geodesic acceleration acc (Transtrum & Sethna 2012, 'Improvements to the Levenberg-Marquardt
algorithm', arXiv:1201.5885) the step follows w + t d + t^2/2 acc, along which f is a polynomial
of degree 8, minimised over t exactly as the quartic is. The path is trusted as far as its
second-order term stays below AVMAX of its first-order one, judged at the t of that minimum
(judged at t = 1, the test rejected the curve for the short steps, t ~ 0.05-0.5, of the early
and the Gauss-Newton iterations, which then crept along straight lines). Such a step lands off
the valley floor, where the exact Hessian is often indefinite; once one curved step has been
taken, those iterations step along Gauss-Newton instead of the shifted Hessian (before it, the
shifted Hessian picks the basin; measurements: docs/design-notes.md, 'Measurements behind the code's defaults').

Stopping: the Newton decrement 0.5 g^T H^-1 g (the decrease a full Newton step would still
give, H the exact, positive definite Hessian) falls to dtol |f|; or the line step no longer
lowers f (round-off), which counts as converged only if the decrement is already below
STALL_DTOL |f|.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from .callback import STOPPED, Monitor

AVMAX = 0.75  # largest |t^2/2 acc| / |t d| at the curved step's t (0.75: GSL multifit_nlinear's default avmax)
SHIFT_MAX = 1e16  # relative Hessian shift beyond which the direction is hopeless: failed
FLOOR = 1e-14  # of the starting cost: below it, f is round-off (a zero-residual problem)
STALL_DTOL = 1e-6  # when no step lowers f any more, converged if the decrement is this small


@dataclass
class NewtonInfo:
    status: str  # converged, not_converged (iteration limit) or failed (not finite / no descent)
    message: str
    iterations: int  # steps taken
    nfev: int  # evaluations of (f, g, H)
    decrement: float  # 0.5 g^T H^-1 g at the end (inf where H is not positive definite)


def _chol(M):
    """Upper Cholesky factor, or None when M is not positive definite (LAPACK directly: the
    scipy.linalg wrappers cost several times the factorisation of a 21 x 21 matrix)."""
    U, info = lapack.dpotrf(M, lower=0, clean=0)
    return U if info == 0 else None


def _cubic_roots(a: float, b: float, c: float, d: float) -> list[float]:
    """Real roots of a t^3 + b t^2 + c t + d (Cardano; np.roots costs 45 µs, this ~3 µs)."""
    if a == 0 or not math.isfinite(b / a):
        return [float(r.real) for r in np.roots([a, b, c, d]) if abs(r.imag) <= 1e-12 * (1 + abs(r))]
    b, c, d = b / a, c / a, d / a
    p, q = c - b * b / 3, 2 * b**3 / 27 - b * c / 3 + d
    disc = (q / 2) ** 2 + (p / 3) ** 3
    if disc >= 0:
        s = math.sqrt(disc)
        u = -q / 2 + s
        v = -q / 2 - s
        roots = [math.copysign(abs(u) ** (1 / 3), u) + math.copysign(abs(v) ** (1 / 3), v)]
    else:
        r = 2 * math.sqrt(-p / 3)
        phi = math.acos(max(-1.0, min(1.0, 3 * q / (p * r)))) / 3
        roots = [r * math.cos(phi - 2 * math.pi * k / 3) for k in range(3)]
    out = []
    for t in (t - b / 3 for t in roots):  # one Newton polish on the monic cubic
        dp = 3 * t * t + 2 * b * t + c
        out.append(t - (t**3 + b * t * t + c * t + d) / dp if dp else t)
    return out


def line_minimum(coeffs) -> float:
    """argmin over t > 0 of the quartic c4 t^4 + c3 t^3 + c2 t^2 + c1 t + c0 (c1 < 0: descent);
    1 when it has no positive stationary point (cannot happen for c4 > 0)."""
    c4, c3, c2, c1, _ = coeffs
    ts = [t for t in _cubic_roots(4 * c4, 3 * c3, 2 * c2, c1) if t > 0 and math.isfinite(t)]
    if not ts:
        return 1.0
    return min(ts, key=lambda t: (((c4 * t + c3) * t + c2) * t + c1) * t)


# The curved step's t is searched on a grid 2^(1/4) apart over [1/64, 64], then polished; a
# minimum at either end means the path is not to be trusted that far: the straight line then.
_T_GRID = np.geomspace(1 / 64, 64, 49)
_T_POWERS = np.vander(_T_GRID, 9)  # t^8 ... t^0
_POLISH_STEPS = 8


def curve_minimum(coeffs) -> float | None:
    """argmin over t in [1/64, 64] of the polynomial c8 t^8 + ... + c0 (the objective along a
    curved path, c1 < 0), or None when the grid minimum is at an end or not below c0. The grid
    minimum, polished: a minimum narrower than the grid's spacing (19 %) can be missed for
    another one, still a decrease (np.roots would cost ~30 µs a step, this ~5 µs)."""
    vals = _T_POWERS @ coeffs
    j = int(vals.argmin())
    if j == 0 or j == len(_T_GRID) - 1 or not vals[j] < coeffs[-1]:
        return None
    # Newton on p'(t) = 0 from the grid point, kept inside its neighbours (which bracket a
    # local minimum); the polished t is kept only if p is no higher there.
    lo, hi, t = _T_GRID[j - 1], _T_GRID[j + 1], float(_T_GRID[j])
    best, f_best = t, float(vals[j])
    for _ in range(_POLISH_STEPS):
        f = d1 = d2 = 0.0  # p, p' and p''/2 at t by Horner's scheme
        for x in coeffs:
            d2 = d2 * t + d1
            d1 = d1 * t + f
            f = f * t + x
        if f <= f_best:
            best, f_best = t, f
        if not d2 > 0:
            break
        step = d1 / (2 * d2)
        if not lo < t - step < hi or abs(step) <= 1e-12 * t:
            break
        t -= step
    return best


def minimize(objective, w0: np.ndarray, *, max_iter: int = 300, dtol: float = 1e-12,
             gauss_newton_steps: int = 0, accelerate: bool = False,
             monitor: Monitor | None = None) -> tuple[np.ndarray, NewtonInfo]:
    """Minimise a quartic objective from w0.

    objective.derivatives(w, gauss_newton=False) -> (f, g, H) with H the exact Hessian (or
    J^T J); objective.along(w, d) -> the coefficients (c4, c3, c2, c1, c0) of f(w + t d).
    max_iter: iterations; dtol: stop when the Newton decrement is below dtol |f| (1e-12: the TI
    costs carry round-off of ~1e-12 relative at the minimum, so this is the minimum at working
    precision; test_ti_model has the measurement);
    gauss_newton_steps: first take up to this many steps along the Gauss-Newton direction (same
    line search), whose convex model picks the basin differently from the exact Hessian's;
    accelerate: step along the curved path w + t d + t^2/2 acc with the objective's geodesic
    acceleration acc (objective.acceleration(w, d), or None; objective.along(w, d, acc) -> the
    degree-8 coefficients) when, at the t of its minimum, |t^2/2 acc| <= AVMAX |t d|, along the
    straight line otherwise or when the curve gives no decrease; and, after the first curved
    step, where the Hessian is indefinite, along Gauss-Newton (objective.derivatives(w,
    gauss_newton=True)). monitor: called with (w, f) at w0 and after every step (solvers.callback);
    when it asks to stop, the iterate is returned, not_converged.
    """
    w = np.asarray(w0, dtype=float).copy()
    m = len(w)
    eye = np.eye(m)
    gn = gauss_newton_steps > 0
    f, g, H = objective.derivatives(w, gauss_newton=gn)
    f0 = abs(f)
    steps, nfev, dec = 0, 1, np.inf
    curved = False  # a curved step has been taken: the iterate is in the valley
    monitor = monitor or Monitor()
    if monitor(w, f):
        return w, NewtonInfo("not_converged", STOPPED, steps, nfev, dec)
    while True:
        if not (math.isfinite(f) and math.isfinite(float(g @ g))):  # a non-finite H fails below
            return w, NewtonInfo("failed", "the objective is not finite", steps, nfev, dec)
        # The floor keeps a zero-residual problem (f -> 0 with the decrement) from never stopping.
        floor = max(abs(f), FLOOR * f0)
        U, shift = _chol(H), 0.0
        if U is None and curved:  # back to the valley floor: Gauss-Newton (see the module notes)
            U, shift = _chol(objective.derivatives(w, gauss_newton=True)[2]), np.inf
        if U is None:
            shift, mu = 0.0, max(abs(np.trace(H)) / m, 1e-300)
        while U is None:  # indefinite: the smallest shift (a factor 4 apart) that makes it definite
            shift = max(4 * shift, 1e-8)
            if shift > SHIFT_MAX:
                return w, NewtonInfo("failed", "no positive definite shift of the Hessian", steps, nfev, dec)
            U = _chol(H + (shift * mu) * eye)
        d = -lapack.dpotrs(U, g, lower=0)[0]
        dec = -0.5 * float(g @ d) if shift == 0 else np.inf
        if gn and (steps >= gauss_newton_steps or dec <= dtol * floor):  # on to the exact Hessian
            gn = False
            f, g, H = objective.derivatives(w)
            nfev += 1
            continue
        if dec <= dtol * floor:
            return w, NewtonInfo("converged", f"Newton decrement {dec:.2g} <= {dtol:g} |f|", steps, nfev, dec)
        if steps == max_iter:
            return w, NewtonInfo("not_converged", f"iteration limit {max_iter} reached, Newton decrement {dec:.2g}",
                                 steps, nfev, dec)
        w_new = None
        if accelerate and not gn:
            acc = objective.acceleration(w, d)
            if acc is not None:
                t = curve_minimum(objective.along(w, d, acc))
                # The path is trusted where, at the t taken, its second-order term is at most
                # AVMAX of its first-order one: |t^2/2 acc| <= AVMAX |t d|.
                if t is not None and t * t * float(acc @ acc) > (2 * AVMAX) ** 2 * float(d @ d):
                    t = None
                if t is not None:
                    w_new = w + t * d + (0.5 * t * t) * acc
                    f_new, g_new, H_new = objective.derivatives(w_new)
                    nfev += 1
                    if f_new < f:
                        curved = True
                    else:
                        w_new = None
        if w_new is None:  # the straight line
            w_new = w + line_minimum(objective.along(w, d)) * d
            f_new, g_new, H_new = objective.derivatives(w_new, gauss_newton=gn)
            nfev += 1
        if not f_new < f:
            if gn:  # the Gauss-Newton phase is over
                gn = False
                f, g, H = objective.derivatives(w)
                nfev += 1
                continue
            ok = dec <= STALL_DTOL * floor  # no decrease left at working precision: stop here
            return w, NewtonInfo("converged" if ok else "failed",
                                 f"no decrease along the Newton direction; Newton decrement {dec:.2g}", steps, nfev,
                                 dec)
        w, f, g, H = w_new, f_new, g_new, H_new
        steps += 1
        if monitor(w, f):
            return w, NewtonInfo("not_converged", STOPPED, steps, nfev, dec)
