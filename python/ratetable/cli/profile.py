"""``ratetable profile``: generate a rate profile within the motor's limits and write its CSV.

Rates, accelerations and jerks are given in degrees (deg/s, deg/s^2,
deg/s^3) at this edge and converted with :mod:`ratetable.units`; the CSV and
everything inside are SI.
"""

from __future__ import annotations

import math
import time

from ratetable.cli._params import add_param_option, parse_params
from ratetable.errors import ConfigError
from ratetable.units import DEG, dps_to_rads, rads_to_dps

__all__ = ["register", "run"]

ORDER = 30

KINDS = ("min-time", "min-jerk", "dwell", "sine")


def register(sub) -> None:
    p = sub.add_parser("profile", help="rate profile (min-time, min-jerk, dwell, sine) within the motor limits",
                       description="Solve a rate profile on the table's Modelica model (CasADi Opti, IPOPT) and "
                                   "write t, phi_ref, w_ref, a_ref, v_ff as CSV (docs/profiles.md).")
    p.add_argument("--kind", required=True, choices=KINDS)
    p.add_argument("--out", required=True, help="profile CSV to write")
    p.add_argument("--plot", default=None, metavar="PNG", help="also plot rate, acceleration and voltage")
    p.add_argument("--force", action="store_true", help="overwrite an existing --out / --plot file")
    p.add_argument("--no-progress", action="store_true", help="no elapsed-time line while IPOPT solves")
    p.add_argument("--method", choices=("auto", "ocp"), default="auto",
                   help="auto (default): the closed-form optimum (S-curve, quintic) when it meets every limit, "
                        "else the OCP; ocp: always the OCP")
    g = p.add_argument_group("motion (deg/s)")
    g.add_argument("--from", dest="w0", type=float, default=0.0, help="start rate [deg/s] (default 0)")
    g.add_argument("--to", dest="w1", type=float, default=None, help="target rate [deg/s] (min-time, min-jerk)")
    g.add_argument("--time", type=float, default=None, help="duration of the min-jerk change [s]")
    g.add_argument("--rate", type=float, default=None, help="dwell rate [deg/s]")
    g.add_argument("--duration", type=float, default=None, help="dwell duration [s]")
    g.add_argument("--amplitude", type=float, default=None, help="sine amplitude [deg/s]")
    g.add_argument("--frequency", type=float, default=None, help="sine frequency [Hz]")
    g.add_argument("--cycles", type=int, default=5, help="sine periods (default 5)")
    g.add_argument("--offset", type=float, default=0.0, help="sine centre rate [deg/s] (default 0)")
    g.add_argument("--ramp", type=float, default=None, help="entry/exit ramp of dwell and sine [s]")
    lim = p.add_argument_group("limits (default: margin x the model's V_max, I_max; others none)")
    lim.add_argument("--margin", type=float, default=None, help="fraction of V_max and I_max (default 0.9)")
    lim.add_argument("--v-max", type=float, default=None, help="command voltage limit [V]")
    lim.add_argument("--i-max", type=float, default=None, help="current limit [A]")
    lim.add_argument("--a-max", type=float, default=math.inf, help="acceleration limit [deg/s^2]")
    lim.add_argument("--j-max", type=float, default=math.inf, help="jerk limit [deg/s^3]")
    lim.add_argument("--w-max", type=float, default=math.inf, help="rate limit [deg/s]")
    add_param_option(p)
    p.set_defaults(func=run)


#: option -> (attribute, rule): "finite" any finite number, ">0" finite and positive, "limit" > 0 or inf.
_NUMBERS = {"--from": ("w0", "finite"), "--to": ("w1", "finite"), "--time": ("time", ">0"),
            "--rate": ("rate", "finite"), "--duration": ("duration", ">0"), "--amplitude": ("amplitude", ">0"),
            "--frequency": ("frequency", ">0"), "--offset": ("offset", "finite"), "--ramp": ("ramp", ">0"),
            "--margin": ("margin", ">0"), "--v-max": ("v_max", ">0"), "--i-max": ("i_max", ">0"),
            "--a-max": ("a_max", "limit"), "--j-max": ("j_max", "limit"), "--w-max": ("w_max", "limit")}


