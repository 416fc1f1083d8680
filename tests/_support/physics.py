"""The table ODE and sensor equations written out by hand (no FMU, no CasADi).

An independent statement of ``modelica/RateTable`` (Tables/DirectDriveTable,
Components/TorqueMotor, BearingFriction, Cogging, Inertia, Sensors/*) for
verification: the tests and ``bench/closed_loop.py`` compare the FMU plant
against it.  Parameters are the FMU's, by FMU name (take them from the
model description's start values, :attr:`ratetable.plant.Plant.parameters`).
State ``x = (phi, w, i)``: platform angle [rad], rate [rad/s], motor current
[A]; inputs ``u`` by FMU input name.
"""

from __future__ import annotations

import math
from typing import Mapping

#: standard gravity [m/s2] (CGPM 1901), restated here so the oracle shares no code with the product
G0 = 9.80665

__all__ = ["rhs", "outputs", "STATE_NAMES"]

STATE_NAMES = ("platform.phi", "platform.w", "motor.i")


def _sat(x: float, x_max: float, p: float) -> float:
    # sat(x, X) = x / (1 + (x/X)^p)^(1/p)   (p even)
    return x / (1.0 + (x / x_max) ** p) ** (1.0 / p)


def _derivs(x, u: Mapping[str, float], p: Mapping[str, float]) -> tuple[float, float, float]:
    phi, w, i = float(x[0]), float(x[1]), float(x[2])
    pl = p["motor.p_lim"]
    # v_amp = sat(v, V_max) - R_lim (i - sat(i, I_max))
    v_amp = _sat(u["v_cmd"], p["V_max"], pl) - p["R_lim"] * (i - _sat(i, p["I_max"], pl))
    # L di/dt = v_amp - R i - ke w
    di = (v_amp - p["R"] * i - p["ke"] * w) / p["L"]
    # tau_f = -(c_v w + (T_C + (T_S - T_C) exp(-(w/w_S)^2)) tanh(w/w_eps))
    tau_f = -(p["c_v"] * w + (p["T_C"] + (p["T_S"] - p["T_C"]) * math.exp(-(w / p["w_S"]) ** 2))
              * math.tanh(w / p["w_eps"]))
    # tau_cog = sum_k T_cog[k] sin(k N_cog phi + psi_cog[k])
    tau_cog = sum(p[f"T_cog[{k}]"] * math.sin(k * p["N_cog"] * phi + p[f"psi_cog[{k}]"]) for k in (1, 2, 3))
    # J dw/dt = kt i + tau_f + tau_cog + tau_dist
    dw = (p["kt"] * i + tau_f + tau_cog + u.get("tau_dist", 0.0)) / p["J"]
    return w, dw, di


def rhs(x, u: Mapping[str, float], p: Mapping[str, float]) -> list[float]:
    """dx/dt = f(x, u, p) for ``x = (phi, w, i)``."""
    return list(_derivs(x, u, p))


def outputs(x, u: Mapping[str, float], p: Mapping[str, float]) -> dict[str, float]:
    """The eight FMU outputs at state ``x`` with inputs ``u`` (sensor equations of fmu_interface)."""
    phi, w, i = float(x[0]), float(x[1]), float(x[2])
    _, a, _ = _derivs(x, u, p)
    # dA0(phi) = sum_k A[k] cos(k phi) + B[k] sin(k phi)
    d_a0 = sum(p[f"enc_A[{k}]"] * math.cos(k * phi) + p[f"enc_B[{k}]"] * math.sin(k * phi) for k in (1, 2, 3, 4))
    return {
        "phi": phi,
        "w": w,
        "a": a,
        "i_motor": i,
        "enc_phi": phi + d_a0 + u.get("n_enc", 0.0),
        # gyro_w = M_g cos(mis_g) w + b_g + n_gyro
        "gyro_w": p["M_g"] * math.cos(p["mis_g"]) * w + p["b_g"] + u.get("n_gyro", 0.0),
        # acc_t = M_t K_t r a / g + b_t + n_at
        "acc_t": p["M_t"] * p["K_t"] * p["r"] * a / G0 + p["b_t"] + u.get("n_at", 0.0),
        # acc_c = M_c K_c r w^2 / g + b_c + n_ac
        "acc_c": p["M_c"] * p["K_c"] * p["r"] * w * w / G0 + p["b_c"] + u.get("n_ac", 0.0),
    }
