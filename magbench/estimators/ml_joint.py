"""ml-joint: maximum likelihood over the whole measurement model of the turned array.

Unknowns (magbench/models/full_model.py): every sensor's A_k and o_k, the field at the array as a
Taylor series to `field_order` (b0 with |b0| fixed, the gradient, and higher orders), and, per
sample, the attitude (3 numbers, started at the recorded or nominal attitudes, or at attitudes
from the readings). With Gaussian reading noise of equal variance on every axis the maximum
likelihood is the least squares of the readings m_ki against the model.

Start from the readings (option start; the paper's protocol turns the array without an IMU):
a TI calibration (ti-newton), refined so that the rotation invariants of the pair (b, G) stay
constant (I1, u.G u and |G u|, u = b/|b|: I1 alone leaves T13, E13 off along directions that
bias G by tens of nT/m on the paper's three turns); then per sample the attitude that turns the
body-frame vectors b_i and G_i b_i (centre field and calibrated tensor, both rotating with the
body) onto those of sample 0, Wahba's problem with b exact (Rotation.align_vectors). The world
frame is sample 0's body frame; the gradient starts at the mean of R_i G_i R_i^T (from zero, the
first step cannot tell a sample's turn about b0 and may flip it). No gyro is used. Measured:
docs/design-notes.md, 'ml-joint without attitudes'.

About 3N + 71 unknowns on the cross (third-order field; 3N + 12K + 23 for K sensors): the
solver is a block Levenberg-Marquardt. Each iteration forms, in one pass over chunks of CHUNK
samples, the normal equations from the Jacobian's nonzero blocks (full_model.normal_equations: a
71 x 71 global block on the cross, per sample a 3 x 3 attitude block and their coupling) and
eliminates the attitude blocks by their Schur complements (3 x 3 inverses, O(N)); it solves the
71 x 71 damped reduced system and back-substitutes the attitudes with Jacobian-free products
(docs/design-notes.md, 'ml-joint: one pass per linearisation'). The iteration loop, its damping
rule and the step's geodesic acceleration (its second-order correction along the step, from two
more model evaluations: 7 iterations instead of 8-22 here) are in solvers/block_lm.py. Nothing
is dense in N; only the model's second derivative along the step is differenced. The per-sample
pieces (the model, its Jacobian blocks, the attitude blocks, Jg^T w) run in the compiled kernel
full_model.c where it builds (models/kernels.py; ~0.6x the numpy code's time), else in numpy. From
COARSE_MIN_SAMPLES = 5000 samples the fit starts from its own fit on every 10th sample (and that
one from every 100th, while a level keeps 500 samples): the passes over all samples are 3 instead
of 7, and the cold start's local minima (3 of 20 seeds at 10^4 random attitudes, 5 of 20 at
2·10^4) are avoided (docs/design-notes.md, 'ml-joint from coarse to fine').

Gauge, fixed explicitly: |b0| = F (option field_nT, else the mean of the data's scalar
reference, else the mean raw |B| of the reference sensor); the world frame by holding the first
sample's attitude at its start. (In a uniform field the body frame is also free: the damping
keeps the steps orthogonal to it, and T13 ... E24 do not depend on it.)

Any rigid array (issue 26; `any_geometry`): K sensors at the data's body positions p_k, the
same model and the same gauge: |b0| = F, held first attitude; the reference sensor (whose raw
|B| gives F without a scalar reference) is sensor 1. The unknowns are 12 K + 2 + the field's
coefficients (383 for the 30-sensor grid). The field's Taylor order: on the paper's cross the
option field_order as before; on any other array the highest order <= field_order whose field
the sensors' world positions resolve, full_model.resolvable_order: the design of b0 and every
coefficient to that order at the points R_i p_k the sensors visit (the start's attitudes) has
full column rank (singular values, columns scaled, above 1e-6 of the largest). A turned array
sweeps its sensors over a shell, so this is 3 for every array of DESIGN26.md under the paper's
three turns, even one turn; a static array would be held to what its K positions give (order 1
for the tetrahedron). A necessary condition: the fit's identifiability gives the whole model's
rank. The start from the readings (ti-newton's T13..E24) is cross-only: elsewhere ml-joint needs
recorded attitudes as its start (EstimatorInputError otherwise).

On the cross the result carries T13, E13, T24, E24 (from A_k, o_k) and every sensor's
calibration; off the cross params=None and the K absolute calibrations (M_k = A_k^-1, o_k, one
common frame, whose relative view is models.array_calibration.relative_view). Two tensors:
tensor(data), from the calibrated fields of any data (on the cross first-order differences of
the four, without the reference sensors' own errors, but with the differences' truncation:
1.3 nT/m in dipole.yaml even for perfect sensors; elsewhere the least-squares gradient at the
positions, geometry.gradient_operator), and fitted_tensor, the model's R_i^T G R_i at the
centre on the fitted data (the maximum-likelihood estimate, free of truncation).
"""

