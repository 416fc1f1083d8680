"""The least-snap motion under the limits: minimum jerk where the quintic breaks the current or voltage limit.

Why
---
A min-jerk change (least ``int (dj/dt)^2 dt``, :func:`ratetable.profiles.generate.min_jerk`) is the
quintic when no limit binds (:mod:`ratetable.profiles.closed_form`).  When the quintic needs more current
than ``i_max`` (a large change in a short time, often through zero rate), the optimum presses on a limit
that depends on the state: ``a <= a_cur(phi, w)``, the acceleration the model gives at ``i = i_max``
(friction and cogging move it), and above ~120 deg/s at that current the voltage limit binds as well (the
amplifier's fold-back).  The OCP over the model's voltage solves it, but took 84-452 IPOPT iterations (8-45 s,
measured on six requests) there.

The table is differentially flat in its angle (:mod:`ratetable.profiles.inverse`), so the problem can be
posed on the motion alone:

* **The motion.** The snap ``s = dj/dt`` is constant on each of ``M`` equal intervals (knots
  :data:`KNOT_SPACING` apart, between :data:`MIN_KNOTS` and :data:`MAX_KNOTS` of them).  Then ``j, a, w,
  phi`` anywhere are the start state's polynomial plus a linear function of the snaps: a unit snap on
  ``[t_m, t_m+1]`` adds ``P_k(t - t_m) - P_k(t - t_m+1)`` with ``P_k(u) = max(u, 0)^k / k!`` (``k`` = 1 for
  ``j`` .. 4 for ``phi``).  The cost is ``h sum s_m^2``, exactly, and the end values ``w, a, j`` are three
  linear equations.
* **The limits at the check points** (the nodes :func:`~ratetable.profiles.closed_form.motion_nodes` puts
  on the motion, the ones its check uses) are rows of a QP:

  - current: ``a_cur(phi, w, -i_max) <= a <= a_cur(phi, w, +i_max)`` (``accel`` is increasing in ``i``);
  - voltage: ``|v| <= v_max`` is ``di_lo <= di <= di_hi``, the current's rate the motion needs,
    ``di = (j - accel_phi w - accel_w a) / accel_i``, between what the amplifier gives at ``-+v_max``
    (``f_v``; increasing in ``v``), each linear in ``a`` and ``j`` at the check point's ``phi, w``;
  - acceleration, jerk and rate limits when finite (linear as they are).

  ``phi`` and ``w`` in those rows are frozen at the previous motion (a fixed point, started from the
  plateau under the largest current-limited acceleration when steady to steady, else from the quintic): the
  limits depend on them weakly (friction, cogging, back-EMF), and ``a``, ``j``, the variables they bind,
  enter exactly or linearised.  Rows far from their bound are left out (:data:`NEAR`) and added back when a
  solution breaks one; once a round moves the acceleration by less than :data:`SETTLED`, the nodes among the
  check points stay where they are (only the flip's points follow the crossing).
* **Each QP** (identity Hessian, dense rows) is solved by DAQP (CasADi's ``daqp`` conic, a dual active-set
  method).  The iteration stops when the acceleration at the check points moves less than :data:`A_TOL`
  of its peak (2-3 rounds of 1-4 QPs each on the requests measured; 0.03-0.13 s per request), or stalls
  below :data:`STALL`.

The result is one :class:`SnapSpline` piece; :func:`~ratetable.profiles.closed_form.closed_form_profile`
then gives its voltage by the real model's inverse dynamics and checks every limit along the motion, as
for the closed forms, and the caller solves the OCP when it does not pass.  The limits in the QP are
tightened by :data:`MARGIN` (relative) so that the motion between check points stays inside.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ratetable.profiles.closed_form import FLIP_ZONE, motion_nodes, pieces_at, plateau_pieces, quintic_pieces
from ratetable.profiles.flip import LOW_SPEED_SCALES
from ratetable.profiles.inverse import _inverse_setup, mapped
from ratetable.profiles.limits import Limits, current_limited_acceleration
from ratetable.profiles.symbolic import SymbolicPlant

__all__ = ["SnapSpline", "least_snap_pieces", "check_points", "snap_rows", "free_motion", "KNOT_SPACING",
           "MIN_KNOTS", "MAX_KNOTS", "LEAST_SNAP"]

#: Spacing of the snap's knots [s], and the least and most knot intervals (the QP's variables).  The cost
#: falls as ``1/M^2`` towards the continuous optimum: measured on three current-limited requests of 0.1-0.2 s,
#: +0.8 % from M = 32 to 64, +0.2 % from 64 to 128, +0.05 % from 128 to 256; on 0.45 s requests 4 ms against
#: 2 ms raised it by 0.03-0.1 %.  A longer motion than ``MAX_KNOTS`` intervals of 4 ms gets wider intervals.
KNOT_SPACING = 4e-3
MIN_KNOTS = 128
MAX_KNOTS = 200
#: Relative tightening of the current and voltage limits in the QP (the motion between check points).
MARGIN = 1e-5
#: A row enters the QP when the motion it was linearised on is within this fraction of its bound's scale.
NEAR = 0.3
#: Convergence: the largest change of the acceleration at the check points, relative to its peak; and the
#: change below which the nodes among the check points are kept where they are for the later rounds.
A_TOL = 1e-5
SETTLED = 1e-3
#: A round whose change is below this and less than halves the last one has stalled: the rounds stop there
#: (the flip's check points follow the zero crossing, and near it the rows change steeply with the rate:
#: 265 -> -242.5 deg/s in 0.571 s under a jerk limit stalled at 2.6e-5 of the peak and went to the OCP, 84 s;
#: held fixed instead, or linearised in the rate, other requests cycled or broke the current between points).
STALL = 1e-4
#: Of the rows near their bound, those at one check point in THIN enter a round's first QP; a row its
#: solution breaks is added (and carried to the next rounds).  Fewer rows than unknowns' worth on the arc
#: where the current is held (measured on six requests: 0.16 against 0.23 s mean with every row).
THIN = 4
#: Most QPs per round (rows added), and the tolerance of a row (of its scale).
MAX_ADDS = 12
ROW_TOL = 1e-9
#: Check points per side of a zero crossing of the rate (:func:`check_points`).
FLIP_POINTS = 24
#: Most fixed-point rounds (each one QP, or a few when a solution breaks a row left out).
MAX_ROUNDS = 12
#: Status of the result (the profile's ``method`` metadata).
LEAST_SNAP = ("least snap: piecewise-constant snap by QPs, the limits at the check points with the angle and "
              "rate of the previous motion")


@dataclass(frozen=True)
class SnapSpline:
    """A motion with constant snap on each knot interval: ``knots`` (M+1,) [s], ``z`` (4, M+1) the angle,
    rate, acceleration and jerk at the knots, ``s`` (M,) the snaps [rad/s^4]."""

    t0: float
    t1: float
    knots: np.ndarray
    z: np.ndarray
    s: np.ndarray

    def at(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``phi, w, a, j`` at times ``t`` (inside ``[t0, t1]``)."""
        t = np.asarray(t, float)
        m = np.clip(np.searchsorted(self.knots, t, "right") - 1, 0, self.s.size - 1)
        u = t - self.knots[m]
        ph, w, a, j = self.z[:, m]
        s = self.s[m]
        return (ph + u * (w + u * (a / 2 + u * (j / 6 + u * s / 24))), w + u * (a + u * (j / 2 + u * s / 6)),
                a + u * (j + u * s / 2), j + u * s)

    @classmethod
    def from_snaps(cls, knots: np.ndarray, z0, s: np.ndarray) -> "SnapSpline":
        """The spline from the start state ``z0 = (phi, w, a, j)`` and the snaps (knot states summed exactly)."""
        z = np.empty((4, knots.size))
        z[:, 0] = z0
        for m, u in enumerate(np.diff(knots)):
            ph, w, a, j = z[:, m]
            sm = s[m]
            z[:, m + 1] = (ph + u * (w + u * (a / 2 + u * (j / 6 + u * sm / 24))),
                           w + u * (a + u * (j / 2 + u * sm / 6)), a + u * (j + u * sm / 2), j + u * sm)
        return cls(float(knots[0]), float(knots[-1]), knots, z, np.asarray(s, float))

    def cost(self) -> float:
        """``int (dj/dt)^2 dt`` [rad^2/s^7]."""
        return float(np.sum(np.diff(self.knots) * self.s**2))


