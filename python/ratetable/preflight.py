"""Pre-run checks of a run config against the plant it will run on (called by :mod:`ratetable.compose`).

Each check needs a runtime object the config layer must not build (the FMU's
declared ranges, its Jacobian, its parameter values) and names the place in
the config (``<file>: [section] key``) when it refuses:

* :func:`check_plant_values`: ``[plant]`` values against the ranges the FMU's
  model description declares (:mod:`ratetable.ranges`; ours come from the
  Modelica source, a user's FMU brings its own);
* :func:`check_rk4_step`: the RK4 substep against the plant's poles at its
  start state;
* :func:`check_reachable`: the reference's largest rate against the table's
  top speed;
* :func:`rk4_limit_warning` (after the run): the RK4 substep against the
  electrical pole inside the amplifier's current limit, at the largest
  current the run recorded.

docs/closed_loop.md ("Run config") states the rules and their limits.
"""

from __future__ import annotations

import numpy as np

from ratetable.config.schema import RunConfig
from ratetable.errors import ConfigError

__all__ = ["check_plant_values", "check_rk4_step", "check_reachable", "rk4_limit_warning", "RK4_MODE_ERROR"]

#: :func:`rk4_limit_warning` warns when RK4's one-step factor for the electrical mode, ``R(-z)``, differs from
#: the exact ``exp(-z)`` by more than this fraction (from z = h |lambda| = 0.9; at the default substep and
#: R = 2 Ohm, z = 0.25 and the difference is 1e-5).
RK4_MODE_ERROR = 0.01


def _rk4_gain(z):
    """RK4's one-step amplification factor ``1 + z + z^2/2 + z^3/6 + z^4/24`` for ``y' = lambda y``, ``z = h
    lambda``."""
    return 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24


def check_plant_values(cfg: RunConfig, ranges, fmu_name: str) -> None:
    """``[plant]`` values against the parameter ranges the FMU declares (its model description's
    ``min``/``max``; ours come from the Modelica source): ConfigError naming file, section and key,
    one line per bad value."""
    from ratetable.ranges import range_problems

    bad = range_problems(cfg.plant, ranges)
    if bad:
        raise ConfigError("\n".join(f"{cfg.where('plant', k)}: {p} (range declared by {fmu_name})"
                                     for k, p in bad))


def check_rk4_step(cfg: RunConfig, plant) -> None:
    """With ``[loop] solver = "rk4"``: refuse a substep that RK4 cannot integrate stably at the start of the run.

    The FMU's state Jacobian at its start state (overrides applied, inputs zero; central differences) gives
    the poles ``lambda``; for every decaying one (``Re lambda < 0``; a growing mode, such as the cogging's
    unstable equilibrium at rest, grows in the true solution too) RK4 with step ``h`` must keep its
    amplification ``|1 + z + z^2/2 + z^3/6 + z^4/24| <= 1``, ``z = h lambda`` (down to ``z = -2.785`` on the
    real axis).  A
    small ``L`` (electrical pole ``-R/L``) or ``J`` (friction slope ``T_S/(w_eps J)`` at rest) inside its
    range would otherwise end the run with a non-finite state and no key named.  Poles that appear later
    (inside the current limit) are not seen here.
    """
    if cfg.loop["solver"] != "rk4" or plant.fmu.nx == 0:
        return
    dt = 1.0 / cfg.loop["rate"]
    h = dt / plant.solver.substeps(dt)
    plant.reset(dict(cfg.plant))
    try:
        lam = np.linalg.eigvals(plant.state_jacobian())
    finally:
        plant.reset({})
    if not np.all(np.isfinite(lam)):
        raise ConfigError(f"{cfg.where('plant')}: the plant's derivatives are not finite at the start state with "
                          f"these values ({', '.join(f'{k} = {v!r}' for k, v in cfg.plant.items()) or 'defaults'})")
    z = h * lam
    gain = np.where(lam.real < 0, np.abs(_rk4_gain(z)), 0.0)
    if np.max(gain) > 1.0 + 1e-9:
        k = int(np.argmax(gain))
        fast = float(np.max(np.abs(lam[lam.real < 0])))
        pole = f"{lam[k].real:.4g}" if abs(lam[k].imag) <= 1e-9 * abs(lam[k]) else f"{complex(lam[k]):.4g}"
        keys = ", ".join(f"[plant] {k_} = {v!r}" for k_, v in cfg.plant.items()) or "the FMU's defaults"
        raise ConfigError(
            f"{cfg.where('loop', 'rk4_max_step')}: an RK4 substep of {h:.3g} s is unstable for this plant: its pole "
            f"{pole} 1/s at the start ({keys}) needs h |lambda| within RK4's stability region "
            f"(2.785 on the real axis); use rk4_max_step <= {2.5 / fast:.3g} s or [loop] solver = \"cvode\"")


def _reference_rates(cfg: RunConfig, reference) -> list[tuple[str, float]]:
    """(place in the config, |rate| [rad/s]) of what the reference asks for: its largest rate."""
    from ratetable.units import dps_to_rads

    if cfg.profile is not None:
        w = np.abs(np.asarray(reference.w_ref, float))
        return [(f"{cfg.where('reference', 'profile')} ({cfg.profile}, t = {float(reference.t[int(np.argmax(w))]):g} s)",
                 float(w.max()))] if w.size else []
    out = [(cfg.where("reference", "start_dps"), abs(dps_to_rads(cfg.reference["start_dps"])))]
    out += [(f"{cfg.where('reference', f'segments[{i}]')} rate_dps", abs(dps_to_rads(s["rate_dps"])))
            for i, s in enumerate(cfg.segments)]
    return out


