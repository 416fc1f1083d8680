"""The windowed maximum likelihood (``[fusion] estimator = "window"``) against independent references.

* On tiny windows its maximiser equals a brute-force one: the window's negative log-likelihood written
  here by hand from the module's equations (numpy: the encoder's mixture of the reading's sector, the
  gyro's and accelerometer's Gaussian noise, the rate random walk, the bounds) minimised by L-BFGS-B
  from 50 random starts in the box; the product's objective at its solution is within 1e-6 nats of the
  best start's and its rates within 0.05 gyro noise s.d.
* The gyro bias error over independent runs shrinks with the window length L as the stated bound
  ``sd(b) = sqrt(N^2 / L + 2 sigma_e^2 / L^2)`` (angle random walk N, encoder noise sigma_e: the gyro's
  integral against the encoder's angle difference over the window) predicts: measured RMS within
  0.7-1.3 x of it at each of three lengths (40 runs each: the RMS's own s.d. ~11 %), the log-log slope
  -0.5 +- 0.15, and the estimator's own s.d. (inverse Hessian plus the uniform prior's curvature
  3 / d^2) within 10 % of ``(1 / sd(b)^2 + 3 / d^2)^(-1/2)``.
* The gain over the Kalman smoother is the encoder's law: the same window with a Gaussian encoder law
  equals the smoother, the mixture beats both.
* The streaming form in the closed loop (replay bit for bit, the bias within its s.d.), its option
  checks and lost periods.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize

from ratetable.estimators import EncoderRate, GyroRate, TangentialRate
from ratetable.estimators.window import WindowModel, WindowRateEstimator, window_ml
from ratetable.sensors import ENCODER_03, ENCODER_5, MEMS_GYRO, SERVO_ACCELEROMETER, SensorRun, SensorSuite, dA0
from ratetable.units import DEG

G = 9.80665
R_ACC = 0.1


def _frames(suite, seed, phi0, w, n, r=R_ACC):
    """Readings of a constant-rate motion from the product's sensor model (independent of the estimator)."""
    run = SensorRun(suite, seed=seed)
    t = np.arange(n) * suite.T0
    phi = phi0 + w * t
    rd = run.readings(phi, np.full(n, w), np.zeros(n), r)
    frames = [{"t": t[i], "enc_phi": rd["enc_phi"][i], "gyro_w": rd["gyro_w"][i], "acc_t": rd["acc_t"][i]}
              for i in range(n)]
    return frames, run.params


def _window_data(frames, enc):
    """Corrected encoder readings, the mixture of each reading's sector (log-weights, means, sigmas, (n, K)),
    gyro and accelerometer readings."""
    z = np.array([f["enc_phi"] - dA0(f["enc_phi"], enc.harmonics_A, enc.harmonics_B) for f in frames])
    laws = [enc.error_law(zk) for zk in z]
    K = max(len(law.weights) for law in laws)
    lw, mu, sg = np.full((len(z), K), -np.inf), np.zeros((len(z), K)), np.ones((len(z), K))
    for k, law in enumerate(laws):
        j = len(law.weights)
        lw[k, :j], mu[k, :j], sg[k, :j] = np.log(law.weights), law.means, law.sigmas
    yg = np.array([f["gyro_w"] for f in frames])
    yt = np.array([f["acc_t"] for f in frames])
    return z, (lw, mu, sg), yg, yt