def snap_rows(knots: np.ndarray, t: np.ndarray, k: int) -> np.ndarray:
    """(len(t), M): what a unit snap on each knot interval adds at ``t`` to ``j`` (k=1), ``a`` (2), ``w`` (3),
    ``phi`` (4)."""
    u = np.maximum(t[:, None] - knots[None, :], 0.0) ** k / math.factorial(k)
    return u[:, :-1] - u[:, 1:]


def free_motion(z0, t: np.ndarray) -> np.ndarray:
    """(4, len(t)): ``phi, w, a, j`` from the start state with zero snap."""
    ph, w, a, j = z0
    return np.array([ph + t * (w + t * (a / 2 + t * j / 6)), w + t * (a + t * j / 2), a + j * t,
                     np.full(t.shape, float(j))])


@functools.lru_cache(maxsize=4)
def _row_function(f_v: ca.Function, accel: ca.Function, n_p: int) -> ca.Function:
    """``rows(phi, w, a, j, p, i_lim, v_lim)``: the current's and the voltage's rows at one check point.

    Outputs: ``a_hi, a_lo`` (the acceleration at ``+-i_lim``); ``c_a, c_j, c_0`` (``di`` linear in ``a, j``);
    ``h_a, h_0`` and ``l_a, l_0`` (what the amplifier gives at ``+v_lim`` and ``-v_lim``, linear in ``a``).
    """
    # the current a motion needs and its rate, as the inverse dynamics has them (the same expressions)
    phi, w, a, j, p, i, _acc, di, _v, _res, _dres = _inverse_setup(f_v, accel, n_p)
    i_lim, v_lim = ca.SX.sym("i_lim"), ca.SX.sym("v_lim")
    x = ca.vertcat(phi, w, i)
    c_a, c_j = ca.jacobian(di, a), ca.jacobian(di, j)
    out = [accel(ca.vertcat(phi, w, i_lim), p), accel(ca.vertcat(phi, w, -i_lim), p), c_a, c_j,
           di - c_a * a - c_j * j]
    for v in (v_lim, -v_lim):
        lim = f_v(x, v, p)[2]
        d_a = ca.jacobian(lim, a)
        out += [d_a, lim - d_a * a]
    return ca.Function("least_snap_rows", [phi, w, a, j, p, i_lim, v_lim], out,
                       ["phi", "w", "a", "j", "p", "i_lim", "v_lim"],
                       ["a_hi", "a_lo", "c_a", "c_j", "c_0", "h_a", "h_0", "l_a", "l_0"])


