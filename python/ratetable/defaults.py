"""Every default of a run and every name a config may choose from, in one place.

A leaf module (pure data, no imports): the config layer
(:mod:`ratetable.config.schema`) declares its keys with these defaults and
choices, and the runtime packages (plant, loop, control, fusion) take their
keyword defaults from here, so neither depends on the other and nothing else
writes these numbers.  A test holds the runtime registries (solvers, fusion
methods, source kinds) equal to the names declared here.  Units are those of
the config file (rates in deg/s at the edge, SI otherwise).
"""

from __future__ import annotations

__all__ = ["LOOP", "CONTROLLER", "SENSORS", "FUSION", "RUN", "REFERENCE", "SEGMENT", "DISTURBANCE",
           "GATE", "FUSION_ML", "CONTROLLER_LAW", "SOURCE", "SOURCE_KINDS", "SOURCE_LOOPS", "SOLVERS", "RK4_BACKENDS", "FEEDBACKS",
           "FUSION_METHODS", "FUSION_ONLINE", "FUSION_LSQ", "FUSION_PM", "VALIDATION", "ESTIMATORS",
           "SENSOR_KINDS", "SENSOR_EXTRA", "FMU_INTERFACE"]

#: Tail probability of each law outside its plausible interval: the fusion blocks' consistency gate.
GATE = 1e-9

#: ``[source] kind`` values: the table the loop talks to (:mod:`ratetable.source`).
SOURCE_KINDS = ("fmu", "recorded", "remote")
#: ``[source] loop`` values of a remote table: the host closes the rate loop, or the table's own controller does.
SOURCE_LOOPS = ("host", "table")
#: Plant integrators of an FMU source (:data:`ratetable.plant.solvers.SOLVERS`).
SOLVERS = ("rk4", "cvode", "cs")
#: Implementations of the RK4 integrator.
RK4_BACKENDS = ("c", "python")
#: What the controller may feed back: the gyro reading, the true rate (simulation only), the fused estimate.
FEEDBACKS = ("gyro_w", "w", "w_est")
#: Per-sample fusion blocks (:data:`ratetable.fusion.METHODS`).
FUSION_METHODS = ("lsq", "ml", "pm")
#: Built-in streaming estimators, ``[fusion] estimator`` (:func:`ratetable.estimators.stream.estimator_names`).
ESTIMATORS = ("per-sample", "kalman", "window")
#: Sensor kinds, ``[sensors.<name>] kind`` (:data:`ratetable.sensors.KINDS`).
SENSOR_KINDS = ("encoder", "gyro", "tangential", "centripetal")

#: ``[source]``: the table the loop talks to.
SOURCE = {
    "kind": "fmu",             # "fmu" (simulated) | "recorded" (a run folder) | "remote" (a table controller)
    "fmu": "",                 # table FMU file; "": ratetable's own FMU (built on first use)
    "recording": "",           # recorded table: the run folder played back
    "address": "",             # remote table: host:port
    "loop": "host",            # remote table: "host" (we close the rate loop) | "table" (its controller does)
    "max_lag_s": 0.5,          # remote table, free-running host loop: stop when this far behind [s of table time]
    "map": {},                 # [source.map]: ratetable interface name -> the FMU's own name (w = "table.speed")
}

#: The table FMU interface (docs/bring-your-own-fmu.md): name -> (causality, unit, meaning).  A user's FMU
#: with other names maps them in ``[source.map]``; only these names can be mapped.
FMU_INTERFACE = {
    "v_cmd": ("input", "V", "the loop's command (required)"),
    "tau_dist": ("input", "N.m", "disturbance torque ([disturbance] torque)"),
    "phi": ("output", "rad", "true angle (recorded; per-step encoder noise, sensors of a plant-only FMU)"),
    "w": ("output", "rad/s", "true rate (recorded; [loop] feedback = \"w\"; the initial rate)"),
    "a": ("output", "rad/s2", "true angular acceleration (recorded; sensors of a plant-only FMU)"),
    "i_motor": ("output", "A", "motor current (current-limit events, with the parameter I_max)"),
    "enc_phi": ("output", "rad", "encoder reading (an FMU with its own sensors)"),
    "gyro_w": ("output", "rad/s", "gyro reading (an FMU with its own sensors)"),
    "acc_t": ("output", "1", "tangential accelerometer reading [g] (an FMU with its own sensors)"),
    "acc_c": ("output", "1", "centripetal accelerometer reading [g] (an FMU with its own sensors)"),
    "n_enc": ("input", "rad", "encoder noise input (an FMU with its own sensors)"),
    "n_gyro": ("input", "rad/s", "gyro noise input (an FMU with its own sensors)"),
    "n_at": ("input", "1", "tangential accelerometer noise input [g] (an FMU with its own sensors)"),
    "n_ac": ("input", "1", "centripetal accelerometer noise input [g] (an FMU with its own sensors)"),
    "I_max": ("parameter", "A", "amplifier current limit (current-limit events)"),
    "r": ("parameter", "m", "accelerometers' radius (else [sensors] r)"),
}

