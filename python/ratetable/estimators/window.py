"""Windowed maximum likelihood over time (``[fusion] estimator = "window"``): the angle trajectory and the
run-constant error parameters together, under the sensors' own laws, by CasADi + IPOPT.

Unknowns of a window of ``n`` samples ``k = 0 .. n-1`` at period ``T``: the angle at every sample and at
one ghost sample each side, ``phi[-1 .. n]``, and per gyro its bias ``b`` and scale-factor error ``s``,
per tangential accelerometer its bias ``c``.  The rate at sample k is the backward difference (the mean
rate over the period ending at sample k), the acceleration the central second difference::

    w[k] = (phi[k] - phi[k-1]) / T,     a[k] = (phi[k+1] - 2 phi[k] + phi[k-1]) / T^2

So every gyro reading ties an angle to its neighbour one sample back and the angles are one chain.  (The
central difference ``(phi[k+1] - phi[k-1]) / 2T``, before issue 19, tied only every other sample: two
chains, each with half the gyro's readings, tied to each other only by the encoder, the accelerometer and
the loose motion term.)  The acceleration stays centred on its sample, where the tangential accelerometer
samples it (a backward second difference, one period late, cost 12 % at 1 deg/s over 1 ms in
``ratetable lowrate-study``).  The ghost ``phi[-1]`` is fixed by the first gyro reading and the first
acceleration, ``phi[n]`` by the last acceleration only (it absorbs the last accelerometer reading and
motion term): a window's last angle rests on its own encoder reading, the gyro readings before it and the
accelerations, as a filter's.  The gyro's reading ``y[k]``, a sample of the rate at ``t_k``, is modelled as
the mean rate over the period before it: half a period of lag, whose error over a span telescopes to
``T (w(t_b) - w(t_a)) / 2``.

Negative log-likelihood minimised (each term only where the reading is there)::

    encoder     -log sum_i w_i N(z[k] - phi[k]; m_i, s_i^2)     z = enc_phi - dA0(enc_phi) (calibrated dA0),
                                                               the mixture of the reading's face/sector
    gyro        (y[k] - (1 + s) w[k] - b)^2 / (2 sigma_g^2)     y = (gyro_w - b_hat) / M_hat
    tangential  (acc_t[k] - kappa a[k] - c)^2 / (2 sigma_t^2)   kappa = M_hat K_hat r / g
    motion      a[k]^2 T / (2 q)                                rate random walk of PSD q [rad^2/s^3]
    arrival     (x0 - m)' I (x0 - m) / 2                        streaming only: the past (below)
    subject to  |a[k]| <= a_max                                 only with accel_max (bounded acceleration)

and the uniform run-to-run priors as hard bounds, ``|b| <= d / M_hat``, ``|s| <= sf``, ``|c| <= d_t``:
maximum likelihood under a uniform prior is a bounded problem, not a Gaussian penalty.  The motion term
makes the rate a random walk (the table's rate wanders slowly under its controller); with it the
problem is a maximum a posteriori of the trajectory and the maximum likelihood of the parameters.  The
bounded-acceleration form (issue 19's "bounded acceleration" motion model; ``accel_max``, ``[fusion]
window_accel_max``) adds hard bounds ``|a[k]| <= a_max`` at every sample ``k = 0 .. n-1`` (on the real
acceleration: the reference trajectory's plus the solved offsets') as IPOPT inequality constraints,
beside the random-walk term; a bound the solution does not reach leaves it unchanged (to IPOPT's
tolerance), and without ``accel_max`` (default) the NLP has no constraints.  The inverse-Hessian ``sd``
and the streaming arrival cost ignore these inequalities, as they ignore the parameters' bounds.  The
centripetal accelerometer (``w^2``, useless below ~30 deg/s) is not in the model: its status is
``"unavailable"``.  Bias drift within a window is not estimated; between streaming windows the
parameters' arrival covariance grows by the grades' bias random walk (as the Kalman model's).

:func:`window_ml` is the batch (smoother) form over any span of frames.  :class:`WindowRateEstimator`
is the streaming form: every ``every`` periods (default 100: 10 Hz at 1 kHz) it solves the window of the
last ``every`` frames with a Gaussian arrival cost on ``(phi[-1], phi[0], b, s, c)`` from the previous
solve (the inverse Hessian of its objective at its solution: the past summarised to second order, the
window exact); between solves it answers every period with the gyro corrected by the current estimates,
``w = (y - b) / (1 + s)``.  The solve runs inside the ``update`` of the period that completes a window:
latency zero periods, that period's update costs the solve (``bench/window.py``).

The streaming form also answers the angle every period (:meth:`WindowRateEstimator.angle`, the loop's
``phi_est``, fed back by ``[controller] angle_feedback = "phi_est"``): at a solve the window's angle at its
last sample (the current one: latency zero periods, like the rate), between solves that angle propagated
by the corrected gyro rate (trapezoid, ``phi += T (w_prev + w) / 2``), so the angle between solves carries
the gyro's angle random walk and the bias estimate's error times the time since the solve.  Before the
first solve it is the calibrated encoder reading of the period, ``enc_phi - dA0(enc_phi)`` (no encoder:
the gyro integrated from 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from ratetable.errors import ConfigError
from ratetable.estimators.stream import StreamingEstimator, make_estimate
from ratetable.sensors import dA0
from ratetable.units import G0

__all__ = ["WindowModel", "WindowSolution", "window_ml", "WindowRateEstimator", "WINDOW_DEFAULTS"]

#: Keyword defaults of :class:`WindowModel` / :class:`WindowRateEstimator`.
WINDOW_DEFAULTS = {
    "accel_psd": 1.0,      # q [rad^2/s^3]: rate random walk of the motion model (free enough for ramps)
    "every": 100,          # streaming: periods per window solve (and the window's length)
    "tol": 1.0e-10,        # IPOPT tolerance
    "scale_factor": True,  # estimate each gyro's scale-factor error (False: held at its calibrated value)
    "accel_max": None,     # a_max [rad/s^2]: hard bound |a[k]| <= a_max on every sample's acceleration (None: none)
}
_PER_SAMPLE_OPTIONS = ("method", "gate", "drop_ratio", "record", "r")
_MIX_PAD = -1.0e3  # log-weight of a padding mixture component
#: Curvature of a uniform prior on [-1, 1] taken as Gaussian (1 / variance, variance 1/3), scaled units.
PRIOR_CURVATURE = 3.0
EXPAND = True


@dataclass
class WindowSolution:
    """The maximiser of one window.

    Attributes: ``phi, w, a`` per sample [rad, rad/s, rad/s^2] (shape (n,)); ``params`` name -> value
    (``b_<gyro>`` [rad/s], ``s_<gyro>`` [1], ``c_<tangential>`` [g]); ``sd`` the same names (and
    ``w_mean``, the mean rate over the window) -> the standard deviation from the inverse Hessian
    (bounds ignored); ``nll`` the objective; ``status`` IPOPT's return status; ``x`` the scaled solution.
    """

    phi: np.ndarray
    w: np.ndarray
    a: np.ndarray
    params: dict
    sd: dict
    nll: float
    status: str
    x: np.ndarray


class WindowModel:
    """The window's likelihood over the configured sensors (gyros, encoders, tangential accelerometers).

    Parameters
    ----------
    sensors : per-sensor estimators (:class:`~ratetable.estimators.GyroRate`,
        :class:`~ratetable.estimators.EncoderRate`, :class:`~ratetable.estimators.TangentialRate`; a
        :class:`~ratetable.estimators.CentripetalRate` is reported unavailable).
    T0 : sample period [s].
    r : accelerometer radius [m] (default: each tangential estimator's own).
    accel_psd : rate random-walk PSD ``q`` [rad^2/s^3] of the motion model.
    tol : IPOPT tolerance.
    scale_factor : estimate each gyro's scale-factor error within ``[-sf, sf]`` (False: held at 0; at a
        constant rate it cannot be told from the bias, only the sum ``b + s w`` is identified).
    accel_max : bounded-acceleration motion model: ``|a[k]| <= a_max`` [rad/s^2] at every sample ``k = 0 ..
        n-1`` (the real acceleration, reference included), IPOPT inequality constraints beside the rate
        random-walk term; None (default): no bound, the NLP is the unconstrained one.  The inverse-Hessian
        ``sd`` and the streaming arrival cost ignore it (as they ignore the parameters' bounds).
    """

    def __init__(self, sensors, *, T0: float, r: float | None = None, accel_psd: float = WINDOW_DEFAULTS["accel_psd"],
                 tol: float = WINDOW_DEFAULTS["tol"], scale_factor: bool = True,
                 accel_max: float | None = WINDOW_DEFAULTS["accel_max"]) -> None:
        from ratetable.estimators import CentripetalRate, EncoderRate, GyroRate, TangentialRate

        if not (math.isfinite(T0) and T0 > 0):
            raise ConfigError(f"window estimator: T0 must be > 0 [s], got {T0!r}")
        for k, v in (("accel_psd", accel_psd), ("tol", tol)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"window estimator: {k} must be > 0, got {v!r}")
        if accel_max is not None and not (isinstance(accel_max, (int, float)) and not isinstance(accel_max, bool)
                                          and math.isfinite(accel_max) and accel_max > 0):
            raise ConfigError(f"window estimator: accel_max must be finite and > 0 [rad/s^2] (or none), "
                              f"got {accel_max!r}")
        self.T0, self.q, self.tol = float(T0), float(accel_psd), float(tol)
        self.accel_max = None if accel_max is None else float(accel_max)
        self.gyros = [s for s in sensors if isinstance(s, GyroRate)]
        self.encs = [s for s in sensors if isinstance(s, EncoderRate)]
        self.tans = [s for s in sensors if isinstance(s, TangentialRate)]
        self.unavailable = {s.name: "centripetal (w^2) is not in the window model"
                            for s in sensors if isinstance(s, CentripetalRate)}
        others = [s.name for s in sensors if not isinstance(s, (GyroRate, EncoderRate, TangentialRate,
                                                                 CentripetalRate))]
        if others:
            raise ConfigError(f"window estimator: no measurement model for {others}")
        if not (self.gyros or self.encs):
            raise ConfigError("window estimator: needs at least one gyro or encoder")
        self.kappa = [t.M_hat * t.K_hat * float(t.r if r is None else r) / G0 for t in self.tans]
        self.sig_g = [g.grade.noise_sigma(self.T0) / g.M_hat for g in self.gyros]
        self.sig_t = [t.grade.noise_sigma(self.T0) for t in self.tans]
        #: parameter names and their hard bounds (the uniform priors' half-widths)
        self.param_names = tuple(f"b_{g.name}" for g in self.gyros) + tuple(f"s_{g.name}" for g in self.gyros) \
            + tuple(f"c_{t.name}" for t in self.tans)
        if not isinstance(scale_factor, bool):
            raise ConfigError(f"window estimator: scale_factor must be true or false, got {scale_factor!r}")
        self.bounds = np.array([g.grade.bias_bound / g.M_hat for g in self.gyros]
                               + [g.grade.sf_bound if scale_factor else 0.0 for g in self.gyros] + [t.grade.bias_bound for t in self.tans])
        # the angle's scale: the finest sensor's angle noise over one period
        scales = [math.sqrt(e.grade.error_law().var()) for e in self.encs] + [s * self.T0 for s in self.sig_g]
        self.phi_scale = min(scales)
        # parameters scaled by their bounds (a zero bound: fixed at 0)
        self.p_scale = np.where(self.bounds > 0, self.bounds, 1.0)
        self.K = max([len(law.weights) for e in self.encs
                      for law in (e.grade.random_law.default, *(s.law for s in e.grade.random_law.sectors))] + [1])
        self._solvers: dict[int, tuple] = {}

    @property
    def channels(self) -> tuple:
        return tuple(s.channel for s in (*self.encs, *self.gyros, *self.tans))

    @property
    def n_params(self) -> int:
        return len(self.param_names)

    # -- the NLP of one window length (built once per n, data as parameters)
    def _solver(self, n: int):
        if n in self._solvers:
            return self._solvers[n]
        import casadi as ca

        T, np_ = self.T0, self.n_params
        u = ca.MX.sym("u", n + 2)         # (phi - phi_ref) / phi_scale at samples -1 .. n
        v = ca.MX.sym("v", np_)           # params / p_scale
        ref = ca.MX.sym("ref", n + 2)     # phi_ref [rad] at -1 .. n (offsets only enter the encoder term)
        ps = self.phi_scale
        dphi = ps * u
        # the rate: backward differences; the acceleration: central ones (module docstring)
        w_ref = (ref[1:-1] - ref[:-2]) / T
        a_ref = (ref[2:] - 2 * ref[1:-1] + ref[:-2]) / T**2
        w = w_ref + (dphi[1:-1] - dphi[:-2]) / T
        a = a_ref + (dphi[2:] - 2 * dphi[1:-1] + dphi[:-2]) / T**2
        pars, f = [ref], 0
        ng = len(self.gyros)
        prm = v * ca.DM(self.p_scale)
        for j, e in enumerate(self.encs):
            z, mask = ca.MX.sym(f"ze{j}", n), ca.MX.sym(f"me{j}", n)
            lw, mu, sg = (ca.MX.sym(f"{c}{j}", n, self.K) for c in ("lw", "mu", "sg"))
            pars += [z, mask, lw, mu, sg]
            res = z - ref[1:-1] - dphi[1:-1]  # z - phi[k], the residual of the encoder reading
            terms = [lw[:, i] - 0.5 * ((res - mu[:, i]) / sg[:, i]) ** 2 - ca.log(sg[:, i]) for i in range(self.K)]
            top = terms[0]
            for t in terms[1:]:
                top = ca.fmax(top, t)
            lse = top + ca.log(sum(ca.exp(t - top) for t in terms))
            # -log p(z - phi) = -logsumexp_i (log w_i - (r - m_i)^2 / (2 s_i^2) - log s_i) + log sqrt(2 pi)
            f -= ca.dot(mask, lse)
        for j, sig in enumerate(self.sig_g):
            y, mask = ca.MX.sym(f"yg{j}", n), ca.MX.sym(f"mg{j}", n)
            pars += [y, mask]
            b, s = prm[j], prm[ng + j]
            # gyro: y = (1 + s) w + b + n
            f += ca.dot(mask, (y - (1 + s) * w - b) ** 2) / (2 * sig**2)
        for j, (kap, sig) in enumerate(zip(self.kappa, self.sig_t)):
            y, mask = ca.MX.sym(f"yt{j}", n), ca.MX.sym(f"mt{j}", n)
            pars += [y, mask]
            c = prm[2 * ng + j]
            # tangential: acc_t = kappa a + c + n
            f += ca.dot(mask, (y - kap * a - c) ** 2) / (2 * sig**2)
        # motion: a ~ N(0, q / T) per sample (rate random walk)
        f += ca.sumsqr(a) * T / (2 * self.q)
        # arrival: Gaussian on x0 = (u[-1], u[0], v) about m with information I (scaled units)
        na = 2 + np_
        am, ai = ca.MX.sym("am", na), ca.MX.sym("ai", na, na)
        pars += [am, ai]
        d = ca.vertcat(u[0], u[1], v) - am
        f += 0.5 * ca.dot(d, ca.mtimes(ai, d))
        x = ca.vertcat(u, v)
        p = ca.vertcat(*[ca.vec(q) for q in pars])
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": self.tol,
                "ipopt.max_iter": 200, "expand": EXPAND}
        nlp = {"x": x, "p": p, "f": f}
        if self.accel_max is not None:
            # bounded acceleration: -1 <= a[k] / a_max <= 1 (the real acceleration, reference included; scaled)
            nlp["g"] = a / self.accel_max
            # IPOPT relaxes every bound by 1e-8 (relative) by default: the bound is to hold as stated
            opts["ipopt.bound_relax_factor"] = 0.0
        solver = ca.nlpsol(f"window{n}", "ipopt", nlp, opts)
        # the Hessian of f: IPOPT's own Lagrangian Hessian with lam_f = 1 and lam_g = 0 (the acceleration
        # constraints are linear in x: they add no curvature; sd ignores them), built once with the solver
        hl = solver.get_function("nlp_hess_l")
        n_g = n if self.accel_max is not None else 0

        def hess(xv, pv, _hl=hl, _ng=n_g):
            H = _hl(xv, pv, 1.0, np.zeros(_ng))
            H = H.sparse()
            import scipy.sparse as sp

            # one triangle (which one depends on the CasADi version): mirror it
            if sp.triu(H, 1).nnz == 0:
                return (H + sp.tril(H, -1).T).tocsc()
            if sp.tril(H, -1).nnz == 0:
                return (H + sp.triu(H, 1).T).tocsc()
            return H.tocsc()
        wmean = ca.Function(f"w{n}", [x, p], [w, a])
        self._solvers[n] = (solver, hess, wmean)
        return self._solvers[n]

    # -- data of a window
    def data(self, frames: Sequence[Mapping[str, float]]) -> dict:
        """Per-channel arrays and masks of ``frames`` (corrected readings: ``z``, ``y`` of the model)."""
        n = len(frames)
        out = {}

        def col(ch):
            a = np.array([float(f.get(ch, math.nan)) if f.get(ch) is not None else math.nan for f in frames])
            return a, np.isfinite(a)

        for e in self.encs:
            y, m = col(e.channel)
            g = e.grade
            z = y - dA0(np.where(m, y, 0.0), g.harmonics_A, g.harmonics_B) if e.correct_systematic else y
            lw = np.full((n, self.K), _MIX_PAD)
            mu, sg = np.zeros((n, self.K)), np.ones((n, self.K))
            idx = g.random_law.index(np.where(m, z, 0.0))
            for i in np.unique(idx):
                law = g.error_law(float(z[np.flatnonzero(idx == i)[0]]) if m.any() else 0.0)
                kk = len(law.weights)
                sel = idx == i
                lw[np.ix_(sel, range(kk))] = np.log(law.weights)
                mu[np.ix_(sel, range(kk))] = law.means
                sg[np.ix_(sel, range(kk))] = law.sigmas
            out[e.name] = (np.where(m, z, 0.0), m.astype(float), lw, mu, sg)
        for g in self.gyros:
            y, m = col(g.channel)
            out[g.name] = (np.where(m, (y - g.b_hat) / g.M_hat, 0.0), m.astype(float))
        for t in self.tans:
            y, m = col(t.channel)
            out[t.name] = (np.where(m, y, 0.0), m.astype(float))
        return out

    def reference(self, data: dict, n: int, phi_start: float | None = None, w_start: float | None = None,
                  params: np.ndarray | None = None) -> np.ndarray:
        """A reference angle trajectory at samples -1 .. n (the initial guess; offsets are solved about it).

        The gyros' corrected mean reading integrated, its start and slope fitted to the encoder's readings
        by least squares (no encoder: from ``phi_start``); no gyro: the encoder's least-squares line.
        """
        T = self.T0
        t = T * np.arange(-1, n + 1)
        prm = np.zeros(self.n_params) if params is None else params
        ng = len(self.gyros)
        wg = None
        if self.gyros:
            num, den = np.zeros(n), np.zeros(n)
            for j, g in enumerate(self.gyros):
                y, m = data[g.name]
                num += m * (y - prm[j]) / (1 + prm[ng + j]) / self.sig_g[j] ** 2
                den += m / self.sig_g[j] ** 2
            wg = np.divide(num, den, out=np.full(n, np.nan), where=den > 0)
            if not np.isfinite(wg).any():
                wg = None
            else:
                fill = w_start if w_start is not None else float(np.nanmean(wg))
                wg = np.where(np.isfinite(wg), wg, fill)
        enc_t, enc_z = [], []
        for e in self.encs:
            z, m, *_ = data[e.name]
            enc_t.append(t[1:-1][m > 0]), enc_z.append(z[m > 0])
        et = np.concatenate(enc_t) if enc_t else np.zeros(0)
        ez = np.concatenate(enc_z) if enc_z else np.zeros(0)
        if wg is not None:
            wx = np.concatenate([[wg[0]], wg, [wg[-1]]])
            cum = np.concatenate([[0.0], np.cumsum(0.5 * T * (wx[1:] + wx[:-1]))])
            if ez.size >= 2 and phi_start is None:
                ci = np.interp(et, t, cum)
                A = np.vstack([np.ones_like(et), et]).T
                (c0, c1), *_ = np.linalg.lstsq(A, ez - ci, rcond=None)
                return cum + c0 + c1 * t
            if ez.size and phi_start is None:
                return cum + float(np.mean(ez - np.interp(et, t, cum)))
            return cum - cum[1] + (0.0 if phi_start is None else phi_start)
        if ez.size >= 2:
            A = np.vstack([np.ones_like(et), et]).T
            (c0, c1), *_ = np.linalg.lstsq(A, ez, rcond=None)
            return c0 + c1 * t
        w0 = 0.0 if w_start is None else w_start
        return (0.0 if phi_start is None else phi_start) + w0 * t

    def solve(self, frames: Sequence[Mapping[str, float]], *, ref: np.ndarray | None = None,
              arrival: tuple[np.ndarray, np.ndarray] | None = None, x0: np.ndarray | None = None,
              data: dict | None = None, offsets: bool = True) -> WindowSolution:
        """Maximise the window's likelihood over ``frames`` (at least 3).

        ``ref``: the reference trajectory at -1 .. n (default :meth:`reference`); ``arrival``: ``(m, I)`` of
        the Gaussian arrival cost on ``(u[-1], u[0], v)`` in scaled units (default none); ``x0``: initial
        scaled unknowns (default 0: the reference, parameters 0).  ``offsets``: also start IPOPT from the
        trajectory shifted by every difference of two mixture means of the window's encoder laws, and keep
        the best: a multimodal encoder law makes a short window's likelihood multimodal in the common
        angle offset (a shift by ``m_i - m_j`` moves the readings from one component to the other).
        """
        n = len(frames)
        if n < 3:
            raise ConfigError(f"window estimator: a window needs at least 3 frames, got {n}")
        data = self.data(frames) if data is None else data
        ref = self.reference(data, n) if ref is None else np.asarray(ref, dtype=float)
        solver, hess, wfun = self._solver(n)
        np_ = self.n_params
        na = 2 + np_
        am, ai = (np.zeros(na), np.zeros((na, na))) if arrival is None else arrival
        p = self._pvec(ref, data, am, ai)
        lbx = np.concatenate([np.full(n + 2, -np.inf), np.where(self.bounds > 0, -1.0, 0.0)])
        ubx = -lbx
        ubx[: n + 2] = np.inf
        x0 = np.zeros(n + 2 + np_) if x0 is None else np.clip(x0, lbx, ubx)
        cons = {} if self.accel_max is None else {"lbg": -np.ones(n), "ubg": np.ones(n)}
        shifts = {0.0}
        if offsets:
            for e in self.encs:
                _, m, lw, mu, _ = data[e.name]
                for k in np.unique(np.flatnonzero(m > 0)[:1].tolist() + np.flatnonzero(m > 0)[-1:].tolist()):
                    used = mu[k][lw[k] > _MIX_PAD / 2]
                    shifts |= {float(a - b) / self.phi_scale for a in used for b in used if a != b}
        best = None
        for sh in sorted(shifts, key=abs):
            xs = x0.copy()
            xs[: n + 2] += sh
            sol = solver(x0=xs, p=p, lbx=lbx, ubx=ubx, **cons)
            if best is None or float(sol["f"]) < float(best[0]["f"]) - 1e-12:
                best = (sol, solver.stats()["return_status"])
        sol, st = best
        x = np.asarray(sol["x"]).ravel()
        return self._solution(x, p, ref, float(sol["f"]), st, hess, wfun)

    def _pvec(self, ref, data, am, ai) -> np.ndarray:
        parts = [ref]
        for e in self.encs:
            z, m, lw, mu, sg = data[e.name]
            parts += [z, m, lw.ravel(order="F"), mu.ravel(order="F"), sg.ravel(order="F")]
        for g in self.gyros:
            parts += list(data[g.name])
        for t in self.tans:
            parts += list(data[t.name])
        parts += [am, np.asarray(ai).ravel(order="F")]
        return np.concatenate([np.asarray(q, dtype=float).ravel() for q in parts])

    def _solution(self, x, p, ref, nll, status, hess, wfun) -> WindowSolution:
        n = len(ref) - 2
        w, a = (np.asarray(q).ravel() for q in wfun(x, p))
        phi = ref[1:-1] + self.phi_scale * x[1:n + 1]
        H = hess(x, p)
        cov = self._cov_rows(H, n)
        prm = x[n + 2:] * self.p_scale
        sd = {}
        for i, name in enumerate(self.param_names):
            sd[name] = math.sqrt(max(cov["v"][i, n + 2 + i], 0.0)) * self.p_scale[i] if cov["free"][i] else 0.0
        # mean rate over the window: (phi[n-1] - phi[0]) / ((n - 1) T), in scaled units
        g = np.zeros(n + 2 + self.n_params)
        g[n], g[1] = 1.0, -1.0
        sd["w_mean"] = math.sqrt(max(float(g @ cov["solve"](g)), 0.0)) * self.phi_scale / ((n - 1) * self.T0)
        self.last_cov = cov
        return WindowSolution(phi, w, a, dict(zip(self.param_names, prm)), sd, nll, status, x)

    def _cov_rows(self, H, n: int) -> dict:
        """Rows of the inverse Hessian: ``"v"`` the parameters', ``"end"`` those of u[n-1], u[n]; ``"solve"``.

        The Hessian is banded (width 2) in the angles plus dense parameter rows: block elimination with a
        banded LU of the angle block.  The uniform prior's curvature ``3 / d^2`` (its variance ``d^2 / 3``,
        :data:`PRIOR_CURVATURE` in scaled units) is added on the parameters' diagonal, so that a parameter
        the window does not identify (the scale factor at a constant rate) reports its prior s.d. and the
        inverse exists; a parameter with a zero bound is held fixed.
        """
        from scipy.linalg import solve_banded

        Hd = H.tocsc() if hasattr(H, "tocsc") else H
        N, np_ = n + 2, self.n_params
        A = Hd[:N, :N].todia()
        ab = np.zeros((5, N))
        for off, row in zip(A.offsets, A.data):
            if abs(off) <= 2:
                # solve_banded's layout: ab[2 + i - j, j] = A[i, j], i.e. offset j - i = off -> row 2 - off
                ab[2 - off, :] = row
        B = Hd[:N, N:].toarray()
        C = Hd[N:, N:].toarray() + PRIOR_CURVATURE * np.eye(np_)
        free = self.bounds > 0
        AiB = solve_banded((2, 2), ab, B) if np_ else np.zeros((N, 0))
        S = C - B.T @ AiB
        Sf = np.zeros((np_, np_))
        if free.any():
            Sf[np.ix_(free, free)] = np.linalg.inv(S[np.ix_(free, free)])

        def solve(g):
            g = np.asarray(g, dtype=float)
            g1, g2 = g[:N], np.where(free, g[N:], 0.0)
            y1 = solve_banded((2, 2), ab, g1)
            x2 = Sf @ (g2 - B.T @ y1)
            return np.concatenate([y1 - AiB @ x2, x2])

        E = np.zeros((N + np_, np_ + 2))
        for i in range(np_):
            E[N + i, i] = 1.0
        E[n, -2], E[n + 1, -1] = 1.0, 1.0
        R = np.column_stack([solve(E[:, j]) for j in range(E.shape[1])])
        return {"v": R[:, :np_].T, "end": R[:, -2:].T, "solve": solve, "free": free}


def window_ml(frames: Sequence[Mapping[str, float]], sensors, *, T0: float, r: float | None = None,
              **options) -> WindowSolution:
    """Batch (smoother) form: the window maximum likelihood over all ``frames`` (SI channels of the loop)."""
    return WindowModel(sensors, T0=T0, r=r, **options).solve(frames)


class WindowRateEstimator(StreamingEstimator):
    """Streaming windowed maximum likelihood (module docstring): a solve every ``every`` periods.

    Parameters
    ----------
    sensors, T0, r, accel_psd, tol, scale_factor, accel_max : as :class:`WindowModel` (the streaming
        arrival cost, the inverse Hessian of the previous solve, ignores the acceleration bound).
    w0 : known rate at sample 0 [rad/s].
    every : periods per window solve (>= 3; the window is the periods since the last solve).
    """

    def __init__(self, sensors, *, T0: float, w0: float = 0.0, r: float | None = None, **options) -> None:
        from ratetable.estimators.kalman import bias_psd

        unknown = [k for k in options if k not in WINDOW_DEFAULTS and k not in _PER_SAMPLE_OPTIONS]
        if unknown:
            raise ConfigError(f"window estimator: unknown option(s) {unknown}; options: {', '.join(WINDOW_DEFAULTS)}")
        opt = {**WINDOW_DEFAULTS, **{k: v for k, v in options.items() if k in WINDOW_DEFAULTS}}
        every = opt["every"]
        if not (isinstance(every, (int, np.integer)) and not isinstance(every, bool) and every >= 3):
            raise ConfigError(f"window estimator: every must be an integer >= 3 [periods], got {every!r}")
        self.model = WindowModel(sensors, T0=T0, r=r, accel_psd=opt["accel_psd"], tol=opt["tol"],
                                 scale_factor=opt["scale_factor"], accel_max=opt["accel_max"])
        self.every, self.w0, self.options = int(every), float(w0), opt
        m = self.model
        # arrival growth per window of the parameters (scaled units): bias random walks, as the Kalman model
        grow = [bias_psd(g.grade) / g.M_hat**2 for g in m.gyros] + [0.0] * len(m.gyros) \
            + [bias_psd(t.grade) for t in m.tans]
        self._grow = np.array(grow) * self.every * m.T0 / m.p_scale**2
        self.solve_times: list = []
        self.reset()

    def channels_read(self) -> tuple:
        return self.model.channels

    def reset(self, w0: float | None = None) -> None:
        m = self.model
        self._buf: list = []
        self.k = 0
        self.params = np.zeros(m.n_params)
        self.sd = dict.fromkeys(m.param_names, math.nan)
        self._arrival = None       # (phi[-1], phi[0]) [rad] mean, info in scaled units, set after a solve
        self._w_start = self.w0 if w0 is None else float(w0)
        self._w = self._w_start
        self.solves = 0
        self.failed = 0
        self.notes = ""
        self.last_solution: WindowSolution | None = None
        self._phi = math.nan       # the angle estimate of the last sample [rad] (angle())
        self._w_prev = math.nan    # the rate answered at the previous sample (the angle's propagation)

    def _rate(self, frame) -> float | None:
        m = self.model
        num = den = 0.0
        ng = len(m.gyros)
        for j, g in enumerate(m.gyros):
            y = frame.get(g.channel)
            if y is None or not math.isfinite(float(y)):
                continue
            # w = (y - b) / (1 + s), y the calibrated reading
            wj = ((float(y) - g.b_hat) / g.M_hat - self.params[j]) / (1.0 + self.params[ng + j])
            num += wj / m.sig_g[j] ** 2
            den += 1.0 / m.sig_g[j] ** 2
        return num / den if den > 0 else None

    def update(self, frame: Mapping[str, float]):
        m = self.model
        self._buf.append(frame)
        self.k += 1
        flags = []
        solved = len(self._buf) == self.every
        if solved:
            self._solve()
        w = self._rate(frame)
        if w is None:
            if self.last_solution is not None and not m.gyros:
                w = float(self.last_solution.w[-1])
            else:
                w = self._w
                flags.append("held")
        self._w = w
        self._propagate_angle(frame, w, solved)
        status = dict.fromkeys(m.unavailable, "unavailable")
        for s in (*m.encs, *m.gyros, *m.tans):
            y = frame.get(s.channel)
            status[s.name] = "used" if y is not None and math.isfinite(float(y)) else "missing"
        if not any(v == "used" for v in status.values()):
            flags.append("no_data")
        sd = math.sqrt(sum(1.0 / x**2 for x in m.sig_g) ** -1) if m.gyros else math.nan
        return make_estimate(w, "window", w - 1.96 * sd, w + 1.96 * sd, status=status, flags=tuple(flags),
                             notes=m.unavailable)

    def _propagate_angle(self, frame, w: float, solved: bool) -> None:
        """The angle of this sample (module docstring): the solve's last angle, else the previous propagated by
        the trapezoid of the answered rates; before the first solve the calibrated encoder reading."""
        m = self.model
        if solved:
            self._phi = float(self.last_solution.phi[-1])
        elif self.last_solution is None:
            z = math.nan
            for e in m.encs:
                y = frame.get(e.channel)
                if y is not None and math.isfinite(float(y)):
                    y = float(y)
                    g = e.grade
                    z = y - float(dA0(y, g.harmonics_A, g.harmonics_B)) if e.correct_systematic else y
                    break
            if math.isfinite(z):
                self._phi = z
            elif not math.isfinite(self._phi):
                self._phi = 0.0 if not m.encs else math.nan
            else:
                self._phi += 0.5 * m.T0 * (self._w_prev + w)
        else:
            self._phi += 0.5 * m.T0 * (self._w_prev + w)
        self._w_prev = w

    def angle(self) -> float:
        """The angle estimate of the last updated sample [rad] (the loop's ``phi_est``; module docstring).
        NaN before any encoder reading arrived when there is an encoder."""
        return self._phi

    def skip(self, frame: Mapping[str, float]):
        """The frame of this sample was lost: its readings (NaN) leave the window's likelihood; the rate is held."""
        return self.update({k: math.nan for k in frame} | {"t": frame.get("t", math.nan)})

    def _solve(self) -> None:
        import time

        m = self.model
        frames, self._buf = self._buf, []
        n = len(frames)
        data = m.data(frames)
        t0 = time.perf_counter()
        if self._arrival is None:
            ref = m.reference(data, n, w_start=self._w_start, params=self.params)
            arrival = None
            if not m.encs:  # the angle is unobservable: anchor it (and the rate) at the known start
                ref = m.reference(data, n, phi_start=0.0, w_start=self._w_start, params=self.params)
        else:
            (p_prev, p0), info, vmean = self._arrival
            ref = m.reference(data, n, phi_start=p0, w_start=self._w, params=self.params)
            # the reference passes through the arrival's angles: shift its first two samples onto them
            ref = ref - ref[1] + p0
            ref[0] = p_prev
            am = np.concatenate([[0.0, 0.0], vmean])
            arrival = (am, info)
        x0 = np.zeros(n + 2 + m.n_params)
        x0[n + 2:] = self.params / m.p_scale
        # after the first window the arrival pins the angle offset: one start
        sol = m.solve(frames, ref=ref, arrival=arrival, x0=x0, data=data, offsets=arrival is None)
        self.solve_times.append(time.perf_counter() - t0)
        self.solves += 1
        if sol.status not in ("Solve_Succeeded", "Solved_To_Acceptable_Level"):
            # kept and counted (stats()): the estimate of a failed solve is IPOPT's last iterate
            self.failed += 1
            self.notes = f"window solve {self.solves}: IPOPT {sol.status}"
        self.params = np.array([sol.params[k] for k in m.param_names])
        self.sd = dict(sol.sd)
        self.last_solution = sol
        # the arrival of the next window: the marginal of (phi[n-1], phi[n], v) at this solution
        cov = m.last_cov
        sel = [n, n + 1] + list(range(n + 2, n + 2 + m.n_params))
        rows = np.vstack([cov["end"], cov["v"]])
        C = rows[:, sel]
        C = 0.5 * (C + C.T)
        C[2:, 2:] += np.diag(self._grow)
        free = [0, 1] + [2 + i for i, b in enumerate(m.bounds) if b > 0]
        info = np.zeros_like(C)
        Ii = np.linalg.inv(C[np.ix_(free, free)])
        # the next window applies the bounds itself: the prior curvature added for the inverse comes off
        Ii[2:, 2:] -= PRIOR_CURVATURE * np.eye(len(free) - 2)
        ev, V = np.linalg.eigh(0.5 * (Ii + Ii.T))
        info[np.ix_(free, free)] = (V * np.maximum(ev, 0.0)) @ V.T
        # scaled units of the next window: u = (phi - ref) / phi_scale with the next ref through these angles
        phi_end = float(ref[n] + m.phi_scale * sol.x[n])
        phi_ghost = float(ref[n + 1] + m.phi_scale * sol.x[n + 1])
        self._arrival = ((phi_end, phi_ghost), info, sol.x[n + 2:].copy())
        self._w = float(sol.w[-1])

    def bias_estimates(self) -> dict[str, float]:
        """The current estimate of each reading's additive bias (the sensor equations' ``b``: the FMU's
        ``b_g``, ``b_t``), by channel, in the reading's units: a gyro's ``b_hat + M_hat b`` [rad/s] (``b`` is
        the window's bias of the calibrated reading), a tangential accelerometer's ``c`` [g]; as
        :meth:`KalmanRateEstimator.bias_estimates`, what a campaign compares with the drawn biases."""
        m = self.model
        ng = len(m.gyros)
        out = {g.channel: float(g.b_hat + g.M_hat * self.params[j]) for j, g in enumerate(m.gyros)}
        out.update({t.channel: float(self.params[2 * ng + j]) for j, t in enumerate(m.tans)})
        return out

    def stats(self) -> dict:
        """Run statistics for summary.json: samples, solves, the acceleration bound [rad/s^2] (None: none),
        parameter estimates and their s.d., solve times."""
        st = np.array(self.solve_times) if self.solve_times else np.zeros(0)
        return {"estimator": "window", "samples": self.k, "solves": self.solves, "every": self.every,
                "accel_max": self.model.accel_max,
                "failed_solves": self.failed, "last_failure": self.notes,
                "params": {k: float(v) for k, v in zip(self.model.param_names, self.params)},
                "sd": {k: float(v) for k, v in self.sd.items()},
                "solve_s": {"median": float(np.median(st)) if st.size else math.nan,
                            "max": float(st.max()) if st.size else math.nan}}