def _nll_by_hand(xphys, T, q, data, gyro, acc, r=R_ACC):
    """The window's negative log-likelihood (module docstring), typed from the equations, and its gradient."""
    z, (lw, mu, sg), yg, yt = data
    n = len(z)
    phi = xphys[: n + 2]  # phi[-1 .. n]: a ghost each side
    b, s, c = xphys[n + 2:]
    w = (phi[1:-1] - phi[:-2]) / T                    # backward differences at samples 0 .. n-1
    a = (phi[2:] - 2 * phi[1:-1] + phi[:-2]) / T**2   # central second differences
    res = (z - phi[1:-1])[:, None]
    comp = lw - 0.5 * ((res - mu) / sg) ** 2 - np.log(sg)
    top = comp.max(axis=1)
    ex = np.exp(comp - top[:, None])
    f = -np.sum(top + np.log(np.sum(ex, axis=1)))
    sgg, sgt, kap = gyro.noise_sigma(T), acc.noise_sigma(T), r / G
    eg = yg - (1 + s) * w - b
    et = yt - kap * a - c
    f += np.sum(eg**2) / (2 * sgg**2) + np.sum(et**2) / (2 * sgt**2) + np.sum(a**2) * T / (2 * q)
    # gradient: d(-lse)/dphi = dlse/dres (res = z - phi), softmax-weighted component slopes
    dlse = np.sum(ex / ex.sum(axis=1, keepdims=True) * (-(res - mu) / sg**2), axis=1)
    g = np.zeros_like(xphys)
    g[1:n + 1] += dlse
    gw = -eg * (1 + s) / sgg**2
    ga = -et * kap / sgt**2 + a * T / q
    g[1:n + 1] += gw / T - 2 * ga / T**2
    g[:n] += -gw / T + ga / T**2
    g[2:n + 2] += ga / T**2
    g[n + 2] = -np.sum(eg) / sgg**2
    g[n + 3] = -np.sum(eg * w) / sgg**2
    g[n + 4] = -np.sum(et) / sgt**2
    return float(f), g


@pytest.mark.parametrize("seed, phi0_deg", [(1, 20.0), (2, 90.0), (3, 200.0)])
def test_window_equals_brute_force_maximiser(seed, phi0_deg):
    T, n, q = 1e-3, 5, 1e-2
    suite = SensorSuite(gyro=MEMS_GYRO, encoder=ENCODER_03, T0=T, long_time=False)
    frames, _ = _frames(suite, seed, phi0_deg * DEG, 1.0 * DEG, n)
    sensors = [EncoderRate(ENCODER_03, T), GyroRate(MEMS_GYRO, T), TangentialRate(SERVO_ACCELEROMETER, T, R_ACC)]
    sol = window_ml(frames, sensors, T0=T, accel_psd=q)
    assert sol.status == "Solve_Succeeded"
    d = np.array([MEMS_GYRO.bias_bound, MEMS_GYRO.sf_bound, SERVO_ACCELEROMETER.bias_bound])
    x_prod = np.concatenate([[sol.phi[0] - sol.w[0] * T], sol.phi, [sol.phi[-1] + sol.w[-1] * T],
                             [sol.params["b_gyro"], sol.params["s_gyro"], sol.params["c_tangential"]]])
    # the ghosts from the product's rate and acceleration at the ends: phi[-1] = phi[0] - T w[0],
    # phi[n] = 2 phi[n-1] - phi[n-2] + T^2 a[n-1]
    x_prod[0] = sol.phi[0] - T * sol.w[0]
    x_prod[n + 1] = 2 * sol.phi[n - 1] - sol.phi[n - 2] + T**2 * sol.a[n - 1]
    # brute force in its own scaling: angles about the corrected readings in encoder s.d., parameters by bound
    data = _window_data(frames, ENCODER_03)
    z = data[0]
    zx = np.concatenate([[z[0] - (z[1] - z[0])], z, [z[-1] + (z[-1] - z[-2])]])
    se = math.sqrt(ENCODER_03.error_law().var())

    def phys(u):
        return np.concatenate([zx + se * u[: n + 2], d * u[n + 2:]])

    scale = np.concatenate([np.full(n + 2, se), d])

    def obj(u):
        f, g = _nll_by_hand(phys(u), T, q, data, MEMS_GYRO, SERVO_ACCELEROMETER)
        return f, g * scale

    # the hand gradient is the hand objective's (central differences)
    u1 = np.random.default_rng(0).uniform(-1, 1, n + 5)
    num = np.array([(obj(u1 + 1e-6 * e)[0] - obj(u1 - 1e-6 * e)[0]) / 2e-6 for e in np.eye(n + 5)])
    assert np.allclose(num, obj(u1)[1], rtol=1e-4, atol=1e-4 * np.abs(num).max())

    rng = np.random.default_rng(seed)
    bounds = [(None, None)] * (n + 2) + [(-1, 1)] * 3
    best = None
    for _ in range(50):
        u0 = np.concatenate([rng.uniform(-4, 4, n + 2), rng.uniform(-1, 1, 3)])
        r = minimize(obj, u0, jac=True, method="L-BFGS-B", bounds=bounds, options={"maxiter": 5000, "ftol": 1e-15,
                                                                          "gtol": 1e-10})
        if best is None or r.fun < best.fun:
            best = r
    f_prod = _nll_by_hand(x_prod, T, q, data, MEMS_GYRO, SERVO_ACCELEROMETER)[0]
    assert f_prod <= best.fun + 1e-6, (f_prod, best.fun)
    xb = phys(best.x)
    wb = (xb[1:n + 1] - xb[:n]) / T
    sg = MEMS_GYRO.noise_sigma(T)
    assert np.max(np.abs(wb - sol.w)) < 0.05 * sg, (wb - sol.w) / sg
    # the bias is identified only with the scale factor at this constant rate: b + s w agrees
    assert abs((xb[n + 2] + xb[n + 3] * wb.mean()) - (sol.params["b_gyro"] + sol.params["s_gyro"] * sol.w.mean())) \
        < 0.05 * sg
    assert all(abs(v) <= bd * (1 + 1e-9) for v, bd in zip(x_prod[n + 2:], d))