#: ``[loop]``: sampling and integration.
LOOP = {
    "rate": 1000.0,            # Hz, controller and sampling rate
    "solver": "rk4",           # "rk4" (fixed step, fast) | "cvode" (adaptive, tight tolerance) | "cs" (the FMU's own, Co-Simulation)
    "rk4_max_step": 2.5e-4,    # s, largest RK4 substep (resolves L/R = 1 ms; see docs/closed_loop.md)
    "rk4_backend": "c",        # "c" (compiled helper) | "python"
    "cvode_rtol": 1e-8,        # CVODE relative tolerance
    "cvode_atol": 1e-12,       # CVODE absolute tolerance (all states)
    "feedback": "gyro_w",      # measurement the controller feeds back: "gyro_w" | "w" | "w_est" (fused)
    "compiled": True,          # a built-in law inside the C period loop where it applies (docs/closed_loop.md)
}

#: ``[controller]``: the built-in discrete PI rate controller with anti-windup.
CONTROLLER = {
    "kind": "pi",              # "pi" | "pid" | "lqr" (pid/lqr gains: ratetable design)
    "mode": "rate",            # "rate" | "position" (angle kept in step with the reference)
    "kp": 80.0,                # V/(rad/s)
    "ki": 1600.0,              # V/rad  (integral time kp/ki = 50 ms)
    "v_limit": 45.0,           # V, command clamp (below the amplifier's V_max = 48 V)
    "t_track": 0.05,           # s, back-calculation tracking time constant
    "feedforward": True,       # add the profile's v_ff when the reference is a profile CSV
}

#: ``[sensors]``: virtual-sensor errors.
SENSORS = {
    "enabled": True,           # false: noise-free sensors (noise inputs 0, FMU's own sensor parameters)
    "seed": 1,                 # RNG seed of the per-run draws and the noise (ratetable.sensors.SensorRun)
    "long_time": True,         # gyros' and accelerometers' bias instability and rate random walk (IEEE 952)
    "gyro": "nav-fog",         # grade names of ratetable.sensors.GRADES
    "acc_t": "servo-qa2000",
    "acc_c": "servo-qa2000",
    "encoder": "encoder-0.3as",
    "r": 0.0,                  # m, accelerometers' radius on a table FMU without sensors (0: the FMU's parameter r)
    "encoder_calibration": None,  # summary.json of `ratetable calibrate-encoder` (absent: the grade's dA0)
}

#: One ``[sensors.<name>]`` table: a sensor the FMU does not have (readings from the Python sensor model).
SENSOR_EXTRA = {
    "fuse": True,              # fused into w_est (with [fusion]'s own switches for the FMU's sensors)
}

#: ``[fusion]``: the fused rate estimate in the loop (``ratetable.fusion.online``), used when
#: ``[loop] feedback = "w_est"``.
FUSION = {
    "estimator": "per-sample", # streaming estimator (ratetable.estimators.stream registry)
    "method": "pm",            # "lsq" | "ml" | "pm" (ratetable.fusion.METHODS), of the per-sample estimator
    "gyro": True,              # the FMU's sensors fused ([sensors.<name>] fuse: the extra ones)
    "encoder": True,
    "acc_t": True,
    "acc_c": True,
    "gate": GATE,              # tail probability of each law outside its plausible interval
    "drop_ratio": 100.0,       # leave out a sensor whose law's std exceeds this times the smallest
    "clk_bound": 0.0,          # bound of the reference clock's relative error [1]
    "kalman_jerk_psd": 1.0,    # rad^2/s^5: white-jerk PSD of the Kalman estimator's motion model
    "window_every": 100,       # periods per window solve of the window estimator (10 Hz at 1 kHz)
    "window_accel_psd": 1.0,   # rad^2/s^3: rate random-walk PSD of the window estimator's motion model
    "window_accel_max": None,  # rad/s^2: bound |a| <= a_max of the window estimator's motion model (None: none)
    "window_scale_factor": True,  # the window estimator estimates the gyros' scale-factor errors
}