from __future__ import annotations

import numpy as np

from ..analysis.crlb import schur_identifiability
from ..analysis.streams import stream_offset
from ..models import full_model as fm, kernels
from ..models.geometry import is_cross
from ..models.kinematics import is_continuous
from ..models.tensor import RelativeCalibration, array_tensor, invariants
from ..models.ti_model import SCALES, gauge_rows
from ..solvers import block_lm
from ..solvers.block_lm import ReducedSystem
from .base import (
    CalibrationResult,
    Estimator,
    EstimatorInputError,
    Identifiability,
    SensorCalibration,
    StreamOffset,
    baselines,
)
from .options import FIELD_NT, FTOL, MAX_ITER, MAX_TIME_OFFSET_S, TIME_OFFSET, Option
from .ti_newton import TINewton

ATTITUDES = ("estimate", "fixed")
STARTS = ("auto", "attitudes", "readings")
TRIAD_RTOL = 1e-9  # |b x c| below this x |b| |c|: c is parallel to b (the secondary vector says nothing)
PINV_RTOL = 1e-12  # undamped attitude blocks: eigenvalues below this x the largest are null (round-off ~1e-16)
CHUNK = 1024  # samples per block of the Jacobian (docs/design-notes.md, "ml-joint: one pass per linearisation")
CHUNK_TAIL = 0.25  # a last block below this x CHUNK joins the one before (its own pass cost ~14 % at N = 1080)
# The world frame's gauge is the held first attitude: turning the field and every other attitude
# by one rotation changes only sample 0's readings, a direction of one sample's curvature along
# which the iteration's tail contracts ~N times slower (design-notes, 'The world-rotation gauge
# step'). From this many samples each candidate step is moved along that orbit to the
# rotation that best fits sample 0 (at 10^4 samples it saves no iteration; at 10^6, four).
GAUGE_MIN_SAMPLES = 20_000
# From COARSE_MIN_SAMPLES samples the fit starts from the fit on every COARSE_STEP-th sample
# (recursively, while a level keeps COARSE_LEVEL_MIN samples), with the first damping WARM_LAM0
# (the damping's floor: Gauss-Newton) instead of block_lm.LAM0; the samples in between start
# with one Gauss-Newton step of their own attitude. The cold start is reliable to ~3000
# samples and the coarsest level has at least 500 (cold: no local minimum on 20 seeds at 500
# to 3000, 1 at 5000, 3 at 10^4; design-notes, 'ml-joint from coarse to fine'). Every
# committed ml-joint result has N <= 1080: a cold start.
COARSE_STEP, COARSE_LEVEL_MIN = 10, 500
COARSE_MIN_SAMPLES = COARSE_STEP * COARSE_LEVEL_MIN
WARM_LAM0 = block_lm.LAM_MIN


def chunks(n: int) -> list[slice]:
    """The blocks of samples of every chunked pass: CHUNK samples each, the last one longer by
    a remainder below CHUNK_TAIL x CHUNK (N = 1080: one block)."""
    starts = list(range(0, n, CHUNK))
    if len(starts) > 1 and n - starts[-1] < CHUNK_TAIL * CHUNK:
        starts.pop()
    return [slice(s, e) for s, e in zip(starts, starts[1:] + [n], strict=True)]


def _centre_and_tensor(m: np.ndarray, P: np.ndarray, cal: RelativeCalibration):
    """The body-frame field at the centre b (N, 3) nT, the mean of Mag1 and Mag3 mapped onto
    Mag1, and the calibrated tensor G (N, 3, 3) nT/m, from readings m (N, 4, 3) nT."""
    b = 0.5 * (m[:, 0] + m[:, 2] @ cal.T13.T + cal.E13)
    return b, array_tensor(m, P, cal)