def check_numbers(args) -> None:
    """Refuse NaN, infinite and out-of-range numbers before anything is solved."""
    for opt, (attr, rule) in _NUMBERS.items():
        v = getattr(args, attr)
        if v is None:
            continue
        if rule == "limit":
            ok, want = v > 0, "> 0 (or inf: no limit)"
        elif rule == ">0":
            ok, want = math.isfinite(v) and v > 0, "a finite number > 0"
        else:
            ok, want = math.isfinite(v), "a finite number"
        if not ok:
            raise ConfigError(f"{opt} must be {want}, got {v!r}")
    parse_params(args.param)
    if args.cycles < 1:
        raise ConfigError(f"--cycles must be >= 1, got {args.cycles}")
    if args.margin is not None and args.margin > 1:
        raise ConfigError(f"--margin is a fraction of V_max and I_max: must be in (0, 1], got {args.margin!r}")


def _need(args, *names):
    for n in names:
        if getattr(args, n) is None:
            raise ConfigError(f"--kind {args.kind} needs --{n.replace('w1', 'to').replace('_', '-')}")


def build(args):
    """The ProfileResult the arguments ask for (shared by :func:`run` and tests)."""
    from ratetable.profiles import Limits, SymbolicPlant, dwell, min_jerk, min_time, sine
    from ratetable.profiles.limits import DEFAULT_MARGIN

    plant = SymbolicPlant.from_model(parse_params(args.param))
    try:
        limits = Limits.from_plant(plant, DEFAULT_MARGIN if args.margin is None else args.margin,
                                   v_max=args.v_max, i_max=args.i_max, a_max=args.a_max * DEG,
                                   j_max=args.j_max * DEG, w_max=dps_to_rads(args.w_max))
    except ValueError as exc:
        raise ConfigError(f"bad limit: {exc}") from None
    w0 = dps_to_rads(args.w0)
    if args.kind == "min-time":
        _need(args, "w1")
        return min_time(plant, w0, dps_to_rads(args.w1), limits, method=args.method)
    if args.kind == "min-jerk":
        _need(args, "w1", "time")
        return min_jerk(plant, w0, dps_to_rads(args.w1), args.time, limits, method=args.method)
    if args.kind == "dwell":
        _need(args, "rate", "duration")
        return dwell(plant, dps_to_rads(args.rate), args.duration, limits, w0=w0, ramp=args.ramp, method=args.method)
    _need(args, "amplitude", "frequency")
    return sine(plant, dps_to_rads(args.amplitude), args.frequency, args.cycles, limits,
                offset=dps_to_rads(args.offset), ramp=args.ramp, method=args.method)


_EDGE = {"voltage": ("V", 1.0), "current": ("A", 1.0), "acceleration": ("deg/s2", DEG),
         "jerk": ("deg/s3", DEG), "rate": ("deg/s", DEG)}


def same_decimals(*values: float, digits: int = 6) -> list[str]:
    """Format ``values`` with one number of decimals, enough for ``digits`` significant figures of the
    smallest and for their printed order to be their true order (``0.309975`` against ``0.310000``,
    never ``0.31``: rounding must not make an optimum look below or above its bound)."""
    finite = [abs(v) for v in values if math.isfinite(v) and v != 0]
    dec = max(0, digits - 1 - math.floor(math.log10(min(finite)))) if finite else 0
    for d in range(dec, dec + 12):
        shown = [f"{v:.{d}f}" for v in values]
        if all((float(a) < float(b)) == (x < y) and (float(a) > float(b)) == (x > y)
               for (a, x), (b, y) in zip(zip(shown, values), zip(shown[1:], values[1:]))):
            return shown
    return [repr(v) for v in values]