#: Keyword defaults of the per-sample fusion in the loop (``ratetable.fusion.online.FusedRateEstimator``).
FUSION_ONLINE = {
    "method": FUSION["method"],
    "r": 0.1,                  # m, accelerometer radius when no table states it
    "w0": 0.0,                 # rad/s, known rate at sample 0 (the table at rest)
    "gate": FUSION["gate"],
    "drop_ratio": FUSION["drop_ratio"],
    "clk_bound": FUSION["clk_bound"],
    "max_blocks": 512,         # fusion blocks kept in the cache (one per combination of law bins)
}

#: Keyword defaults of the least-squares block (``ratetable.fusion.lsq``).
FUSION_LSQ = {
    "gate": GATE,              # tail probability of the consistency gate
}

#: Keyword defaults of the posterior-mean block (``ratetable.fusion.posterior``).
#: ML fusion block (ratetable.fusion.ml): gate, flat-top tolerance [nats], grid limits, refinement steps.
FUSION_ML = {
    "gate": GATE,              # tail probability of each law outside its plausible interval
    "flat_tol": 1e-6,          # nats below the maximum that still count as the top (midpoint of a flat top)
    "max_grid": 257,           # screening points at most
    "tie_margin": 1.0,         # nats: two modes closer than this are a tie (flagged ambiguous)
    "newton_steps": 5,         # refinement steps around the best screen point
    "crossing_steps": 5,       # bisection steps of the likelihood interval's ends
    "interval": True,          # compute the likelihood interval
    "backend": "c",            # "c" (kernel) | "numpy" (reference)
}

#: Designed control laws (ratetable.control.make_controller): keys whose absence means these values.
CONTROLLER_LAW = {
    "angle_feedback": "enc_phi",  # angle measurement of the position mode
    "ff_lead": 0.0,            # s, lead of the model feed-forward
    "profile_lead": 0.0,       # s, lead of a profile's v_ff
    "d_weight": 1.0,           # 1, reference weight in the PID's derivative
}

FUSION_PM = {
    "gate": GATE,
    "grid_spacing": 1.0,       # screening grid spacing [feature scales of the sharpest law]
    "fine_spacing": 0.25,      # quadrature spacing [feature scales]
    "max_grid": 257,           # screening points per sample, at most
    "max_fine": 1025,          # quadrature points per sample, at most
    "backend": "c",            # "c" (compiled kernel) | "numpy"
    "mass_drop": 40.0,         # nats below the maximum left out of the integrals
}

#: ``ratetable validate-fusion``: the default study (``ratetable.fusion.validation``).
VALIDATION = {
    "rates_dps": (0.001, 0.01, 0.1, 1.0, 10.0, 100.0),   # true rates [deg/s]
    "gyros": ("nav-fog", "tactical-fog"),                # gyro grades
    "T0s": (1e-3, 1e-2),                                 # sample periods [s]
    "tau": 0.1,                # s, time since the tangential integration started from rest
    "r": 0.1,                  # m, accelerometer radius
    "clk_bound": 1e-7,         # bound of the reference clock's relative error [1]
}

#: ``[run]``: naming and output.
RUN = {
    "name": "run",
    "out": "runs",             # parent of <timestamp>_<name>/ (relative to the working directory)
    "plots": True,
    "csv": True,               # export recording.csv from the frames at the end (frames.arrows is always written)
    "duration": None,          # s; None: the reference's duration (segments' sum, profile's end)
}

#: ``[reference]``: the rate reference.
REFERENCE = {
    "start_dps": 0.0,          # deg/s, rate before the first segment
    "settle": 1.0,             # s, start of each segment left out of its statistics (per segment: settle=)
}

#: One entry of ``[reference] segments``.
SEGMENT = {
    "kind": "hold",            # "hold": step to rate_dps and hold | "ramp": linear to rate_dps
    "label": "",               # name in reports ("" -> "<index>:<kind>", index from 0 as in the CSV segment column)
}

#: ``[disturbance]``: external torque on the platform.
DISTURBANCE = {
    "torque": 0.0,             # N.m, constant tau_dist
}
