"""The run-config schema: every section and key, its type, unit, default and check.

A run config is a TOML file (read by :mod:`ratetable.config.loader`) with the
sections ``[source]``, ``[run]``, ``[loop]``, ``[controller]``, ``[sensors]``,
``[fusion]``, ``[reference]``, ``[disturbance]`` and, optionally, ``[plant]``.
Every key of the first eight is declared here, once, with its default taken from
:mod:`ratetable.defaults`; docs/closed_loop.md lists them (and
:func:`schema_table` prints the same table from this module, so the two
cannot drift silently: a test compares them).

Design decisions:

* **Validation names the place.** Every problem is reported as
  ``<file>: [section] key: <what is wrong> (got <value>)`` as a
  :class:`~ratetable.errors.ConfigError`; unknown sections and keys are
  errors (a typo must not silently fall back to a default).
* **Degrees only at the edge.** The file gives rates in deg/s (keys ending
  ``_dps``); :class:`RunConfig` keeps the file's values (so it can be written
  back unchanged) and converts with :mod:`ratetable.units` where the SI
  objects are built (:mod:`ratetable.compose`).
* **Declares, builds nothing.** This layer imports no runtime package
  (plant, loop, fusion, estimators, sensors, compiler; a test checks
  ``sys.modules``).  What only the runtime knows is checked by the
  composition root before anything runs, with the same ``<file>: [section]
  key`` messages: sensor grade names and kinds, ``[plant]`` names against
  the FMU's parameters (and parameters the virtual sensors draw per run,
  refused while ``[sensors] enabled``), the profile file's content.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

from ratetable import defaults as D
from ratetable.errors import ConfigError

__all__ = ["Key", "SCHEMA", "CONTROLLER_KINDS", "LAW_KEYS", "SEGMENT_KEYS", "SENSOR_TABLE_KEYS", "RunConfig", "validate", "schema_table", "SECTIONS"]

_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


@dataclass(frozen=True)
class Key:
    """One config key.

    kind : ``"float"`` (int accepted), ``"int"``, ``"bool"`` or ``"str"``.
    default : value used when the key is absent (``None``: optional, no value).
    unit : unit of the value in the file (``""`` for none).
    doc : one line for the docs table.
    check : optional ``value -> problem or None``.
    choices : allowed values of a ``str`` key.
    """

    kind: str
    default: Any
    unit: str = ""
    doc: str = ""
    check: Callable[[Any], str | None] | None = None
    choices: tuple | None = None


def _positive(v) -> str | None:
    return None if v > 0 else "must be > 0"


def _nonneg(v) -> str | None:
    return None if v >= 0 else "must be >= 0"


def _grade_name(v) -> str | None:
    # names only: whether the grade exists and is of the right kind is checked where the suite is built
    # (ratetable.compose), since the grades are runtime objects the config layer does not import
    return None if v else "must name a sensor grade"


def _name(v) -> str | None:
    return None if _NAME_RE.match(v) else "must be letters, digits, '_', '.' or '-' (it names the run folder)"


L, C, S, R, F, X, U, Q = D.LOOP, D.CONTROLLER, D.SENSORS, D.RUN, D.REFERENCE, D.DISTURBANCE, D.FUSION, D.SOURCE


def _above_one(v) -> str | None:
    return None if v > 1 else "must be > 1"


def _open_unit(v) -> str | None:
    return None if 0 < v < 1 else "must be in (0, 1)"

#: ``[controller] kind`` values.  ``pi`` in rate mode is the built-in
#: :class:`ratetable.loop.controllers.PIRateController`; every other
#: kind/mode is built by :func:`ratetable.control.make_controller` from the
#: gains ``ratetable design`` writes.
CONTROLLER_KINDS = ("pi", "pid", "lqr")

#: Keys each designed law uses (besides v_limit, t_track, feedforward); any
#: other gain key set for that law is refused, so a gain is never silently unused.
LAW_KEYS = {
    ("pi", "rate"): ("kp", "ki"),
    ("pi", "position"): ("kp", "ki", "angle_feedback", "ff_lead", "profile_lead"),
    ("pid", "rate"): ("kp", "ki", "kd", "t_filter", "d_weight", "ff_lead", "profile_lead"),
    ("pid", "position"): ("kp", "ki", "kd", "t_filter", "d_weight", "angle_feedback", "ff_lead", "profile_lead"),
    ("lqr", "rate"): ("k_w", "k_i", "k_z", "ff_lead", "profile_lead"),
    ("lqr", "position"): ("k_w", "k_i", "k_z", "k_phi", "angle_feedback", "ff_lead", "profile_lead"),
}
_LAW_REQUIRED = {"pid": ("kd", "t_filter"), "lqr": ("k_w", "k_i", "k_z")}
_GAIN_KEYS = ("kp", "ki", "kd", "t_filter", "d_weight", "k_w", "k_i", "k_z", "k_phi", "angle_feedback",
              "ff_lead", "profile_lead")

#: section -> key -> :class:`Key` (``[reference] segments/profile`` and ``[plant]`` are special).
SCHEMA: dict[str, dict[str, Key]] = {
    "source": {
        "kind": Key("str", Q["kind"], "", "the table the loop talks to: 'fmu' (simulated), 'recorded' (a run "
                    "folder), 'remote' (a table controller)", choices=D.SOURCE_KINDS),
        "fmu": Key("str", Q["fmu"], "", "table FMU file, relative to the config file (\"\": ratetable's own FMU)"),
        "recording": Key("str", Q["recording"], "", "recorded table: the run folder played back, relative to "
                         "the config file"),
        "address": Key("str", Q["address"], "", "remote table: host:port"),
        "loop": Key("str", Q["loop"], "", "remote table: who closes the rate loop", choices=D.SOURCE_LOOPS),
        "max_lag_s": Key("float", Q["max_lag_s"], "s", "remote table, free-running host loop: the run stops when "
                         "the host falls this far behind the table, in table time (0: never; docs/protocol.md)",
                         _nonneg),

        "map": Key("table", Q["map"], "", "[source.map]: interface name -> the FMU's own name (docs/bring-your-own-fmu.md)",
                   lambda v: _fmu_map(v)),
    },
    "run": {
        "name": Key("str", R["name"], "", "run name, suffix of the run folder", _name),
        "out": Key("str", R["out"], "", "parent folder of the run folders (relative: to the working directory)"),
        "plots": Key("bool", R["plots"], "", "write PNG plots"),
        "csv": Key("bool", R["csv"], "", "export recording.csv from frames.arrows at the end (about 14 us per "
                   "row; frames.arrows is always written)"),
        "duration": Key("float", R["duration"], "s", "simulated time (absent: the reference's duration)",
                        _positive),
    },
    "loop": {
        "rate": Key("float", L["rate"], "Hz", "controller and sampling rate", _positive),
        "solver": Key("str", L["solver"], "", "plant integrator ([source] kind = \"fmu\"); \"cs\": the FMU's own "
                      "solver (Co-Simulation, one doStep per period)", choices=D.SOLVERS),
        "rk4_max_step": Key("float", L["rk4_max_step"], "s", "largest RK4 substep (must resolve L/R)", _positive),
        "rk4_backend": Key("str", L["rk4_backend"], "", "RK4 implementation", choices=D.RK4_BACKENDS),
        "cvode_rtol": Key("float", L["cvode_rtol"], "1", "CVODE relative tolerance",
                          lambda v: None if 0 < v < 1 else "must be in (0, 1)"),
        "cvode_atol": Key("float", L["cvode_atol"], "", "CVODE absolute tolerance (state units)", _positive),
        "feedback": Key("str", L["feedback"], "", "measurement the controller feeds back ('w': the true rate, "
                        "a simulated table only)", choices=D.FEEDBACKS),
        "compiled": Key("bool", L["compiled"], "", "run a built-in law inside the C period loop, a chunk per call, "
                        "where it applies (docs/closed_loop.md, \"Compiled built-in laws\"); false: the per-period "
                        "Python path"),
    },
    "controller": {
        "kind": Key("str", C["kind"], "", "control law: 'pi' (rate mode: the built-in PI), 'pid', 'lqr' "
                    "(gains from ratetable design)", choices=CONTROLLER_KINDS),
        "mode": Key("str", C["mode"], "", "'rate'; 'position': angle kept in step with the reference",
                    choices=("rate", "position")),
        "kp": Key("float", C["kp"], "V/(rad/s)", "proportional gain (pi, pid)", _nonneg),
        "ki": Key("float", C["ki"], "V/rad", "integral gain (pi, pid)", _nonneg),
        "kd": Key("float", None, "V/(rad/s2)", "derivative gain (pid, required)", _nonneg),
        "t_filter": Key("float", None, "s", "derivative filter time constant (pid, required)", _positive),
        "d_weight": Key("float", None, "1", "reference weight in the derivative (pid; absent: 1)", _nonneg),
        "k_w": Key("float", None, "V/(rad/s)", "LQR rate gain (lqr, required)"),
        "k_i": Key("float", None, "V/A", "LQR current gain (lqr, required)"),
        "k_z": Key("float", None, "V/rad", "LQR gain on the rate-error integral (lqr, required; position mode: "
                    "on the angle-error integral, V/(rad.s))"),
        "k_phi": Key("float", None, "V/rad", "LQR angle gain (lqr position mode, required)"),
        "angle_feedback": Key("str", None, "", "angle measurement of the position mode (absent: enc_phi; "
                              "phi_est: the estimator's angle, with feedback = 'w_est' and estimator = 'window')",
                              choices=("enc_phi", "phi", "phi_est")),
        "v_limit": Key("float", C["v_limit"], "V", "command clamp", _positive),
        "t_track": Key("float", C["t_track"], "s", "anti-windup tracking time constant (>= loop period)",
                       _positive),
        "feedforward": Key("bool", C["feedforward"], "", "built-in PI: add the profile's v_ff; designed laws: "
                           "the profile's v_ff, else the model's inverse"),
        "ff_lead": Key("float", None, "s", "lead of the model feed-forward (designed laws; absent: 0)", _nonneg),
        "profile_lead": Key("float", None, "s", "lead of a profile's v_ff (designed laws; absent: 0)", _nonneg),
    },
    "sensors": {
        "enabled": Key("bool", S["enabled"], "", "virtual-sensor errors on (false: ideal sensors)"),
        "seed": Key("int", S["seed"], "", "seed of the per-run draws and the noise", _nonneg),
        "long_time": Key("bool", S["long_time"], "", "gyros' and accelerometers' bias instability and rate "
                         "random walk (false: white noise only, the draws before these terms)"),
        "gyro": Key("str", S["gyro"], "", "gyro grade", _grade_name),
        "acc_t": Key("str", S["acc_t"], "", "tangential accelerometer grade", _grade_name),
        "acc_c": Key("str", S["acc_c"], "", "centripetal accelerometer grade", _grade_name),
        "encoder": Key("str", S["encoder"], "", "encoder grade", _grade_name),
        "r": Key("float", S["r"], "m", "accelerometers' radius on a table FMU without sensors (0: the FMU's "
                 "parameter r)", lambda v: None if v >= 0 and math.isfinite(v) else "must be >= 0 and finite"),
        "encoder_calibration": Key("str", S["encoder_calibration"], "", "summary.json of ratetable "
                                   "calibrate-encoder: the estimators remove its fitted dA0 from the encoder "
                                   "reading (absent: the grade's own harmonics); relative to the config's folder"),
    },
    "fusion": {
        "estimator": Key("str", U["estimator"], "", "streaming estimator of w_est (registry of "
                         "ratetable.estimators.stream)", choices=D.ESTIMATORS),
        "method": Key("str", U["method"], "", "fusion block of the per-sample estimator", choices=D.FUSION_METHODS),
        "gyro": Key("bool", U["gyro"], "", "fuse the FMU's gyro"),
        "encoder": Key("bool", U["encoder"], "", "fuse the encoder rate (differencing)"),
        "acc_t": Key("bool", U["acc_t"], "", "fuse the tangential accelerometer (integration from the initial rate)"),
        "acc_c": Key("bool", U["acc_c"], "", "fuse the centripetal accelerometer (where its law is valid)"),
        "gate": Key("float", U["gate"], "1", "tail probability outside each law's plausible interval", _open_unit),
        "drop_ratio": Key("float", U["drop_ratio"], "1", "leave out a sensor whose law's std exceeds this times "
                          "the smallest", _above_one),
        "clk_bound": Key("float", U["clk_bound"], "1", "bound of the reference clock's relative error", _nonneg),
        "kalman_jerk_psd": Key("float", U["kalman_jerk_psd"], "rad^2/s^5", "white-jerk PSD of the kalman "
                               "estimator's motion model (smaller: a quieter rate, slower to follow changes)",
                               _positive),
        "window_every": Key("int", U["window_every"], "", "periods per window solve of the window estimator "
                            "(the window's length; the rate between solves is the gyro corrected by the "
                            "current estimates)", lambda v: None if v >= 3 else "must be >= 3"),
        "window_accel_psd": Key("float", U["window_accel_psd"], "rad^2/s^3", "rate random-walk PSD of the "
                                "window estimator's motion model", _positive),
        "window_accel_max": Key("float", U["window_accel_max"], "rad/s^2", "bounded-acceleration motion model "
                                "of the window estimator: the bound on the acceleration's magnitude at every "
                                "sample (absent: no bound)",
                                lambda v: None if math.isfinite(v) and v > 0 else "must be finite and > 0"),
        "window_scale_factor": Key("bool", U["window_scale_factor"], "", "the window estimator estimates the "
                                   "gyros' scale-factor errors (false: held at the calibrated value)"),
    },
    "reference": {
        "start_dps": Key("float", F["start_dps"], "deg/s", "rate before the first segment"),
        "settle": Key("float", F["settle"], "s", "start of each segment left out of its statistics", _nonneg),
    },
    "disturbance": {
        "torque": Key("float", X["torque"], "N.m", "constant external torque tau_dist"),
    },
}

#: Keys of one ``[sensors.<name>]`` table (``kind`` and ``grade`` required): a sensor the FMU does not have.
SENSOR_TABLE_KEYS: dict[str, Key] = {
    "kind": Key("str", None, "", "sensor kind (required)", choices=D.SENSOR_KINDS),
    "grade": Key("str", None, "", "its grade (required)", _grade_name),
    "fuse": Key("bool", D.SENSOR_EXTRA["fuse"], "", "fuse its estimate into w_est"),
}

_SENSOR_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


def _sensor_tables(source: str, table: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """The ``[sensors.<name>]`` tables of ``[sensors]``, validated (names, keys, kinds)."""
    out = {}
    for name, t in table.items():
        if not isinstance(t, Mapping):
            continue
        where = f"{source}: [sensors.{name}]"
        if not _SENSOR_NAME_RE.match(name) or name in D.SENSOR_KINDS:
            raise ConfigError(f"{where}: a sensor name must be letters, digits and '_' (starting with a letter) "
                              f"and not a sensor kind ({', '.join(D.SENSOR_KINDS)}), got {name!r}")
        for k in t:
            if k not in SENSOR_TABLE_KEYS:
                raise _unknown(where, k, SENSOR_TABLE_KEYS)
        vals = {}
        for k, spec in SENSOR_TABLE_KEYS.items():
            if k in t:
                vals[k] = _typed(f"{where} {k}", spec, t[k])
            elif spec.default is None:
                raise ConfigError(f"{where}: missing required key {k!r} ({spec.doc})")
            else:
                vals[k] = spec.default
        out[name] = vals
    return out


#: Keys of one ``[reference] segments`` entry (``rate_dps`` and ``duration`` required).
SEGMENT_KEYS: dict[str, Key] = {
    "rate_dps": Key("float", None, "deg/s", "rate at the end of the segment (required)"),
    "duration": Key("float", None, "s", "segment length (required)", _positive),
    "kind": Key("str", D.SEGMENT["kind"], "", "'hold': step to the rate and hold; 'ramp': linear to it",
                choices=("hold", "ramp")),
    "label": Key("str", D.SEGMENT["label"], "", "name in the summary"),
    "settle": Key("float", None, "s", "start left out of the statistics (absent: [reference] settle)", _nonneg),
}

#: All sections, in file order.
SECTIONS = ("source", "run", "loop", "controller", "sensors", "fusion", "reference", "disturbance", "plant")


def _typed(where: str, k: Key, v: Any) -> Any:
    """Check type, choices and range of one value; return it (floats as float)."""
    if k.kind == "float":
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ConfigError(f"{where}: must be a number, got {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise ConfigError(f"{where}: must be finite, got {v!r}")
    elif k.kind == "int":
        if isinstance(v, bool) or not isinstance(v, int):
            raise ConfigError(f"{where}: must be an integer, got {v!r}")
    elif k.kind == "bool":
        if not isinstance(v, bool):
            raise ConfigError(f"{where}: must be true or false, got {v!r}")
    elif k.kind == "str":
        if not isinstance(v, str):
            raise ConfigError(f"{where}: must be a string, got {v!r}")
    elif k.kind == "table":
        if not isinstance(v, Mapping):
            raise ConfigError(f"{where}: must be a table, got {v!r}")
        v = dict(v)
    if k.choices is not None and v not in k.choices:
        raise ConfigError(f"{where}: must be one of {', '.join(map(repr, k.choices))}, got {v!r}")
    if k.check is not None:
        problem = k.check(v)
        if problem:
            raise ConfigError(f"{where}: {problem}, got {v!r}")
    return v


def _fmu_map(m: Mapping[str, Any]) -> str | None:
    """Problem with a ``[source.map]`` table (interface name -> FMU variable name), or None."""
    for k, v in m.items():
        if k not in D.FMU_INTERFACE:
            return f"{k!r} is not a name of the table FMU interface (names: {', '.join(D.FMU_INTERFACE)})"
        if not isinstance(v, str) or not v:
            return f"{k}: must be the FMU's variable name (a non-empty string), got {v!r}"
    seen: dict[str, str] = {}
    for k, v in m.items():
        if v in seen:
            return f"{seen[v]} and {k} both map to {v!r}"
        seen[v] = k
    return None


def _default(value: Any) -> Any:
    return dict(value) if isinstance(value, dict) else value


def _table(source: str, name: str, value: Any) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ConfigError(f"{source}: [{name}] must be a table (a [{name}] section), got {value!r}")
    return value


def _unknown(where: str, key: str, known: Iterable[str]) -> ConfigError:
    return ConfigError(f"{where}: unknown key {key!r}; known keys: {', '.join(known)}")


@dataclass
class RunConfig:
    """A validated run config, values as in the file (deg/s for ``*_dps``), all defaults filled.

    Plain data: the objects a run is made of (table source, reference,
    controller, estimator) are built from it by :mod:`ratetable.compose`.

    Attributes
    ----------
    source, run, loop, controller, sensors, reference, disturbance, fusion : section -> key -> value.
    segments : list of segment tables (all keys filled; ``settle`` resolved).
    profile : absolute path of the profile CSV, or None.
    plant : FMU parameter overrides (SI).
    origin : file the config came from (for messages).
    base_dir : folder that relative paths in the config are taken from.
    """

    run: dict[str, Any]
    loop: dict[str, Any]
    controller: dict[str, Any]
    sensors: dict[str, Any]
    reference: dict[str, Any]
    disturbance: dict[str, Any]
    fusion: dict[str, Any] = field(default_factory=lambda: {k: v.default for k, v in SCHEMA["fusion"].items()})
    source: dict[str, Any] = field(default_factory=lambda: {k: _default(v.default) for k, v in SCHEMA["source"].items()})
    segments: list[dict[str, Any]] = field(default_factory=list)
    profile: Path | None = None
    plant: dict[str, float] = field(default_factory=dict)
    origin: str = "<config>"

    def where(self, section: str, key: str | None = None) -> str:
        """``<file>: [section] key`` for messages."""
        return f"{self.origin}: [{section}]" + (f" {key}" if key else "")

    def segments_duration(self) -> float | None:
        """Sum of the segments' durations [s] (None for a profile reference)."""
        return None if self.profile is not None else float(sum(s["duration"] for s in self.segments))

    # -- round trip ----------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain data as TOML would load it back (optional absent keys left out)."""
        out: dict[str, Any] = {}
        for sec in SECTIONS[:-1]:
            out[sec] = {k: v for k, v in getattr(self, sec).items() if v is not None}
        if self.profile is not None:
            out["reference"]["profile"] = str(self.profile)
        else:
            out["reference"]["segments"] = [dict(s) for s in self.segments]
        if self.plant:
            out["plant"] = dict(self.plant)
        return out