class _PairInvariants:
    """Residuals (3N,) nT/m of the constancy of the pair (b, G)'s rotation invariants, I1 / ct,
    u.G u and |G u| (u = b/|b|), each about its mean over the samples (ct: the RMS C_T of the
    starting calibration, nT/m), as functions of w, the calibration x0 + scale (basis w); and
    their exact Jacobian. b and G are affine in the calibration, so their responses to each w_j
    are formed once (one evaluation per unknown) and the chain rule gives the Jacobian (2-point
    differences of the residuals cost one evaluation per unknown and Jacobian, ~0.17 s of the
    start on dipole.yaml)."""

    def __init__(self, m: np.ndarray, P: np.ndarray, x0: np.ndarray, scale: np.ndarray, basis: np.ndarray):
        self.calibration = lambda w: RelativeCalibration.from_vector(x0 + scale * (basis @ w))
        self.b0, self.G0 = _centre_and_tensor(m, P, self.calibration(np.zeros(basis.shape[1])))
        self.ct = float(np.sqrt(np.mean(np.sum(self.G0**2, axis=(1, 2)))))  # nT/m
        steps = [_centre_and_tensor(m, P, self.calibration(e)) for e in np.eye(basis.shape[1])]
        self.db = np.stack([b - self.b0 for b, _ in steps])  # (nw, N, 3): d b / d w_j
        self.dG = np.stack([G - self.G0 for _, G in steps])  # (nw, N, 3, 3)

    def _at(self, w):
        b = self.b0 + np.tensordot(w, self.db, axes=1)
        G = self.G0 + np.tensordot(w, self.dG, axes=1)
        nb = np.linalg.norm(b, axis=1, keepdims=True)
        u = b / nb
        Gu = np.einsum("nij,nj->ni", G, u)
        return G, nb, u, Gu, np.linalg.norm(Gu, axis=1)

    def residuals(self, w) -> np.ndarray:
        G, _, u, Gu, nGu = self._at(w)
        r = np.stack([invariants(G)[1] / self.ct, np.einsum("ni,ni->n", u, Gu), nGu], axis=1)
        return (r - r.mean(axis=0)).ravel()

    def jacobian(self, w) -> np.ndarray:
        """(3N, nw): I1 = ((tr G)^2 - tr(G G)) / 2 gives dI1 = tr G tr dG - tr(G dG);
        du = (I - u u^T) db / |b|; d(u.G u) = du.(G + G^T) u + u.dG u; d|G u| = Gu.(dG u + G du)/|G u|."""
        G, nb, u, Gu, nGu = self._at(w)
        db, dG = self.db, self.dG
        du = (db - np.einsum("jni,ni->jn", db, u)[:, :, None] * u) / nb  # (nw, N, 3)
        dI1 = (np.trace(G, axis1=1, axis2=2) * np.trace(dG, axis1=2, axis2=3)
               - np.einsum("nik,jnki->jn", G, dG))
        dGu = np.einsum("jnik,nk->jni", dG, u) + np.einsum("nik,jnk->jni", G, du)
        ds = np.einsum("jni,ni->jn", du, Gu) + np.einsum("ni,jni->jn", u, dGu)
        dn = np.einsum("ni,jni->jn", Gu, dGu) / nGu
        J = np.stack([dI1 / self.ct, ds, dn], axis=2)  # (nw, N, 3)
        J -= J.mean(axis=1, keepdims=True)
        return J.reshape(len(db), -1).T


def start_from_readings(data, d13: float, d24: float) -> tuple[np.ndarray, np.ndarray]:
    """A start for ml-joint from the readings alone: body-to-world attitudes R (N, 3, 3), the
    world frame being sample 0's body frame (R[0] the identity), and the world gradient
    (3, 3) nT/m, the mean of R_i G_i R_i^T.

    1. T13, E13, T24, E24 from ti-newton; 2. refined (MINPACK LM) so that I1, u.G u and |G u|
    stay constant, in the null space of TI's B_xy-split gauge (which G, with B_xy averaged,
    does not see); 3. per sample, the rotation taking u_i onto u_0 exactly and G_i b_i as close
    as it can onto G_0 b_0 (Wahba's problem, the primary vector of infinite weight: triad_to_first).
    d13, d24: the pair baselines (m).
    """
    from scipy.linalg import null_space
    from scipy.optimize import least_squares

    m, P = data.measurements, data.positions
    cal = TINewton().fit(data).params
    x0, scale = cal.as_vector(), SCALES[:24]  # T dimensionless, E in units of E_SCALE nT
    basis = null_space(gauge_rows(d13, d24, "bxy-split")[:, :24])
    pair = _PairInvariants(m, P, x0, scale, basis)
    sol = least_squares(pair.residuals, np.zeros(basis.shape[1]), jac=pair.jacobian, method="lm", x_scale="jac")
    b, G = _centre_and_tensor(m, P, pair.calibration(sol.x))
    R = triad_to_first(b, np.einsum("nij,nj->ni", G, b))
    return R, np.mean(R @ G @ np.swapaxes(R, 1, 2), axis=0)


