"""The table's inverse dynamics written from fmu/readme.md's equations (no CasADi, no FMU).

Shared by the profile tests as the independent statement of the current and command voltage a motion
needs; parameters by the names of :meth:`ratetable.profiles.SymbolicPlant.params`.
"""

from __future__ import annotations

import numpy as np

__all__ = ["hand_inverse"]


def hand_inverse(P, phi, w, a, j):
    """Current and command voltage for the motion (phi, w, a, j), written from the readme's equations."""
    p = P["motor.p_lim"]
    psi = [P[f"psi_cog[{k}]"] for k in (1, 2, 3)]
    Tc = [P[f"T_cog[{k}]"] for k in (1, 2, 3)]
    N = P["N_cog"]
    tau_f = -(P["c_v"] * w + (P["T_C"] + (P["T_S"] - P["T_C"]) * np.exp(-(w / P["w_S"]) ** 2)) * np.tanh(w / P["w_eps"]))
    dtau_f = -(P["c_v"] + (P["T_C"] + (P["T_S"] - P["T_C"]) * np.exp(-(w / P["w_S"]) ** 2))
               * (1 - np.tanh(w / P["w_eps"]) ** 2) / P["w_eps"]
               + (P["T_S"] - P["T_C"]) * np.exp(-(w / P["w_S"]) ** 2) * (-2 * w / P["w_S"] ** 2)
               * np.tanh(w / P["w_eps"]))
    tau_c = sum(T * np.sin((k + 1) * N * phi + ps) for k, (T, ps) in enumerate(zip(Tc, psi)))
    dtau_c = sum(T * (k + 1) * N * np.cos((k + 1) * N * phi + ps) for k, (T, ps) in enumerate(zip(Tc, psi)))
    # J a = kt i + tau_f + tau_c  ->  i;   J j = kt di + dtau_f a + dtau_c w  ->  di
    i = (P["J"] * a - tau_f - tau_c) / P["kt"]
    di = (P["J"] * j - dtau_f * a - dtau_c * w) / P["kt"]
    # L di = sat(v) - R_lim (i - sat(i)) - R i - ke w  ->  sat(v) = s  ->  v = s / (1 - (s/V)^p)^(1/p)
    sat_i = i / (1 + (i / P["I_max"]) ** p) ** (1 / p)
    s = P["L"] * di + P["R_lim"] * (i - sat_i) + P["R"] * i + P["ke"] * w
    with np.errstate(invalid="ignore"):
        v = s / (1 - (s / P["V_max"]) ** p) ** (1 / p)
    return i, v
