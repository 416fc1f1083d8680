"""The sensor model in Python: per-run draws and sensor equations, once (mirrors the Modelica sensors).

Every simulation of the table's sensors uses these functions: the virtual
sensors (:class:`ratetable.sensors.SensorRun`, behind
``ratetable.source.noise``), the extra sensors a table source computes from
the FMU's true motion (a second gyro), and the Monte Carlo of
``ratetable validate-fusion`` (:func:`ratetable.fusion.validation.simulate`).
``tests/sensors/test_model.py`` holds them equal to the Modelica sensor
models inside the FMU (``modelica/RateTable/Sensors``, fmu/readme.md).

Per-run draws take *standard uniforms* ``u`` on ``[-1, 1]`` (who draws them,
in which order and from which seed is the caller's business: a run keys
them by sensor role, the Monte Carlo draws many runs at once), so one
function turns them into parameters for every caller:

    b = bias_bound u_b,   M = 1 + sf_bound u_M,   mis = mis_bound u_mis,   K = 1 + mount_bound u_K

Sensor equations (``n`` the per-sample noise ``sigma z``, ``r`` the radius):

    encoder      enc_phi = Q(phi + dA0(phi) + e)           e ~ the grade's angle law, Q: round to the quantum
    gyro         gyro_w  = M_g cos(mis_g) w + b_g + n
    tangential   acc_t   = M_t K_t r a / g + b_t + n       [g]
    centripetal  acc_c   = M_c K_c r w w / g + b_c + n     [g]

The operations are written in one order and every caller gets that order
(the Monte Carlo's table is reproducible bit for bit).  ``KINDS`` names the
sensor kinds (a new kind is one entry here, its estimator in
:mod:`ratetable.estimators` and a grade); ``ROLES`` are the four sensors
the table FMU contains, with their FMU parameter names and noise inputs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ratetable.units import G0

__all__ = ["dA0", "gyro_params", "accelerometer_params", "gyro_reading", "tangential_reading",
           "centripetal_reading", "encoder_reading", "encoder_noise", "Kind", "KINDS", "ROLES", "NOISE_INPUTS", "role_kind"]


def dA0(phi, A, B):
    """Encoder systematic error [rad].

    dA0(phi) = sum_{k=1..K} A_k cos(k phi) + B_k sin(k phi)

    A Python float gives a float (plain ``math``, for per-step use; the sum
    over k taken left to right, cosines first), anything else an array.
    """
    if type(phi) is float:
        cos, sin = math.cos, math.sin
        c = A[0] * cos(phi)
        s = B[0] * sin(phi)
        for k in range(1, len(A)):
            c += A[k] * cos((k + 1) * phi)
            s += B[k] * sin((k + 1) * phi)
        return c + s
    phi = np.asarray(phi, dtype=float)
    k = np.arange(1, len(A) + 1)
    kp = phi[..., None] * k
    return np.cos(kp) @ np.asarray(A, float) + np.sin(kp) @ np.asarray(B, float)


# ----------------------------------------------------------------------- per-run draws
def gyro_params(grade, *, b, M, mis) -> dict:
    """Gyro draws from standard uniforms: ``{"b", "M", "mis"}`` (scalars or arrays)."""
    return {"b": b * grade.bias_bound, "M": 1.0 + M * grade.sf_bound, "mis": mis * grade.mis_bound}


def accelerometer_params(grade, *, b, M, K) -> dict:
    """Accelerometer draws from standard uniforms: ``{"b", "M", "K"}`` (scalars or arrays)."""
    return {"b": b * grade.bias_bound, "M": 1.0 + M * grade.sf_bound, "K": 1.0 + K * grade.mount_bound}


# ----------------------------------------------------------------------- equations
def gyro_reading(p, w, n):
    """``gyro_w = M cos(mis) w + b + n`` [rad/s]."""
    mis = p["mis"]
    return p["M"] * (math.cos(mis) if type(mis) is float else np.cos(mis)) * w + p["b"] + n


def tangential_reading(p, r: float, a, n):
    """``acc_t = M K r a / g + b + n`` [g] (``a`` the angular acceleration [rad/s^2])."""
    return p["M"] * p["K"] * r * a / G0 + p["b"] + n


def centripetal_reading(p, r: float, w, n):
    """``acc_c = M K r w w / g + b + n`` [g]."""
    return p["M"] * p["K"] * r * w * w / G0 + p["b"] + n


def _quantise(q: float, x):
    # Q(x) = q round(x / q), half to even (Python's round on a float, numpy's on arrays)
    return q * round(x / q) if type(x) is float else q * np.round(x / q)


def encoder_reading(grade, phi, e):
    """``enc_phi = Q(phi + dA0(phi) + e)`` [rad]: the true reading plus the random error, quantised."""
    reading = phi + dA0(phi, grade.harmonics_A, grade.harmonics_B) + e
    return _quantise(grade.quantum, reading) if grade.quantum > 0 else reading


def encoder_noise(grade, phi, e):
    """The FMU's noise input ``n_enc = Q(phi + dA0(phi) + e) - (phi + dA0(phi))`` [rad] (``e`` when unquantised).

    The FMU adds it to its own ``phi + dA0(phi)``, so that its ``enc_phi`` is :func:`encoder_reading`.
    """
    if not grade.quantum > 0:
        return e
    tr = phi + dA0(phi, grade.harmonics_A, grade.harmonics_B)
    return _quantise(grade.quantum, tr + e) - tr


# ----------------------------------------------------------------------- kinds and roles
@dataclass(frozen=True)
class Kind:
    """One kind of sensor: its grade class, the truth it senses, its reading's channel suffix and unit."""

    name: str
    grade: str          # grade class name (ratetable.sensors.grades)
    truth: str          # the true motion it senses: "phi", "w" or "a"
    suffix: str         # reading channel of an extra sensor: <name><suffix>
    unit: str
    description: str


#: Sensor kinds (``[sensors.<name>] kind``; the same names as ``ratetable.defaults.SENSOR_KINDS``).
KINDS = {
    "encoder": Kind("encoder", "EncoderGrade", "phi", "_phi", "rad", "angle reading"),
    "gyro": Kind("gyro", "GyroGrade", "w", "_w", "rad/s", "gyro rate reading"),
    "tangential": Kind("tangential", "AccelerometerGrade", "a", "_at", "1", "tangential acceleration [g]"),
    "centripetal": Kind("centripetal", "AccelerometerGrade", "w", "_ac", "1", "centripetal acceleration [g]"),
}

#: The table FMU's sensors: role -> (kind, reading output, noise input, FMU parameter suffix).
#: The role names key each sensor's random draws (``SensorRun``): never renamed.
ROLES = {
    "encoder": ("encoder", "enc_phi", "n_enc", ""),
    "gyro": ("gyro", "gyro_w", "n_gyro", "g"),
    "acc_t": ("tangential", "acc_t", "n_at", "t"),
    "acc_c": ("centripetal", "acc_c", "n_ac", "c"),
}

#: FMU noise input names, in the FMU's order.
NOISE_INPUTS = tuple(v[2] for v in ROLES.values())


def role_kind(role: str) -> str:
    """The kind of one of the FMU's sensor roles."""
    return ROLES[role][0]