@functools.lru_cache(maxsize=32)
def _qp(m: int, rows: int) -> ca.Function:
    """DAQP for ``m`` snaps and ``rows`` dense constraint rows (padded: cached per size)."""
    return ca.conic("least_snap_qp", "daqp", {"h": ca.Sparsity.diag(m), "a": ca.Sparsity.dense(rows, m)},
                    {"print_time": False, "error_on_fail": False})


def _padded(n: int) -> int:
    return 64 * max(1, math.ceil(n / 64))


def _solve_qp(h: np.ndarray, A: np.ndarray, lba: np.ndarray, uba: np.ndarray):
    """``min sum h_m s_m^2 / 2`` with ``lba <= A s <= uba``: the snaps, or None when DAQP fails."""
    m = h.size
    n = _padded(A.shape[0])
    A_p = np.zeros((n, m))
    A_p[:A.shape[0]] = A
    lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
    lo[:A.shape[0]], hi[:A.shape[0]] = lba, uba
    qp = _qp(m, n)
    r = qp(h=ca.DM(ca.Sparsity.diag(m), h), g=np.zeros(m), a=A_p, lba=lo, uba=hi)
    if not qp.stats()["success"]:
        return None
    return np.asarray(r["x"]).ravel()


@dataclass(frozen=True)
class _Rows:
    """The limits at the check points ``t`` as rows ``lo <= kw w + ka a + kj j <= hi`` (row ``r`` at
    ``t[at[r]]``, of limit family ``kind[r]``), each with its scale ``sc`` (half its bound's span)."""

    t: np.ndarray
    at: np.ndarray
    kind: np.ndarray
    kw: np.ndarray
    ka: np.ndarray
    kj: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    sc: np.ndarray

    def values(self, spl) -> np.ndarray:
        """Each row's value on the motion ``spl``."""
        _ph, w, a, j = spl.at(self.t)
        return self.kw * w[self.at] + self.ka * a[self.at] + self.kj * j[self.at]

    def constraints(self, knots: np.ndarray, z0, sel: np.ndarray):
        """The rows ``sel`` as ``lba <= A s <= uba`` on the snaps."""
        tt = self.t[self.at[sel]]
        kw, ka, kj = self.kw[sel], self.ka[sel], self.kj[sel]
        A = ka[:, None] * snap_rows(knots, tt, 2) + kj[:, None] * snap_rows(knots, tt, 1)
        if np.any(kw):
            A += kw[:, None] * snap_rows(knots, tt, 3)
        fz = free_motion(z0, tt)
        off = kw * fz[1] + ka * fz[2] + kj * fz[3]
        return A, self.lo[sel] - off, self.hi[sel] - off