def test_bias_error_shrinks_with_the_window_as_the_bound_says():
    T, w = 0.02, 0.1 * DEG
    suite = SensorSuite(gyro=MEMS_GYRO, encoder=ENCODER_5, T0=T, long_time=False)
    sensors = [EncoderRate(ENCODER_5, T), GyroRate(MEMS_GYRO, T)]
    # at a constant rate the scale factor is not identified apart from the bias: held at 0, b absorbs s w
    model = WindowModel(sensors, T0=T, accel_psd=1e-8, scale_factor=False)
    se = math.sqrt(ENCODER_5.error_law().var())
    N = MEMS_GYRO.arw
    lengths, measured, predicted, reported = (4.0, 16.0, 64.0), [], [], []
    for i, L in enumerate(lengths):
        n = int(round(L / T))
        err, sds = [], []
        for m in range(40):
            frames, p = _frames(suite, 1000 * i + m, 0.5 + 0.01 * m, w, n)
            sol = model.solve(frames)
            assert sol.status == "Solve_Succeeded"
            # the true bias of the gyro model (gyro_w = M cos(mis) w + b + n): b_g, plus the scale-factor
            # and misalignment terms at this constant rate, which the window cannot tell apart from it
            b_eff = p["b_g"] + (p["M_g"] * math.cos(p["mis_g"]) - 1.0) * w
            err.append(sol.params["b_gyro"] - b_eff)
            sds.append(sol.sd["b_gyro"])
        measured.append(math.sqrt(np.mean(np.square(err))))
        predicted.append(math.sqrt(N**2 / L + 2 * se**2 / L**2))
        reported.append(float(np.median(sds)))
    d = MEMS_GYRO.bias_bound
    with_prior = 1 / np.sqrt(1 / np.square(predicted) + 3 / d**2)
    ratio = np.array(measured) / np.array(predicted)
    assert np.all((ratio > 0.7) & (ratio < 1.3)), (measured, predicted)
    slope = np.polyfit(np.log(lengths), np.log(measured), 1)[0]
    assert abs(slope + 0.5) < 0.15, slope
    rep = np.array(reported) / with_prior
    assert np.all(np.abs(rep - 1) < 0.1), (reported, predicted)