def validate(data: Mapping[str, Any], source: str = "<config>", base_dir: Path | None = None) -> RunConfig:
    """Check a loaded TOML document against :data:`SCHEMA`; return the resolved :class:`RunConfig`.

    Parameters
    ----------
    data : the parsed TOML (``tomllib.loads``).
    source : file name used in messages.
    base_dir : folder relative ``[reference] profile`` paths are taken from.
    """
    for sec in data:
        if sec not in SECTIONS:
            raise ConfigError(f"{source}: unknown section [{sec}]; sections: "
                              + ", ".join(f"[{s}]" for s in SECTIONS))
    resolved: dict[str, dict[str, Any]] = {}
    for sec, keys in SCHEMA.items():
        table = _table(source, sec, data.get(sec, {}))
        extra = ("segments", "profile") if sec == "reference" else ()
        vals: dict[str, Any] = {}
        for k in table:
            if sec == "sensors" and k not in keys and isinstance(table[k], Mapping):
                continue  # [sensors.<name>]: an extra sensor, below
            if k not in keys and k not in extra:
                known = list(keys) + list(extra) + (["[sensors.<name>] tables"] if sec == "sensors" else [])
                raise _unknown(f"{source}: [{sec}]", k, known)
        for k, spec in keys.items():
            vals[k] = _typed(f"{source}: [{sec}] {k}", spec, table[k]) if k in table else _default(spec.default)
        if sec == "sensors":
            vals.update(_sensor_tables(source, table))
        resolved[sec] = vals

    ct = resolved["controller"]
    law = (ct["kind"], ct["mode"])
    given = data.get("controller", {})
    for k in _GAIN_KEYS:
        if k in given and k not in LAW_KEYS[law]:
            raise ConfigError(f"{source}: [controller] {k}: not used by kind = {law[0]!r}, mode = {law[1]!r} "
                              f"(its keys: {', '.join(LAW_KEYS[law])})")
    for k in _GAIN_KEYS:  # a law's config holds its own gains only (the PI's kp, ki defaults mean nothing to an LQR)
        if k not in LAW_KEYS[law]:
            ct[k] = None
    required = _LAW_REQUIRED.get(law[0], ()) + (("k_phi",) if law == ("lqr", "position") else ())
    for k in required:
        if ct[k] is None:
            raise ConfigError(f"{source}: [controller] {k}: required by kind = {law[0]!r}, mode = {law[1]!r} "
                              f"(write the gains with 'ratetable design')")

    if resolved["controller"]["t_track"] < 1.0 / resolved["loop"]["rate"] * (1 - 1e-12):
        raise ConfigError(f"{source}: [controller] t_track: {resolved['controller']['t_track']!r} s is shorter "
                          f"than the loop period 1/rate = {1.0 / resolved['loop']['rate']!r} s")

    ref = data.get("reference", {})
    has_seg, has_prof = "segments" in ref, "profile" in ref
    if has_seg == has_prof:
        raise ConfigError(f"{source}: [reference]: give exactly one of 'segments' (list of "
                          f"{{rate_dps=, duration=}}) or 'profile' (a profile CSV file)")
    segments: list[dict[str, Any]] = []
    profile = None
    cal = resolved["sensors"].get("encoder_calibration")
    if cal is not None:
        path = Path(cal)
        if not path.is_absolute():
            path = (base_dir or Path.cwd()) / path
        if not path.is_file():
            raise ConfigError(f"{source}: [sensors] encoder_calibration: no such file {str(path)!r}")
        resolved["sensors"]["encoder_calibration"] = str(path.resolve())
    if has_prof:
        p = ref["profile"]
        if not isinstance(p, str) or not p:
            raise ConfigError(f"{source}: [reference] profile: must be a file name, got {p!r}")
        path = Path(p)
        if not path.is_absolute():
            path = (base_dir or Path.cwd()) / path
        if not path.is_file():
            raise ConfigError(f"{source}: [reference] profile: no such file {str(path)!r}")
        profile = path.resolve()
    else:
        segs = ref["segments"]
        if not isinstance(segs, list) or not segs:
            raise ConfigError(f"{source}: [reference] segments: must be a non-empty list of tables "
                              f"{{rate_dps=, duration=}}, got {segs!r}")
        for i, s in enumerate(segs):
            where = f"{source}: [reference] segments[{i}]"
            if not isinstance(s, Mapping):
                raise ConfigError(f"{where}: must be a table {{rate_dps=, duration=}}, got {s!r}")
            for k in s:
                if k not in SEGMENT_KEYS:
                    raise _unknown(where, k, SEGMENT_KEYS)
            seg = {}
            for k, spec in SEGMENT_KEYS.items():
                if k in s:
                    seg[k] = _typed(f"{where}.{k}", spec, s[k])
                elif k in ("rate_dps", "duration"):
                    raise ConfigError(f"{where}: missing required key {k!r} ({spec.doc}, {spec.unit})")
                else:
                    seg[k] = spec.default
            if seg["settle"] is None:
                seg["settle"] = resolved["reference"]["settle"]
            segments.append(seg)

    plant: dict[str, float] = {}
    for k, v in _table(source, "plant", data.get("plant", {})).items():
        plant[k] = _typed(f"{source}: [plant] {k}", Key("float", None), v)

    src = resolved["source"]
    if src["fmu"]:
        fmu = Path(src["fmu"])
        if not fmu.is_absolute():
            fmu = (base_dir or Path.cwd()) / fmu
        if not fmu.is_file():
            raise ConfigError(f"{source}: [source] fmu: no such file {str(fmu)!r}")
        src["fmu"] = str(fmu.resolve())
    if src["recording"]:
        rd = Path(src["recording"])
        if not rd.is_absolute():
            rd = (base_dir or Path.cwd()) / rd
        if not (rd / "meta.json").is_file():
            raise ConfigError(f"{source}: [source] recording: {str(rd)!r} is not a run folder (no meta.json)")
        src["recording"] = str(rd.resolve())
    if src["kind"] == "recorded" and not src["recording"]:
        raise ConfigError(f"{source}: [source] recording: required by kind = 'recorded' (a run folder)")
    if src["kind"] != "recorded" and src["recording"]:
        raise ConfigError(f"{source}: [source] recording: used only by kind = 'recorded', got kind = {src['kind']!r}")
    if src["kind"] == "remote" and not src["address"]:
        raise ConfigError(f"{source}: [source] address: required by kind = 'remote' (host:port)")
    # a key another kind uses, given a value, would be silently unused: refuse it (the defaults are "")
    if src["kind"] != "remote" and src["max_lag_s"] != Q["max_lag_s"]:
        raise ConfigError(f"{source}: [source] max_lag_s: used only by kind = 'remote', got kind = {src['kind']!r}")
    if src["kind"] != "remote" and src["address"]:
        raise ConfigError(f"{source}: [source] address: used only by kind = 'remote', got kind = {src['kind']!r}")
    if src["kind"] != "fmu" and src["map"]:
        raise ConfigError(f"{source}: [source.map]: used only by kind = 'fmu', got kind = {src['kind']!r}")
    if src["kind"] != "fmu" and src["fmu"]:
        raise ConfigError(f"{source}: [source] fmu: used only by kind = 'fmu', got kind = {src['kind']!r}")

    return RunConfig(**resolved, segments=segments, profile=profile, plant=plant, origin=source)