def _rows(plant: SymbolicPlant, limits: Limits, spl, t: np.ndarray) -> _Rows:
    """The limits at the check points ``t``, linear in ``a, j`` at the angle and rate of the motion ``spl``."""
    ph, w, a, j = spl.at(t)
    n = t.size
    fn = mapped(_row_function(plant.f_v, plant.accel, len(plant.p)), n)  # padded to few map sizes inside
    i_lim, v_lim = limits.i_max * (1 - MARGIN), limits.v_max * (1 - MARGIN)
    cols = [z[None, :] for z in (ph, w, a, j)]
    a_hi, a_lo, c_a, c_j, c_0, h_a, h_0, l_a, l_0 = (np.asarray(o).ravel()[:n] for o in
                                                     fn(*cols, plant.p, i_lim, v_lim))
    zero, one, inf = np.zeros(n), np.ones(n), np.full(n, np.inf)
    sc_v = 0.5 * np.abs(h_0 + h_a * a - (l_0 + l_a * a))
    # current: a_lo <= a <= a_hi; voltage: the current's rate di = c_0 + c_a a + c_j j within what the
    # amplifier gives at +-v_lim, d_0 + d_a a
    fams = [(zero, one, zero, a_lo, a_hi, 0.5 * (a_hi - a_lo)),
            (zero, c_a - h_a, c_j, -inf, h_0 - c_0, sc_v),
            (zero, c_a - l_a, c_j, l_0 - c_0, inf, sc_v)]
    for lim, kw, ka, kj in ((limits.a_max, zero, one, zero), (limits.j_max, zero, zero, one),
                            (limits.w_max, one, zero, zero)):
        if math.isfinite(lim):
            fams.append((kw, ka, kj, np.full(n, -lim), np.full(n, lim), np.full(n, lim)))
    cols = [np.concatenate(c) for c in zip(*fams)]
    k = len(fams)
    return _Rows(t, np.tile(np.arange(n), k), np.repeat(np.arange(k), n), *cols)


def _nearest(rows: _Rows, carried: list[tuple[int, float]]) -> np.ndarray:
    """Rows of the same family at the check point nearest each carried ``(kind, time)``."""
    mark = np.zeros(rows.kind.size, bool)
    n = rows.t.size
    for kind in {k for k, _ in carried}:
        times = np.array([tc for k, tc in carried if k == kind])
        i = np.clip(np.searchsorted(rows.t, times), 1, n - 1)
        i -= (times - rows.t[i - 1]) < (rows.t[i] - times)
        mark[kind * n + i] = True
    return mark


def check_points(plant: SymbolicPlant, limits: Limits, spl, nodes: np.ndarray | None = None) -> np.ndarray:
    """Where the QP's rows are: the motion's nodes (:func:`~ratetable.profiles.closed_form.motion_nodes`, or
    ``nodes``), and where the rate crosses zero, :data:`FLIP_POINTS` rates each side, log-spaced from 1/20 of
    the smallest low-speed friction scale to :data:`~ratetable.profiles.closed_form.FLIP_ZONE` times the
    largest (the friction's flip, 2 T_C in tens of microseconds, between two nodes otherwise)."""
    t = motion_nodes(plant, limits, [spl])[0] if nodes is None else nodes
    scales = [plant.param(n) for n in LOW_SPEED_SCALES if n in plant.p_names]
    if not scales:
        return t
    w = spl.at(t)[1]
    cross = np.flatnonzero((np.sign(w[:-1]) != np.sign(w[1:])) | (w[:-1] == 0.0))
    if not cross.size:
        return t
    mag = np.geomspace(min(scales) / 20, FLIP_ZONE * max(scales), FLIP_POINTS)
    targets = np.concatenate([-mag[::-1], [0.0], mag])
    extra = []
    for k in cross:
        # the zone's times: the rate on a fine local grid (monotone there: the rate crosses with |a| > 0)
        a_c = abs(float(spl.at(np.array([t[k]]))[2][0]))
        if a_c <= 0:
            continue
        half = 1.5 * FLIP_ZONE * max(scales) / a_c
        tl = np.linspace(max(spl.t0, t[k] - half), min(spl.t1, t[k + 1] + half), 4001)
        wl = spl.at(tl)[1]
        if not (np.all(np.diff(wl) > 0) or np.all(np.diff(wl) < 0)):
            continue
        order = slice(None) if wl[-1] > wl[0] else slice(None, None, -1)
        inside = (targets > wl.min()) & (targets < wl.max())
        extra.append(np.interp(targets[inside], wl[order], tl[order]))
    return np.union1d(t, np.concatenate(extra)) if extra else t