def test_window_in_the_closed_loop_replays_and_pins_the_gyro_bias(table_fmu):
    """The streaming form as the loop's estimator (FMU plant, virtual sensors, feedback on w_est).

    Its recorded estimates are reproduced by replaying the recorded readings through a fresh
    estimator; it answers every period; after 2 s its gyro-bias estimate is within 3 of its own s.d.
    of the run's true effective bias, that s.d. is within 30 % of the bound N / sqrt(t) (with the
    uniform prior's curvature 3 / d^2, as the estimator reports it), and the
    mean rate error over the last second is within 3 x sqrt(N^2 / t + N^2 / 1 s) of zero.
    """
    from ratetable.estimators import suite_estimators
    from ratetable.estimators.stream import make_estimator
    from ratetable.loop.controllers import PIRateController
    from ratetable.loop.runner import LoopRunner
    from ratetable.plant import Plant
    from ratetable.source.fmu_table import FmuTable
    from ratetable.source.noise import SensorNoise, make_suite

    dt, w_hold, t_end = 1e-3, 1.0 * DEG, 2.0
    s = make_suite(dt, "mems-adis16495", "servo-qa2000", "servo-qa2000", "encoder-5as")

    def ref(t):
        return w_hold * min(t / 0.2, 1.0)

    def build(r):
        return make_estimator("window", list(suite_estimators(s, r).values()), T0=dt, w0=0.0, every=100,
                              scale_factor=False)

    with Plant(table_fmu) as p:
        noise = SensorNoise(s, seed=3)
        table = FmuTable(p, noise=noise)
        r = table.properties["r"]
        est = build(r)
        rec = LoopRunner(table, PIRateController(ref, dt, feedback="w_est"), estimator=est).run(t_end)
        prm = dict(noise.run.params)
    cols = {c: rec[c] for c in ("enc_phi", "gyro_w", "acc_t", "acc_c")} | {"t": rec.t}
    assert np.array_equal(build(r).replay(cols), rec["w_est"])
    assert np.all(np.isfinite(rec["w_est"]))
    assert est.solves == int(round(t_end / dt)) // 100
    b_eff = prm["b_g"] + (prm["M_g"] * math.cos(prm["mis_g"]) - 1.0) * w_hold
    N = MEMS_GYRO.arw
    sd = est.sd["b_gyro"]
    assert abs(est.params[0] - b_eff) < 3 * sd, (est.params[0], b_eff, sd)
    bound = 1 / math.sqrt(t_end / N**2 + 3 / MEMS_GYRO.bias_bound**2)
    assert abs(sd / bound - 1) < 0.3, (sd, bound)
    late = rec.t >= t_end - 1.0
    err = float(np.mean((rec["w_est"] - rec["w"])[late]))
    assert abs(err) < 3 * math.sqrt(N**2 / t_end + N**2 / 1.0), err


def test_window_options_are_checked():
    from ratetable.errors import ConfigError

    T = 1e-3
    sensors = [EncoderRate(ENCODER_5, T), GyroRate(MEMS_GYRO, T)]
    with pytest.raises(ConfigError, match="unknown option"):
        WindowRateEstimator(sensors, T0=T, jerk_psd=1.0)
    with pytest.raises(ConfigError, match="every must be an integer >= 3"):
        WindowRateEstimator(sensors, T0=T, every=2)
    with pytest.raises(ConfigError, match="accel_psd must be > 0"):
        WindowRateEstimator(sensors, T0=T, accel_psd=-1.0)


def test_lost_periods_are_skipped_and_the_rate_held():
    T = 1e-3
    suite = SensorSuite(gyro=MEMS_GYRO, encoder=ENCODER_5, T0=T, long_time=False)
    frames, _ = _frames(suite, 5, 0.3, 0.5 * DEG, 30)
    est = WindowRateEstimator([EncoderRate(ENCODER_5, T), GyroRate(MEMS_GYRO, T)], T0=T, every=10)
    out = []
    for k, f in enumerate(frames):
        out.append(est.skip(f) if 12 <= k < 15 else est.update(f))
    assert est.solves == 3
    assert all(math.isfinite(e.w) for e in out)
    assert "held" in out[12].flags and out[12].w == out[11].w
    assert out[12].status == {"encoder": "missing", "gyro": "missing"}
    assert out[15].status == {"encoder": "used", "gyro": "used"}