def summary(res, wall: float) -> str:
    """Human-readable summary: duration, peaks against limits, bounds, solver time."""
    from ratetable.profiles import LIMIT_NAMES

    prof = res.profile
    lines = [f"{res.kind}: {prof.duration:.6g} s, {len(prof)} nodes"]
    for n in LIMIT_NAMES:
        unit, scale = _EDGE[n]
        lim = res.limits.value(n)
        lim_s = f"{lim / scale:.6g} {unit}" if math.isfinite(lim) else "none"
        use = f" ({100 * res.peaks[n] / lim:.1f} %)" if math.isfinite(lim) else ""
        lines.append(f"  peak {n:<12} {res.peaks[n] / scale:12.6g} {unit:<7} limit {lim_s}{use}")
    if res.bounds is not None:
        lo, hi = res.bounds
        if hi is None:  # the bang-bang closed form: no S-curve computed
            t_opt, t_lo = same_decimals(prof.duration, lo)
            line = f"  minimum time {t_opt} s; hand lower bound {t_lo} s"
        else:
            t_opt, t_lo, t_hi = same_decimals(prof.duration, lo, hi)
            line = f"  minimum time {t_opt} s; hand lower bound {t_lo} s, feasible S-curve {t_hi} s"
        if prof.duration < lo:
            # the OCP enforces the limits at its nodes only (and to IPOPT's tolerance)
            line += (f" (the optimum is {100 * (lo - prof.duration) / lo:.2g} % below the bound: "
                     f"limits are enforced at the nodes)")
        lines.append(line)
    if res.ocp:
        lines.append(f"  IPOPT {res.iterations} iterations, {res.solve_time:.3f} s ({len(res.ocp)} solve(s)); "
                     f"wall {wall:.2f} s")
    else:
        how = prof.meta.get("method", "prescribed motion")
        lines.append(f"  {how}: no OCP solved; wall {wall:.2f} s")
    return "\n".join(lines)


def plot(res, path) -> None:
    """Rate, acceleration and feed-forward voltage against time (PNG, Agg backend)."""
    import numpy as np

    from ratetable._plotting import pyplot, save_figure

    plt = pyplot()

    prof = res.profile
    t = np.linspace(prof.t[0], prof.t[-1], max(2000, 4 * len(prof)))
    s = prof(t)
    fig, ax = plt.subplots(3, 1, sharex=True, figsize=(7, 7))
    ax[0].plot(t, rads_to_dps(s.w_ref))
    ax[0].set_ylabel("rate [deg/s]")
    ax[1].plot(t, rads_to_dps(s.a_ref))
    ax[1].set_ylabel("acceleration [deg/s²]")
    ax[2].plot(t, s.v_ff, label="v_ff")
    for sgn in (1, -1):
        ax[2].axhline(sgn * res.limits.v_max, color="r", ls="--", lw=0.8)
    ax[2].set_ylabel("feed-forward [V]")
    ax[2].set_xlabel("t [s]")
    ax[0].set_title(f"{res.kind} profile, {prof.duration:.4g} s")
    for a in ax:
        a.grid(True, alpha=0.3)
    save_figure(fig, path)


def run(args) -> int:
    import sys

    from ratetable.cli._outputs import check_file, same_file, wrote
    from ratetable.cli._progress import elapsed

    check_numbers(args)
    check_file(args.out, force=args.force)
    if args.plot:
        if same_file(args.plot, args.out):
            raise ConfigError(f"--plot {args.plot}: is also --out; the PNG would replace the profile CSV")
        check_file(args.plot, force=args.force, option="--plot")
    t0 = time.perf_counter()
    with elapsed(f"profile {args.kind}: solving", enabled=not args.no_progress and sys.stderr.isatty()):
        res = build(args)
    out = wrote(res.profile.to_csv(args.out))
    print(summary(res, time.perf_counter() - t0))
    print(f"wrote {out}")
    if args.plot:
        plot(res, args.plot)
        print(f"wrote {wrote(args.plot)}")
    return 0
