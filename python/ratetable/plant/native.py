"""The C RK4 helper: compiled with gcc at first use, bound with ctypes.

Why C: a fixed-step RK4 in Python that calls the FMU through ctypes spends
most of its time in the ~1 us ctypes overhead of each of the 12 FMI calls per
substep (DESIGN.md: 20-27x real time).  ``rk4.c`` performs the substeps of a
whole control period in C, calling the FMU instance's own FMI functions
through the pointers FMPy loaded, so Python pays one ctypes call per period
for the integration and one for the sample (noise inputs in, outputs out).
The plant is still the FMU binary.

``law.c``, compiled after ``rk4.c`` into the same library, runs the built-in
control laws inside a chunk of periods (:func:`rt_loop`, :class:`RtLaw`; used by
:mod:`ratetable.loop.compiled` through the table source): one call per chunk.

The shared library is built and cached by :mod:`ratetable._native`
(``$XDG_CACHE_HOME/ratetable/native/<hash>/``, keyed by the SHA-256 of
``rk4.c`` + ``law.c`` and the compiler flags).
"""

from __future__ import annotations

import ctypes
import functools
from importlib import resources

from ratetable._native import build_shared_library, cache_dir
from ratetable.errors import FmuError, SimulationError

__all__ = ["RtContext", "RtLaw", "RtEncoder", "FF_MODES", "RT_MAXFFW", "RT_FF_FAILED", "RT_MAXSEC", "RT_MAXHARM",
           "LAW_KINDS", "RT_MAXX", "RT_MAXV", "RT_STEP_EVENT", "load_library", "load_function", "cache_dir",
           "FAIL_FUNCTIONS"]

#: Capacities of the fixed arrays in ``rt_ctx`` (must match rk4.c).
RT_MAXX = 16
RT_MAXV = 32

#: ``rt_ctx.fail_fn`` codes -> the FMI function that failed.
FAIL_FUNCTIONS = {
    1: "fmi3SetTime",
    2: "fmi3SetContinuousStates",
    3: "fmi3GetContinuousStateDerivatives",
    4: "fmi3SetFloat64",
    5: "fmi3GetFloat64",
    7: "fmi3CompletedIntegratorStep",
    6: "rk4 (non-finite state)",
}

#: Return code of rt_rk4/rt_advance after a substep at which the FMU asked for event mode (not an error).
RT_STEP_EVENT = 100

# no FMA contraction: the compiled laws must round as Python's floats do
_CFLAGS = ("-O2", "-shared", "-fPIC", "-std=c99", "-ffp-contract=off")

#: ``rt_law.ff_mode`` codes of law.c, the work array's size and rt_loop's code for a failed model feed-forward.
FF_MODES = {"none": 0, "profile": 1, "model": 2}
RT_MAXFFW = 256
RT_FF_FAILED = 200

#: ``rt_law.kind`` codes of law.c: (controller kind, mode) -> code.
LAW_KINDS = {("pi", "rate"): 1, ("pi", "position"): 2, ("pid", "rate"): 3, ("pid", "position"): 4,
             ("lqr", "rate"): 5, ("lqr", "position"): 6}


class RtContext(ctypes.Structure):
    """ctypes mirror of ``rt_ctx`` in rk4.c (field order and types must match)."""

    _fields_ = [
        ("inst", ctypes.c_void_p),
        ("set_time", ctypes.c_void_p),
        ("set_x", ctypes.c_void_p),
        ("get_dx", ctypes.c_void_p),
        ("set_f64", ctypes.c_void_p),
        ("get_f64", ctypes.c_void_p),
        ("nx", ctypes.c_int64),
        ("n_hold", ctypes.c_int64),
        ("n_noise", ctypes.c_int64),
        ("n_y", ctypes.c_int64),
        ("hold_vr", ctypes.c_uint32 * RT_MAXV),
        ("noise_vr", ctypes.c_uint32 * RT_MAXV),
        ("y_vr", ctypes.c_uint32 * RT_MAXV),
        ("t", ctypes.c_double),
        ("x", ctypes.c_double * RT_MAXX),
        ("n_rhs", ctypes.c_int64),
        ("fail_fn", ctypes.c_int32),
        ("fail_status", ctypes.c_int32),
        ("fmi2", ctypes.c_int32),
        ("completed", ctypes.c_void_p),
    ]

    def error(self, where: str = "") -> Exception:
        """The exception for the failure recorded in ``fail_fn``/``fail_status``."""
        fn = FAIL_FUNCTIONS.get(self.fail_fn, f"unknown ({self.fail_fn})")
        if self.fail_fn == 7 and self.fail_status == -1:
            return FmuError(f"the FMU requested termination at a completed integrator step at t = {self.t:.9g} s"
                            f"{where}")
        if self.fail_fn == 6:
            return SimulationError(f"RK4 state {self.fail_status} became non-finite at t = {self.t:.9g} s"
                                   f"{where} (step too large for the electrical pole L/R?)")
        return FmuError(f"{fn} failed with status {self.fail_status} at t = {self.t:.9g} s{where}")