def test_the_gain_over_the_kalman_smoother_is_the_encoder_law():
    """Mean rate over 1 s windows at 0.01 deg/s (nav FOG, 0.3-arcsec encoder, bimodal sectors): the window
    with the encoder's true mixture beats its Gaussian twin (the same window, the encoder law replaced by a
    normal of the same variance) by at least 20 % RMS over 12 runs, and the twin is within 15 % of the
    Kalman RTS smoother of the same frames (measured: 0.057 % / 0.100 % / 0.0995 % of the rate)."""
    import dataclasses

    from ratetable.estimators import suite_estimators
    from ratetable.estimators.kalman import KalmanRateEstimator
    from ratetable.sensors import NAV_FOG
    from ratetable.sensors.angular_law import AngularLaw
    from ratetable.stats import Normal

    T, n, w = 1e-3, 1000, 0.01 * DEG
    suite = SensorSuite(gyro=NAV_FOG, encoder=ENCODER_03, T0=T)
    ests = suite_estimators(suite, R_ACC)
    sensors = [ests["encoder"], ests["gyro"], ests["tangential"]]
    sd = math.sqrt(ENCODER_03.error_law().var())
    twin = dataclasses.replace(ENCODER_03, random_law=AngularLaw(
        default=Normal(0.0, math.sqrt(sd**2 - ENCODER_03.quantum**2 / 12))))
    mix, gauss = WindowModel(sensors, T0=T), WindowModel([EncoderRate(twin, T), *sensors[1:]], T0=T)
    err = {"mix": [], "gauss": [], "ks": []}
    L = (n - 1) * T
    for s in range(12):
        run = SensorRun(suite, seed=100 + s)
        t = np.arange(n) * T
        rd = run.readings(0.2 + 0.4 * s + w * t, np.full(n, w), np.zeros(n), R_ACC)
        frames = [{"t": t[i], "enc_phi": rd["enc_phi"][i], "gyro_w": rd["gyro_w"][i], "acc_t": rd["acc_t"][i]}
                  for i in range(n)]
        for k, m in (("mix", mix), ("gauss", gauss)):
            sol = m.solve(frames)
            err[k].append((sol.phi[-1] - sol.phi[0]) / L - w)
        xs, _ = KalmanRateEstimator(sensors, T0=T, w0=w, w0_sd=1e-2).smooth(frames, w0=w)
        err["ks"].append((xs[-1, 0] - xs[0, 0]) / L - w)
    rms = {k: math.sqrt(np.mean(np.square(v))) for k, v in err.items()}
    assert rms["mix"] < 0.8 * rms["gauss"], rms
    assert abs(rms["gauss"] / rms["ks"] - 1) < 0.15, rms


_POSITION_RUN = """
[run]
name = "phi-est"
[loop]
rate = 1000
feedback = "{feedback}"
[controller]
kind = "pi"
mode = "position"
kp = 80.0
ki = 1600.0
angle_feedback = "phi_est"
feedforward = false
[fusion]
estimator = "{estimator}"
acc_c = false
[sensors]
enabled = true
seed = 21
gyro = "nav-fog"
encoder = "encoder-0.3as"
[reference]
settle = 0.0
segments = [
  {{kind = "ramp", rate_dps = 0.01, duration = 0.2}},
  {{kind = "hold", rate_dps = 0.01, duration = 2.5}},
]
"""