def least_snap_pieces(plant: SymbolicPlant, limits: Limits, start, end, T: float):
    """The least ``int (dj/dt)^2 dt`` motion from ``start = (phi, w, a, j)`` to ``end = (w, a, j)`` in ``T``
    under the limits at its check points (:func:`check_points`), as ``[SnapSpline]``; None when a QP fails
    or the rounds do not settle (the caller then solves the OCP).  The first round's rows are taken on the
    quintic through the end values, or, steady to steady, on the optimum under the largest acceleration the
    current limit allows on the way (:func:`~ratetable.profiles.closed_form.plateau_pieces`, nearer: one round
    fewer on four of six requests measured); its jerk at the knots, linear between them.
    """
    z0 = np.asarray(start, float)
    first = quintic_pieces(*z0[1:], *end, float(T), float(z0[0]))
    if abs(z0[2]) <= 1e-9 and z0[3] == 0.0 and end[1] == 0.0 and end[2] == 0.0:
        # steady to steady: the optimum under the largest current-limited acceleration alone is nearer
        a_best = current_limited_acceleration(plant, limits, float(z0[1]), float(end[0]))[0]
        plat = plateau_pieces(float(z0[1]), float(end[0]), float(T), a_best, float(z0[0]))
        if plat is not None:
            first = plat
    M = min(MAX_KNOTS, max(MIN_KNOTS, math.ceil(T / KNOT_SPACING)))
    knots = np.linspace(0.0, float(T), M + 1)
    h = np.diff(knots)
    tT = np.array([float(T)])  # the end values: three equations
    fT = free_motion(z0, tT)[:, 0]
    E = np.vstack([snap_rows(knots, tT, k) for k in (1, 2, 3)])
    e = np.array([end[2] - fT[3], end[1] - fT[2], end[0] - fT[1]])
    # the first round's motion: the spline whose knot jerks are ``first``'s (its jerk's secant snaps)
    s = np.diff(pieces_at(first, knots)[3]) / h
    cur = SnapSpline.from_snaps(knots, z0, s)
    carried: list[tuple[int, float]] = []
    prev_change = None
    nodes = None
    for _ in range(MAX_ROUNDS):
        rows = _rows(plant, limits, cur, check_points(plant, limits, cur, nodes))
        if not all(np.all(np.isfinite(c)) for c in (rows.ka, rows.kj, rows.sc)) or np.isnan(rows.lo).any() \
                or np.isnan(rows.hi).any():
            return None
        g = rows.values(cur)
        # near their bound on this motion, one check point in THIN; and where a row was broken before
        keep = ((g > rows.hi - NEAR * rows.sc) | (g < rows.lo + NEAR * rows.sc)) & (rows.at % THIN == 0)
        keep |= _nearest(rows, carried)
        for _add in range(MAX_ADDS):
            A, lba, uba = rows.constraints(knots, z0, keep)
            s = _solve_qp(h, np.vstack([E, A]), np.concatenate([e, lba]), np.concatenate([e, uba]))
            if s is None:
                return None
            new = SnapSpline.from_snaps(knots, z0, s)
            g = rows.values(new)
            broken = ((g > rows.hi + ROW_TOL * rows.sc) | (g < rows.lo - ROW_TOL * rows.sc)) & ~keep
            if not broken.any():
                break
            keep |= broken
            carried += [(int(k), float(tc)) for k, tc in zip(rows.kind[broken], rows.t[rows.at[broken]])]
        else:
            return None
        a_old, a_new = cur.at(rows.t)[2], new.at(rows.t)[2]
        cur = new
        change = np.max(np.abs(a_new - a_old)) / max(1.0, float(np.max(np.abs(a_new))))
        if change <= A_TOL or (change <= STALL and prev_change is not None and change >= 0.5 * prev_change):
            # settled, or stalled just above A_TOL: the check of the result decides (closed_form_profile)
            return [cur]
        prev_change = change
        if nodes is None and change <= SETTLED:
            # the nodes from now on where they are: they follow the motion's rate, and moved, they moved the
            # optimum by up to 1.5e-4 of the acceleration peak round after round (measured under a jerk limit)
            nodes = motion_nodes(plant, limits, [cur])[0]
    return None