class RtLaw(ctypes.Structure):
    """ctypes mirror of ``rt_law`` in law.c: a built-in law's parameters and state (field order must match)."""

    _fields_ = [(n, ctypes.c_int64) for n in ("kind", "col_y", "col_phi", "col_i", "has_ff", "has_phi_ref")] + \
        [(n, ctypes.c_double) for n in ("dt", "kp", "ki", "kd", "t_filter", "d_weight", "v_limit", "t_track",
                                        "k_w", "k_i", "k_z", "k_phi", "integral", "z", "d", "u_prev", "phi_off",
                                        "phi_sum", "w_ref", "phi_ref")] + \
        [(n, ctypes.c_int64) for n in ("has_u_prev", "has_phi_off", "saturated", "ff_mode", "needs_current")] + \
        [("ff_lead", ctypes.c_double), ("ff_fn", ctypes.c_void_p), ("ff_work", ctypes.c_double * RT_MAXFFW),
         ("ff_fail", ctypes.c_double * 4)]


#: Capacities of ``rt_enc`` in law.c (sectors of the encoder's angular law, dA0 harmonics).
RT_MAXSEC, RT_MAXHARM = 16, 8


class RtEncoder(ctypes.Structure):
    """ctypes mirror of ``rt_enc`` in law.c: the encoder noise from the true angle (field order must match)."""

    _fields_ = [("n_sec", ctypes.c_int64), ("lo", ctypes.c_double * RT_MAXSEC), ("hi", ctypes.c_double * RT_MAXSEC),
                ("n_harm", ctypes.c_int64), ("A", ctypes.c_double * RT_MAXHARM), ("B", ctypes.c_double * RT_MAXHARM),
                ("q", ctypes.c_double), ("ix", ctypes.c_int64), ("col", ctypes.c_int64), ("e", ctypes.c_void_p),
                ("e_stride", ctypes.c_int64)]


def encoder_struct(model: dict, ix: int, col: int) -> "RtEncoder | str":
    """The :class:`RtEncoder` of an encoder noise model (``SensorNoise.encoder_model()``: ``sectors``, ``A``,
    ``B``, ``q``) with the true angle at state ``ix`` and ``n_enc`` at frame column ``col``; or why it does
    not fit (more sectors or harmonics than law.c holds)."""
    if len(model["sectors"]) > RT_MAXSEC or len(model["A"]) > RT_MAXHARM or len(model["B"]) != len(model["A"]):
        return f"the encoder model has more than {RT_MAXSEC} sectors or {RT_MAXHARM} harmonics"
    enc = RtEncoder()
    enc.n_sec = len(model["sectors"])
    for i, (lo, hi) in enumerate(model["sectors"]):
        enc.lo[i], enc.hi[i] = float(lo), float(hi)
    enc.n_harm = len(model["A"])
    for i, (a, b) in enumerate(zip(model["A"], model["B"])):
        enc.A[i], enc.B[i] = float(a), float(b)
    enc.q, enc.ix, enc.col = float(model["q"]), ix, col
    return enc


@functools.lru_cache(maxsize=1)
def load_library() -> ctypes.CDLL:
    """The compiled helper (built on first use), with argument types declared."""
    here = resources.files("ratetable.plant")
    src = here.joinpath("rk4.c").read_bytes() + b"\n" + here.joinpath("law.c").read_bytes()
    so = build_shared_library(src, "rk4.c", "librt_rk4.so", _CFLAGS, ("-lm",), what="the RK4 helper", error=FmuError)
    lib = ctypes.CDLL(str(so))
    ctx_p = ctypes.POINTER(RtContext)
    lib.rt_rk4.argtypes = [ctx_p, ctypes.c_double, ctypes.c_int64]
    lib.rt_rk4.restype = ctypes.c_int
    lib.rt_sample.argtypes = [ctx_p, ctypes.c_void_p, ctypes.c_void_p]
    lib.rt_sample.restype = ctypes.c_int
    lib.rt_advance.argtypes = [ctx_p, ctypes.c_void_p, ctypes.c_double, ctypes.c_int64]
    lib.rt_advance.restype = ctypes.c_int
    ptr = ctypes.c_void_p
    i64 = ctypes.c_int64
    # rt_loop(ctx, law, enc, hold, base, stride, col_noise, col_tau, k0, m, dt, nsub, refs, ref_stride, w_ref, v, done)
    lib.rt_loop.argtypes = [ctx_p, ctypes.POINTER(RtLaw), ptr, ptr, ptr, i64, i64, i64, i64, i64, ctypes.c_double,
                            i64, ptr, i64, ptr, ptr, ctypes.POINTER(i64)]
    lib.rt_loop.restype = ctypes.c_int
    lib.rt_noise_row.argtypes = [ctx_p, ptr, ptr, i64, ptr]
    lib.rt_noise_row.restype = None
    return lib


def load_function(src: bytes, symbol: str) -> tuple[ctypes.CDLL, int]:
    """``(library, address of symbol)`` of a generated C function (the model feed-forward's CasADi code),
    compiled and cached like the helper; keep the library alive while the address is used."""
    so = build_shared_library(src, "rt_generated.c", "librt_generated.so", _CFLAGS, ("-lm",),
                              what="a generated feed-forward function", error=FmuError)
    lib = ctypes.CDLL(str(so))
    return lib, ctypes.cast(getattr(lib, symbol), ctypes.c_void_p).value