def test_the_window_angle_fed_back_beats_the_encoder_reading_and_replays(table_fmu):
    """The position PI on the window's angle (``angle_feedback = "phi_est"``), FMU plant, nav FOG, 0.3-arcsec
    encoder, 0.01 deg/s: over the settled part (after 0.7 s, ~20 solves) the RMS of ``phi_est - phi`` is below
    half the encoder's per-reading error s.d. ``sigma_e`` (its law over the circle; the run's own calibrated
    readings ``enc_phi - dA0 - phi`` within 20 % of it, the independent reference).  Between solves the angle
    is the gyro's integral, so its mean-square error grows by the angle random walk: MSE at the last period of
    a cycle minus MSE at its first within 0.35-2.5 x of ``N^2 (every - 1) T`` (a chi-square of ~20 cycles,
    its s.d. ~0.3 relative).  A fresh estimator replayed on the recorded readings gives ``w_est`` and
    ``phi_est`` bit for bit."""
    from ratetable.compose import build_run
    from ratetable.config.loader import loads
    from ratetable.sensors import NAV_FOG

    T = 1e-3
    with build_run(loads(_POSITION_RUN.format(feedback="w_est", estimator="window"), "<t>"),
                   fmu_path=table_fmu) as run_:
        rec = run_.execute()
        est = run_.estimator
        # replay: a fresh run of the same estimator on the recorded readings
        chans = est.channels_read()
        est.reset()
        w_again, phi_again = [], []
        for row in zip(rec.t.tolist(), *(np.asarray(rec[c]).tolist() for c in chans)):
            frame = dict(zip(("t", *chans), row))
            w_again.append(est.update_rate(frame))
            phi_again.append(est.angle())
    assert np.array_equal(np.array(w_again), rec["w_est"])
    assert np.array_equal(np.array(phi_again), rec["phi_est"])
    k = np.arange(rec.t.size)
    late = k >= 700
    e = (rec["phi_est"] - rec["phi"]) / (DEG / 3600)
    enc = np.asarray(rec["enc_phi"])
    z = enc - dA0(enc, ENCODER_03.harmonics_A, ENCODER_03.harmonics_B)
    e_enc = (z - rec["phi"]) / (DEG / 3600)
    sigma_e = math.sqrt(ENCODER_03.error_law().var()) / (DEG / 3600)
    assert abs(float(np.sqrt(np.mean(e_enc[late] ** 2))) / sigma_e - 1) < 0.2
    rms = float(np.sqrt(np.mean(e[late] ** 2)))
    assert rms < 0.5 * sigma_e, (rms, sigma_e)
    # the solve is in the update of the period that completes a window: periods every-1, 2 every-1, ...
    every = est.every
    first = late & (k % every == every - 1)
    last = late & (k % every == every - 2)
    growth = float(np.mean(e[last] ** 2) - np.mean(e[first] ** 2)) * (DEG / 3600) ** 2
    arw = NAV_FOG.arw ** 2 * (every - 1) * T
    print(f"phi_est rms {rms:.4f} as, sigma_e {sigma_e:.4f} as, growth / N^2 (every - 1) T = {growth / arw:.2f}")
    assert 0.35 < growth / arw < 2.5, (growth, arw)


@pytest.mark.parametrize("feedback, estimator, pattern", [
    ("gyro_w", "window", r"\[controller\] angle_feedback: 'phi_est' .* needs \[loop\] feedback = 'w_est'"),
    ("w_est", "kalman", r"\[controller\] angle_feedback: 'phi_est' needs an estimator with an angle.*'kalman'"),
])
def test_phi_est_without_an_angle_estimator_is_refused(table_fmu, feedback, estimator, pattern):
    from ratetable.compose import build_run
    from ratetable.config.loader import loads
    from ratetable.errors import ConfigError

    with pytest.raises(ConfigError, match=pattern):
        build_run(loads(_POSITION_RUN.format(feedback=feedback, estimator=estimator), "<t>"), fmu_path=table_fmu)


def test_the_loop_refuses_phi_est_without_an_angle():
    """The loop runner itself (no config): a law on ``phi_est`` with no estimator, or one without ``angle()``."""
    from ratetable.control.controllers import PositionPIController
    from ratetable.errors import ConfigError
    from ratetable.estimators.kalman import KalmanRateEstimator
    from ratetable.loop.runner import LoopRunner

    T = 1e-3
    law = PositionPIController(lambda t: 0.0, T, kp=80.0, ki=1600.0, angle_feedback="phi_est", feedforward="none")
    with pytest.raises(ConfigError, match="angle feedback 'phi_est'.*None has none"):
        LoopRunner(None, law)
    kf = KalmanRateEstimator([EncoderRate(ENCODER_5, T), GyroRate(MEMS_GYRO, T)], T0=T)
    with pytest.raises(ConfigError, match="KalmanRateEstimator has none"):
        LoopRunner(None, law, estimator=kf)