def triad_to_first(b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Rotations R (N, 3, 3) with R_i b_i along b_0 exactly and R_i c_i as close as a turn about
    b_0 allows to c_0 (Wahba's problem with b of infinite weight, solved in closed form by the
    TRIAD frames T_i = [b_i, b_i x c_i, b_i x (b_i x c_i)] normalised: R_i = T_0 T_i^T; Shuster &
    Oh 1981, J. Guidance Control 4(1):70-77, doi:10.2514/3.19717). b, c (N, 3) in any one unit.
    Where c_i is (numerically) parallel to b_i, or zero, it says nothing: there, and for every
    sample when it is so at sample 0, Rotation.align_vectors with b alone (the smallest turn)."""
    from scipy.spatial.transform import Rotation

    t1 = b / np.linalg.norm(b, axis=1, keepdims=True)
    t2 = np.cross(t1, c)
    n2 = np.linalg.norm(t2, axis=1)
    ok = n2 > TRIAD_RTOL * np.linalg.norm(c, axis=1)
    t2 = np.divide(t2, n2[:, None], out=np.zeros_like(t2), where=ok[:, None])
    T = np.stack([t1, t2, np.cross(t1, t2)], axis=2)  # columns: the sample's frame
    R = T[0] @ np.swapaxes(T, 1, 2)
    for i in np.flatnonzero(~ok) if ok[0] else range(len(b)):
        R[i] = Rotation.align_vectors(t1[0], t1[i])[0].as_matrix()
    return R


class MLJoint(Estimator):
    """Joint maximum likelihood of all sensors, the field and the attitudes.

    result.extra['start'] says where the attitudes started. With time_offset, recorded attitudes
    of a continuous motion are compared with the fitted ones (kinematics.stream_offset;
    result.time_offsets): the attitudes are unknowns here, so a late attitude stream only moves the start, and τ is what
    the fit says of the recorder.
    """

    name = "ml-joint"
    any_geometry = True  # any rigid array that gives the gradient (issue 26)
    model_summary = 'full measurement model: every A_k, o_k, field to 3rd order, attitudes'
    algorithm = 'block Levenberg-Marquardt, geodesic acceleration'
    library = 'magbench (numpy/LAPACK)'
    uses = ('attitudes as a start (when recorded)', '‖B0‖ (scalar reference)')
    objective = ("ml-joint", "field_order", "attitudes", "field_nT")  # base.Objective: 0.5 sum (m - model)^2
    n_unknowns = fm.n_global(3)  # the cross's globals; each sample adds 3K readings and 3 attitude unknowns
    options = (Option("field_order", int, 3, "Taylor order of the field model (off the cross: at most; lowered to what "
                      "the sensors' positions resolve)", allowed=(1, 2, 3)),
               Option("attitudes", str, "estimate", "'estimate': unknowns, started as option start says; "
                      "'fixed': the data's recorded attitudes taken as exact", allowed=ATTITUDES),
               FIELD_NT.but(doc="‖b0‖ that fixes the scale; None: the mean of the data's scalar reference, else "
                            "the mean raw ‖B‖ of the reference sensor"),
               MAX_ITER.but(default=100, doc="Levenberg-Marquardt iterations before giving up (not_converged); "
                           "from 5000 samples also each coarse level's (one that reaches it gives the cold start)"),
               FTOL.but(doc="stop when the cost falls by less than this fraction, or when even the linear model "
                        "predicts less"),
               Option("acceleration", bool, True, "add the geodesic acceleration to each LM step from the cold start "
                      "(see ACCEL_H; a start from a coarser level takes plain steps)"),
               Option("start", str, "auto", "where the attitudes start: 'attitudes' the data's recorded ones (an "
                      "error without them), 'readings' from the readings alone (start_from_readings; needs "
                      "attitudes='estimate'), 'auto' the recorded ones where the data have them, else the readings",
                      allowed=STARTS),
               TIME_OFFSET.but(doc="report the offset τ between the recorded attitudes and the fitted ones (the "
                               "attitude stream's delay), where the stream is continuous"),
               MAX_TIME_OFFSET_S)

    @classmethod
    def uses_given(cls, options: dict) -> tuple[str, ...]:
        return cls.uses[1:] if options.get("start") == "readings" else cls.uses

    def __init__(self, field_order: int = 3, attitudes: str = "estimate", field_nT: float | None = None,
                 max_iter: int = 100, ftol: float = 1e-12, acceleration: bool = True, start: str = "auto",
                 time_offset: bool = True, max_time_offset_s: float = 0.2):
        self.field_order = field_order
        self.attitudes = attitudes
        self.field_nT = field_nT
        self.max_iter = max_iter
        self.ftol = ftol
        self.acceleration = acceleration
        self.start = start
        self.time_offset = time_offset
        self.max_time_offset_s = max_time_offset_s

    def _check_option_combination(self):
        if self.start == "readings" and self.attitudes == "fixed":
            raise ValueError("start='readings' needs attitudes='estimate' (attitudes from the readings are a start, "
                             "not exact)")

    def _prepare(self, data):
        """The start: attitudes (recorded, or from the readings), |b0|, b0, A = I, o = 0; and the
        compiled kernels, built here at the process's first fit (~1.4 s, then from the cache):
        the solver's construction, in build_s."""
        for name in ("full_model", "kinematics"):  # the fit's; the time-offset report's
            kernels.library(name)
        if self.start == "readings" or (self.start == "auto" and data.attitudes is None):
            if self.attitudes == "fixed":
                raise EstimatorInputError(f"{self.name}: attitudes='fixed' needs recorded attitudes "
                                          "(the data has none)")
            if not is_cross(data.positions):
                raise EstimatorInputError(
                    f"{self.name}: a start from the readings (start='readings', or data without attitudes) is "
                    f"cross-only (ti-newton's T13..E24); on this {data.n_sensors}-sensor array give recorded "
                    "attitudes (start='attitudes')")
            start, (R, G_world) = "readings", start_from_readings(data, *baselines(data, self.name))
        elif data.attitudes is None:
            raise EstimatorInputError(f"{self.name}: start='attitudes' needs recorded attitudes (the data has none)")
        else:
            start, R = "attitudes", data.attitudes.as_matrix()
        K = data.n_sensors
        order = self.field_order if is_cross(data.positions) else fm.resolvable_order(R, data.positions,
                                                                                       self.field_order)
        if order < 1:
            raise EstimatorInputError(f"{self.name}: the sensors' world positions do not resolve even the gradient "
                                      "(field design rank-deficient at order 1)")
        F = (self.field_nT if self.field_nT is not None else
             float(np.mean(data.scalar)) if data.scalar is not None else
             float(np.mean(np.linalg.norm(data.measurements[:, 0], axis=1))))
        b0 = np.einsum("nij,nj->i", R, data.measurements[:, 0]) / data.n_samples
        b0 *= F / np.linalg.norm(b0)
        A = np.repeat(np.eye(3)[None], K, axis=0)
        o = np.zeros((K, 3))
        coeffs = np.zeros(fm.n_field(order) - 2)
        if start == "readings":  # the gradient too (see the module docstring)
            coeffs[:5] = fm.project_tensors([G_world])
        return start, (A, o, b0, coeffs, R)

    def _solve(self, data, prepared, monitor):
        from scipy.spatial.transform import Rotation

        start, state = prepared
        local = self.attitudes == "estimate"
        K = data.n_sensors
        y = data.measurements.reshape(data.n_samples, 3 * K)
        P = data.positions

        state, lam0, coarse = self._coarse_to_fine(y, P, state, local)
        state, cost, r, it, nfev, status, message, last = self._minimize(
            y, P, state, local, lam0, monitor, acceleration=self.acceleration and not coarse)
        A, o, b0, coeffs, R = state
        offsets = None
        if self.time_offset and local and start == "attitudes" and is_continuous(data.attitudes):
            tau, tau_se = stream_offset(data.t, data.attitudes, Rotation.from_matrix(R), self.max_time_offset_s)
            offsets = (StreamOffset(tau, tau_se),)
        cal = RelativeCalibration.from_sensors(A, o) if is_cross(P) else None  # off the cross: the sensors
        sensors = tuple(SensorCalibration(np.linalg.inv(A[k]), o[k].copy()) for k in range(K))
        if last.get("state") is state and (not local or last["terms0"] is not None):
            # the last linearisation was at the answer (no step lowered the cost): its J^T J
            # and undamped Schur terms are the identifiability pass's, bit for bit
            ident = schur_identifiability(last["Hgg"], last["terms0"] if local else ())
        else:
            ident = self._identifiability(A, o, b0, coeffs, R, P, local, last.get("keep"),
                                          kernels.library("full_model"))
        G_model = fm.centre_gradient(coeffs, R)
        rms = float(np.sqrt(2 * cost / y.size))
        return CalibrationResult(
            estimator=self.name, params=cal, status=status, message=message,
            iterations=it, nfev=nfev, sensors=sensors, fitted_tensor=G_model, cost=cost,
            identifiability=Identifiability.of(ident), time_offsets=offsets,
            extra={"residual_rms_nT": rms, "b0_nT": b0.tolist(), "field_coeffs": coeffs.tolist(),
                   "field_order": fm._order_of(len(coeffs)), "start": start, "coarse_levels": coarse,
                   "kernel": kernels.status("full_model"),  # full_model.c or numpy; run.json lists every kernel
                   "attitudes": Rotation.from_matrix(R).as_quat(scalar_first=True)})

    def _minimize(self, y, P, state, local: bool, lam0: float, monitor=None, identify: bool = True,
                  acceleration: bool = True):
        """block_lm.minimize on readings y (n, 3K) nT from state: -> (state, cost, r, iterations,
        nfev, status, message, last), last the last linearisation's state, J^T J and undamped
        Schur terms (or None), from which the identifiability needs no pass of its own;
        identify=False (a coarse level): no undamped terms; acceleration: the option's, or False
        from a coarser level's answer (design-notes, 'ml-joint from coarse to fine')."""
        n, K = len(y), len(P)

        scratch = fm.Scratch()  # the chunks' work arrays, for every pass of this fit
        parts = chunks(n)
        lib = kernels.library("full_model")  # None: the numpy code

        def model(state):  # by blocks: the monomials of all samples at once were 64 MB at N = 10^5
            if lib is not None:  # the kernel keeps no per-sample temporaries: all samples at once
                return fm.Fused(lib, state[2], state[3]).readings(state[0], state[1], state[4], P).reshape(n, 3 * K)
            m, Rs = np.empty((n, 3 * K)), state[4]
            for ix in parts:
                m[ix] = fm.evaluate(*state[:4], Rs[ix], P, local=False, jacobians=False, scratch=scratch)[0]
            return m

        def cost_of(state):
            r = y - model(state)
            return 0.5 * float(np.sum(r * r)), r

        # the last linearisation: its state, Hgg, undamped Schur terms (or None) and per-sample
        # arrays (keep, refilled by the next one)
        last = {}

        def linearise(state, r, lam, likely_last):
            # a pass that is likely the last also forms the undamped Schur terms: then the
            # identifiability needs no pass of its own
            system, keep, terms0 = self._linearise(state, P, r, local, lam, last.get("keep"),
                                                   local and likely_last and identify, scratch, lib)
            last.update(state=state, Hgg=system.Hgg, terms0=terms0, keep=keep)
            return system

        def update(state, dg, dl, scale=1.0):
            return self._update(*state, dg, dl, scale, lib)

        def gauge(state):  # candidates only, not the acceleration's probes of the model
            return self._gauge_step(state, y[0], P)

        out = block_lm.minimize(
            state, y, model, cost_of, linearise, update, max_iter=self.max_iter, ftol=self.ftol,
            acceleration=acceleration, monitor=monitor,
            vector=lambda st: np.concatenate([np.ravel(v) for v in st]),
            refine=gauge if local and n >= GAUGE_MIN_SAMPLES else None, lam0=lam0)
        return (*out, last)

    def _coarse_to_fine(self, y, P, state, local: bool):
        """The start of a fit on n >= COARSE_MIN_SAMPLES samples: the fit on every COARSE_STEP-th
        sample (itself started the same way, down to the coarsest level of at least
        COARSE_LEVEL_MIN samples), its attitudes at its samples and, with attitudes estimated,
        one Gauss-Newton step of each other sample's own attitude (_refine_attitudes); then the
        first damping WARM_LAM0 and plain LM steps (no geodesic acceleration). Sample 0 is in
        every level, so every level has the same world frame. -> (state, lam0, [(samples,
        iterations) per coarse level]); the cold start (state, LAM0, []) below
        COARSE_MIN_SAMPLES or when a coarse level does not converge (docs/design-notes.md,
        'ml-joint from coarse to fine')."""
        n = len(y)
        if n < COARSE_MIN_SAMPLES:
            return state, block_lm.LAM0, []
        steps = [COARSE_STEP]
        while n // (steps[-1] * COARSE_STEP) >= COARSE_LEVEL_MIN:
            steps.append(steps[-1] * COARSE_STEP)
        A, o, b0, coeffs, R = state
        fitted, levels = None, []
        for step in reversed(steps):  # the coarsest first
            yj, Rj = np.ascontiguousarray(y[::step]), R[::step].copy()
            if fitted is None:
                start, lam0 = (A, o, b0, coeffs, Rj), block_lm.LAM0
            else:
                Rj[::COARSE_STEP] = fitted[4]
                start, lam0 = self._refine_attitudes((*fitted[:4], Rj), yj, P, local), WARM_LAM0
            fitted, _, _, it, _, status, *_ = self._minimize(yj, P, start, local, lam0, identify=False,
                                                             acceleration=self.acceleration and fitted is None)
            if status != "converged":
                return state, block_lm.LAM0, []
            levels.append((len(yj), it))
        R = R.copy()
        R[::COARSE_STEP] = fitted[4]
        return self._refine_attitudes((*fitted[:4], R), y, P, local), WARM_LAM0, levels

    @staticmethod
    def _refine_attitudes(state, y, P, local: bool):
        """Every attitude but the held first moved by one Gauss-Newton step in its own 3 unknowns,
        the globals held: a finer level's samples between the coarser level's are still at their
        start. Undamped but for a ridge of PINV_RTOL x the block's trace (in a uniform field the
        turn about B is invisible: that direction is left alone, as a pseudo-inverse would): at
        10^5 samples a damping of 1e-3 x the diagonal left the start 0.22 of the cost above the
        minimum, against 1.2e-3 without. y (n, 3K) nT."""

        if not local:
            return state
        A, o, b0, coeffs, R = state
        n, K = len(R), len(P)
        turn = np.empty((n, 3))
        for ix in chunks(n):
            m, _, _, L = fm.evaluate_pieces(A, o, b0, coeffs, R[ix], P, local=True, field=False)
            J = L.reshape(-1, 3 * K, 3)
            H = np.swapaxes(J, 1, 2) @ J
            H += (PINV_RTOL * np.einsum("nii->n", H))[:, None, None] * np.eye(3)
            g = np.einsum("nra,nr->na", J, y[ix] - m.reshape(-1, 3 * K))
            turn[ix] = (block_lm.cholesky_inverse3(H)[1] @ g[:, :, None])[:, :, 0]
        turn[0] = 0.0
        return A, o, b0, coeffs, fm.turn(R, turn, kernels.library("full_model"))

    @staticmethod
    def _linearise(state, P, r, local, lam: float, keep=None, undamped: bool = False, scratch=None, lib=None):
        """The ReducedSystem at the current point, in one pass over chunks of CHUNK samples:
        full_model's Jacobian blocks of a chunk give its share of J^T J, J^T r, the attitude
        blocks and, for the damping lam the solver tries first, the Schur complement's terms;
        then they are dropped (no N x 3K x ng or N x 3 x ng array). Kept per sample: the
        body-frame fields u and the attitude Jacobians Jl, from which Jg dg, Jg^T w and Jl^T w
        (the back-substitution and the acceleration's right-hand side) cost one model
        evaluation each. r (n, 3K) nT, the residuals there. The first attitude is held (the
        world frame's gauge). keep: the previous call's per-sample arrays, refilled (fresh
        ones cost page faults every iteration). undamped: also the Schur terms for lam = 0
        (the identifiability's). scratch: the chunks' work arrays (full_model.Scratch), reused by
        every pass. lib: the compiled kernel (full_model.Fused; with attitudes estimated), or None
        for the numpy code. Returns (system, keep, the undamped terms or None)."""
        A, o, b0, coeffs, R = state
        n, K = len(R), len(P)
        ng = fm.layout(K)[1] + 2 + len(coeffs)  # A, o (12 K), b0's tangent (2), the field coefficients
        if keep is None or keep[0].shape[0] != n:
            keep = (np.empty((n, K, 3)), np.empty((n, K, 3, 3)) if local else None,
                    np.empty((n, 3)) if local else None, np.empty((n, 3)) if local else None)
        u_all, L_all, Dl_all, gl_all = keep
        parts = chunks(n)  # the blocks of every pass below
        c = max(ix.stop - ix.start for ix in parts)
        buf = (np.empty((c, 3, 3)), np.empty((c, 3, ng)), np.empty((c, 3))) if local else None
        H = g = None
        fused = fm.Fused(lib, b0, coeffs) if lib is not None and local else None

        def blocks(ix):
            if fused is not None:
                u, F, L, Hll, Hlg, gl = fused.pieces(A, R[ix], P, r[ix], ix.start == 0,
                                                     tuple(x[:ix.stop - ix.start] for x in buf), scratch)
                h, gg, *_ = fm.normal_equations(u, F, None, r[ix].reshape(-1, K, 3), scratch=scratch)
                return u, F, L, (h, gg, Hll, Hlg, gl)
            _, u, F, L = fm.evaluate_pieces(A, o, b0, coeffs, R[ix], P, local=local, scratch=scratch)
            if L is not None and ix.start == 0:
                L[0] = 0.0
            out = tuple(x[:len(u)] for x in buf) if local else None
            return u, F, L, fm.normal_equations(u, F, L, r[ix].reshape(-1, K, 3), out=out, scratch=scratch)

        def schur_terms(Hll, Hlg, gl, Dl, lam):
            """inv = (Hll + lam D)^-1, Hlg^T inv Hlg and Hlg^T inv gl of a chunk: for lam > 0 as
            W^T W, W = C^-1 Hlg with inv = C^-T C^-1 (Cholesky; a symmetric rank-k product at
            half the cost of Hlg^T (inv Hlg)); lam = 0 (identifiability) with pseudo-inverses
            as C^T C (block_lm.pseudo_factor3): an attitude block may be singular (a uniform
            field: the turn about B)."""
            if lam > 0 and lib is not None:
                inv, W, c = fm.schur_pieces(lib, Hll, Hlg, gl, Dl, lam, scratch)
                W = W.reshape(-1, ng)
                return inv, W.T @ W, W.T @ c.reshape(-1)
            M = Hll + lam * np.einsum("na,ab->nab", Dl, np.eye(3))
            Ci, inv = block_lm.pseudo_factor3(M, PINV_RTOL) if lam == 0 else block_lm.cholesky_inverse3(M)
            W = np.matmul(Ci, Hlg, out=fm.work_array(scratch, "W", Hlg.shape)).reshape(-1, ng)
            return inv, W.T @ W, W.T @ (Ci @ gl[:, :, None]).reshape(-1)

        def schur(lam, Dl):
            inv, terms, bc = np.empty((n, 3, 3)), [], np.zeros(ng)
            for ix in parts:
                *_, (_, _, Hll, Hlg, gl) = blocks(ix)
                inv[ix], t, b = schur_terms(Hll, Hlg, gl, Dl[ix], lam)
                terms.append(t)
                bc += b
            return inv, terms, bc

        inv, terms, bc = (np.empty((n, 3, 3)), [], np.zeros(ng)) if local else (None, None, None)
        terms0 = [] if local and undamped else None
        for ix in parts:
            u, _, L, (h, gg, Hll, Hlg, gl) = blocks(ix)
            H, g = (h, gg) if H is None else (H + h, g + gg)
            u_all[ix] = u
            if local:
                L_all[ix], gl_all[ix] = L, gl
                Dl = np.einsum("naa->na", Hll)
                Dl_all[ix] = Dl
                D = np.where(Dl == 0, 1.0, Dl)  # as ReducedSystem's
                inv[ix], t, b = schur_terms(Hll, Hlg, gl, D, lam)
                terms.append(t)
                bc += b
                if terms0 is not None:
                    terms0.append(t if lam == 0 else schur_terms(Hll, Hlg, gl, D, 0.0)[1])
        first = (lam, (inv, terms, bc)) if local else None
        nc = len(coeffs)
        light = [slice(0, n)] if lib is not None else parts  # the kernel keeps no per-sample temporaries

        def jt(w):  # by chunks, as all the passes: the monomials of all samples were 64 MB at N = 10^5
            w = w.reshape(n, K, 3)
            return sum(fm.transpose_readings(A, b0, nc, R[ix], P, u_all[ix], w[ix], scratch, lib) for ix in light)

        def jg(dg):
            out = np.empty((n, K, 3))
            for ix in light:
                out[ix] = fm.global_product(A, b0, nc, R[ix], P, u_all[ix], dg, scratch, lib)
            return out.reshape(n, 3 * K)

        def lt(w):  # Jl^T w
            return np.matmul(w.reshape(n, 1, 3 * K), L_all.reshape(n, 3 * K, 3))[:, 0]

        def lmul(y):  # Jl y
            return np.matmul(L_all.reshape(n, 3 * K, 3), y[:, :, None])[:, :, 0]

        system = ReducedSystem(H, g, gl_all, Dl_all, schur=schur if local else None, jt=jt, lt=lt, lmul=lmul, jg=jg,
                               first=first)
        return system, keep, terms0

    @staticmethod
    def _update(A, o, b0, coeffs, R, dg, dl, scale: float = 1.0, lib=None):
        """The state moved by scale times the step (dg, dl); attitudes turn by rotation vectors
        (full_model.turn; lib: the compiled kernel or None)."""
        dg = scale * dg
        K = len(A)
        io, fld = fm.layout(K)
        A = A + dg[:io].reshape(K, 3, 3)
        o = o + dg[io:fld].reshape(K, 3)
        t = fm.tangent(b0)
        b = b0 + t.T @ dg[fld:fld + 2]
        b0 = b * (np.linalg.norm(b0) / np.linalg.norm(b))
        coeffs = coeffs + dg[fld + 2:]
        if dl is not None:
            R = fm.turn(R, scale * dl, lib)
        return A, o, b0, coeffs, R

    @staticmethod
    def _gauge_step(state, y0, P):
        """The state moved along the world frame's gauge orbit, the field turned by Q
        (full_model.rotate_field) and every attitude but the held first by R_i -> Q R_i, to the
        Q that best fits the first sample's readings y0 (3K,) nT: no other reading changes, so
        the cost does not rise. Q from least squares on its rotation vector (3 unknowns, 3K
        residuals; MINPACK's lm)."""
        from scipy.optimize import least_squares
        from scipy.spatial.transform import Rotation

        A, o, b0, coeffs, R = state

        def residual(w):
            b, c = fm.rotate_field(b0, coeffs, Rotation.from_rotvec(w).as_matrix())
            return y0 - fm.evaluate(A, o, b, c, R[:1], P, local=False, jacobians=False)[0][0]

        w = least_squares(residual, np.zeros(3), method="lm", xtol=1e-12, ftol=1e-12, gtol=1e-12).x
        Q = Rotation.from_rotvec(w).as_matrix()
        b, c = fm.rotate_field(b0, coeffs, Q)
        n = len(R)  # Q R_i for all i as one (3, 3) @ (3, 3n) product
        turned = np.ascontiguousarray((Q @ R.transpose(1, 0, 2).reshape(3, 3 * n)).reshape(3, n, 3).transpose(1, 0, 2))
        turned[0] = R[0]
        return A, o, b, c, turned

    @staticmethod
    def _identifiability(A, o, b0, coeffs, R, P, local, keep=None, lib=None) -> dict:
        """Rank and condition of the Jacobian with the attitudes eliminated, from the ng x ng
        Schur complement of one more linearisation (undamped); keep: the fit's per-sample
        arrays, refilled instead of allocated again (43 MB at N = 10^5, the fit's peak)."""
        system, *_ = MLJoint._linearise((A, o, b0, coeffs, R), P, np.zeros((len(R), 3 * len(P))), local, 0.0, keep,
                                        lib=lib)
        return schur_identifiability(system.Hgg, system.first[1][1] if local else ())