def check_reachable(cfg: RunConfig, reference, params: dict) -> None:
    """Refuse a reference rate the table can never hold.

    At a steady rate ``w`` the armature needs ``ke |w| = |v_amp| - R |i|``, with ``|v_amp| <= v_top``: the
    amplifier output at the command clamp ``v_limit``, ``sat(v_limit, V_max)`` of the model's smooth limit
    (exponent ``motor.p_lim``; ``min(v_limit, V_max)`` without it); the current works against friction, or
    is at most ``|tau_dist| / kt`` when the disturbance drives the table, so
    ``|w| < (v_top + R |tau_dist| / kt) / ke`` (friction takes the rest: docs/closed_loop.md).  Applied when
    the FMU has ``V_max``, ``ke``, ``R`` and ``kt`` (the product's vocabulary); the summary flags a
    reference below this bound that the table cannot follow (the command at its clamp).
    """
    from ratetable.units import rads_to_dps

    if not all(k in params for k in ("V_max", "ke", "R", "kt")):
        return
    v_limit = cfg.controller.get("v_limit")
    v_top = min(params["V_max"], v_limit) if v_limit is not None else params["V_max"]
    p_lim = params.get("motor.p_lim")
    if v_limit is not None and p_lim is not None:
        # v_sat = v / (1 + (v/V_max)^p)^(1/p), the TorqueMotor's smooth voltage limit
        v_top = v_limit / (1.0 + (v_limit / params["V_max"]) ** p_lim) ** (1.0 / p_lim)
    tau = abs(cfg.disturbance["torque"])
    w_top = (v_top + params["R"] * tau / params["kt"]) / params["ke"]
    for where, w in _reference_rates(cfg, reference):
        if w >= w_top:
            raise ConfigError(
                f"{where}: {rads_to_dps(w):.6g} deg/s is beyond the table's top speed {rads_to_dps(w_top):.6g} "
                f"deg/s: a steady rate w needs ke |w| < v_top + R |tau_dist| / kt, with v_top = {v_top:.6g} V the "
                f"amplifier's output at the command clamp (ke {params['ke']:g} V.s/rad, V_max {params['V_max']:g} V, [controller] v_limit "
                f"{v_limit if v_limit is not None else 'none'} V, R {params['R']:g} Ohm, kt {params['kt']:g} N.m/A, "
                f"[disturbance] torque {cfg.disturbance['torque']:g} N.m)")


def rk4_limit_warning(cfg: RunConfig, params: dict, i_abs_max: float, h: float) -> str | None:
    """After a run with ``[loop] solver = "rk4"``: a warning when the largest recorded motor current took the
    electrical pole where the RK4 substep is inaccurate, else None.

    The amplifier's fold-back ``v_amp = sat(v) - R_lim (i - sat(i, I_max))`` adds ``R_lim (1 - sat'(i))``
    to the armature's resistance, ``sat'(i) = (1 + (i/I_max)^p)^(-1/p - 1)``, so the pole ``-R_eff/L`` grows
    from ``-R/L`` to ``-(R + R_lim)/L`` inside the limit, where :func:`check_rk4_step` (at the start state)
    does not look.  The warning is given when RK4's factor for that mode, ``R(-z)`` with ``z = h R_eff / L``,
    differs from ``exp(-z)`` by more than :data:`RK4_MODE_ERROR` (bench/integrators.py: with the default
    gains a run held in the limit has the current wrong by up to 5 %).  ``h``: the substep [s].  Applied when the FMU has ``L``,
    ``R``, ``R_lim``, ``I_max`` and ``motor.p_lim`` (the product's vocabulary).
    """
    keys = ("L", "R", "R_lim", "I_max", "motor.p_lim")
    if cfg.loop["solver"] != "rk4" or not all(k in params for k in keys) or not np.isfinite(i_abs_max):
        return None
    L, R, R_lim, I_max, p = (float(params[k]) for k in keys)
    slope = 1.0 - (1.0 + (i_abs_max / I_max) ** p) ** (-1.0 / p - 1.0)
    r_eff = R + R_lim * slope

    def mode_error(z):  # relative error of RK4's one-step factor for the mode, z = h |lambda|
        return abs(_rk4_gain(-z) - np.exp(-z)) / np.exp(-z)

    z = h * r_eff / L
    if not mode_error(z) > RK4_MODE_ERROR:
        return None
    lo, hi = 0.0, z  # the largest z within RK4_MODE_ERROR (the error grows with z on (0, z]): bisection
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if mode_error(mid) <= RK4_MODE_ERROR else (lo, mid)
    h_ok = 0.995 * lo * L / r_eff  # printed to 3 digits: kept below the bound
    return (f"the motor current reached {i_abs_max:.3g} A (I_max {I_max:g} A), where the amplifier's fold-back "
            f"makes the electrical pole -{r_eff / L:.4g} 1/s (R_eff {r_eff:.3g} Ohm); the RK4 substep {h:.3g} s "
            f"decays that mode by {_rk4_gain(-z):.3g} per step instead of {np.exp(-z):.3g}, so the trajectory "
            f"is inaccurate while the current is in its limit (up to 5 % on the current in bench/integrators.py);"
            f" for such runs use {cfg.where('loop', 'rk4_max_step')} <= {h_ok:.3g} or [loop] solver = \"cvode\"")