def schema_table() -> list[tuple[str, str, str, str, str]]:
    """Rows ``(key, type, unit, default, meaning)`` of every key, ``[section] key`` order."""
    rows = []
    for sec, keys in SCHEMA.items():
        for k, spec in keys.items():
            d = "(absent)" if spec.default is None else repr(spec.default).replace("True", "true").replace(
                "False", "false").replace("'", '"')
            kind = spec.kind if spec.choices is None else " \\| ".join(f'"{c}"' for c in spec.choices)
            rows.append((f"{sec}.{k}", kind, spec.unit, d, spec.doc))
        if sec == "sensors":
            for k, spec in SENSOR_TABLE_KEYS.items():
                d = "(required)" if spec.default is None else repr(spec.default).replace("True", "true")
                kind = spec.kind if spec.choices is None else " \\| ".join(f'"{c}"' for c in spec.choices)
                rows.append((f"sensors.<name>.{k}", kind, spec.unit, d, spec.doc))
        if sec == "reference":
            rows.append(("reference.segments", "list of tables", "", "", "rate segments (or `profile`)"))
            for k, spec in SEGMENT_KEYS.items():
                d = "(required)" if k in ("rate_dps", "duration") else (
                    "reference.settle" if k == "settle" else repr(spec.default).replace("'", '"'))
                kind = spec.kind if spec.choices is None else " \\| ".join(f'"{c}"' for c in spec.choices)
                rows.append((f"reference.segments[].{k}", kind, spec.unit, d, spec.doc))
            rows.append(("reference.profile", "str", "", "", "profile CSV (t,phi_ref,w_ref,a_ref,v_ff), "
                         "relative to the config file"))
    rows.append(("plant.<FMU parameter>", "float", "SI", "FMU start value", "parameter override, e.g. J = 0.6"))
    return rows
