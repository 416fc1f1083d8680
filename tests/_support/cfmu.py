"""Small FMI 3.0 Model Exchange FMUs built from C sources kept in the test suite (``cfmu/``).

Written for ratetable's tests, not copied: ``cfmu/me_runtime.c`` is a minimal
Model Exchange runtime that *enforces the FMI calling sequence* (a call in
the wrong state returns fmi3Error and logs "Illegal call sequence"), the
model files hold the equations, and this module writes the model
description, generates the functions the models do not implement (from the
FMI headers that ship with FMPy; they return fmi3Error), compiles with gcc
and packs the archive.  The variables' names come from the model
description only, so one binary serves under several naming schemes.

Models (``MODELS``):

* ``dahlquist``: dx/dt = k x, x(0) = x0 (exact solution x0 exp(k t));
* ``van_der_pol``: Van der Pol's oscillator (nonlinear, no exact solution);
* ``bouncing_ball`` (state events), ``stair`` (time events) and ``step_counter`` (step events);
* ``stepped_table``: a table (input ``v_cmd``, outputs ``phi``, ``w``) whose step events move it;
* ``vendor_table``: a third-party rate table without sensors, states in the
  order (current, rate, angle), an array, an Int32 and a Boolean parameter
  (equations in ``cfmu/vendor_table.c`` and :func:`vendor_rhs`).
"""

from __future__ import annotations

import math
import re
import subprocess
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

HERE = Path(__file__).resolve().parent / "cfmu"


@dataclass(frozen=True)
class Var:
    vr: int
    key: str              # the model's own name for the variable (the default name in the description)
    type: str = "Float64"
    causality: str = "local"
    variability: str = "continuous"
    initial: str | None = None
    start: str | None = None
    unit: str = ""
    derivative: int | None = None   # vr of the state this is the derivative of
    dims: tuple = ()
    description: str = ""


TOKENS = {"dahlquist": "{8c4e810f-3df3-4a00-8276-176fa3c9f000}",
          "vendor_table": "{5b0d7c6e-1a2b-4c3d-9e8f-0a1b2c3d4e5f}",
          "bouncing_ball": "{0e1a2b3c-4d5e-4f60-8172-8394a5b6c7d8}",
          "stair": "{7f6e5d4c-3b2a-4190-8f7e-6d5c4b3a2910}",
          "van_der_pol": "{2c3d4e5f-6a7b-4c8d-9e0f-1a2b3c4d5e6f}",
          "step_counter": "{9a8b7c6d-5e4f-4031-9283-7465a4b3c2d1}",
          "stepped_table": "{3d2c1b0a-9f8e-4d7c-a6b5-c4d3e2f1a0b9}"}
#: Models whose FMU needs CompletedIntegratorStep (step events); the others declare they do not.
NEEDS_COMPLETED_STEP = {"step_counter", "stepped_table"}
#: Event indicators of each model (state events).
EVENT_INDICATORS = {"bouncing_ball": (1,)}  # the indicator is the height h (vr 1) while the ball flies

MODELS: dict[str, list[Var]] = {
    "dahlquist": [
        Var(0, "time", causality="independent"),
        Var(1, "x", causality="output", initial="exact", start="1"),
        Var(2, "der(x)", derivative=1),
        Var(3, "k", causality="parameter", variability="tunable", start="-1", unit="1/s"),
        Var(4, "x0", causality="parameter", variability="fixed", start="1"),
    ],
    "bouncing_ball": [
        Var(0, "time", causality="independent", unit="s"),
        Var(1, "h", causality="output", initial="exact", start="1", unit="m", description="height"),
        Var(2, "der(h)", derivative=1, unit="m/s"),
        Var(3, "v", causality="output", initial="exact", start="0", unit="m/s", description="velocity"),
        Var(4, "der(v)", derivative=3, unit="m/s2"),
        Var(5, "g", causality="parameter", variability="fixed", start="9.81", unit="m/s2"),
        Var(6, "e", causality="parameter", variability="tunable", start="0.7", description="restitution"),
        Var(7, "v_min", causality="parameter", variability="fixed", start="0.1", unit="m/s"),
    ],
    "stair": [
        Var(0, "time", causality="independent", unit="s"),
        Var(1, "y", causality="output", variability="discrete", initial="exact", start="1"),
        Var(2, "x", causality="output", initial="exact", start="0", description="integral of y"),
        Var(3, "der(x)", derivative=2),
        Var(4, "period", causality="parameter", variability="fixed", start="1", unit="s"),
        Var(6, "lift", causality="input", variability="discrete", start="0", description="added to dx/dt"),
    ],
    "van_der_pol": [
        Var(0, "time", causality="independent"),
        Var(1, "x0", causality="output", initial="exact", start="2"),
        Var(2, "der(x0)", derivative=1),
        Var(3, "x1", causality="output", initial="exact", start="0"),
        Var(4, "der(x1)", derivative=3),
        Var(5, "mu", causality="parameter", variability="tunable", start="1"),
    ],
    "step_counter": [
        Var(0, "time", causality="independent"),
        Var(1, "x", causality="output", initial="exact", start="0"),
        Var(2, "der(x)", derivative=1),
        Var(3, "y", causality="output", variability="discrete", initial="exact", start="0"),
    ],
    "stepped_table": [
        Var(0, "time", causality="independent", unit="s"),
        Var(1, "phi", causality="output", initial="exact", start="0", unit="rad", description="table angle"),
        Var(2, "der(phi)", derivative=1, unit="rad/s"),
        Var(3, "w", causality="output", initial="exact", start="0", unit="rad/s", description="table rate"),
        Var(4, "der(w)", derivative=3, unit="rad/s2"),
        Var(5, "y", causality="output", variability="discrete", initial="exact", start="0",
            description="step events so far"),
        Var(6, "v_cmd", causality="input", start="0", unit="V", description="command"),
    ],
    "vendor_table": [
        Var(0, "time", causality="independent", unit="s"),
        Var(1, "i", initial="exact", start="0", unit="A", description="motor current (state)"),
        Var(2, "der(i)", derivative=1, unit="A/s"),
        Var(3, "w", causality="output", initial="exact", start="0", unit="rad/s", description="table rate"),
        Var(4, "der(w)", derivative=3, unit="rad/s2"),
        Var(5, "phi", causality="output", initial="exact", start="0", unit="rad", description="table angle"),
        Var(6, "der(phi)", derivative=5, unit="rad/s"),
        Var(7, "a", causality="output", unit="rad/s2", description="angular acceleration"),
        Var(8, "i_motor", causality="output", unit="A", description="motor current"),
        Var(9, "v_cmd", causality="input", start="0", unit="V", description="amplifier command"),
        Var(10, "tau_dist", causality="input", start="0", unit="N.m", description="load torque"),
        Var(11, "J", causality="parameter", variability="tunable", start="0.8", unit="kg.m2"),
        Var(12, "R", causality="parameter", variability="tunable", start="1.5", unit="Ohm"),
        Var(13, "L", causality="parameter", variability="tunable", start="0.006", unit="H"),
        Var(14, "kt", causality="parameter", variability="tunable", start="1.2", unit="N.m/A"),
        Var(15, "ke", causality="parameter", variability="tunable", start="1.2", unit="V.s/rad"),
        Var(16, "c_v", causality="parameter", variability="tunable", start="0.02", unit="N.m.s/rad"),
        Var(17, "T_C", causality="parameter", variability="tunable", start="0.015", unit="N.m"),
        Var(18, "w_eps", causality="parameter", variability="tunable", start="0.002", unit="rad/s"),
        Var(19, "V_sat", causality="parameter", variability="tunable", start="40", unit="V"),
        Var(20, "inertia_tensor", causality="parameter", variability="fixed", start="1 0 0 0 1 0 0 0 1",
            unit="kg.m2", dims=(3, 3), description="platform inertia tensor"),
        Var(21, "n_pole_pairs", type="Int32", causality="parameter", variability="fixed", start="4"),
        Var(22, "friction_on", type="Boolean", causality="parameter", variability="fixed", start="true"),
    ],
}

#: A vendor's names for the vendor table's interface variables (the rest keep the model's names).
VENDOR_NAMES = {"w": "table.speed", "phi": "table.angle", "a": "table.accel", "i_motor": "motor.current",
                "v_cmd": "amp.u", "tau_dist": "load.torque", "i": "motor.i", "der(i)": "der(motor.i)",
                "der(w)": "der(table.speed)", "der(phi)": "der(table.angle)"}

#: Parameters of the vendor table (the model description's start values).
VENDOR_PARAMETERS = {v.key: float(v.start) for v in MODELS["vendor_table"][11:20]}

_UNITS = {"s": "s=\"1\"", "A": "A=\"1\"", "A/s": "A=\"1\" s=\"-1\"", "rad/s": "rad=\"1\" s=\"-1\"",
          "rad/s2": "rad=\"1\" s=\"-2\"", "rad": "rad=\"1\"", "V": "kg=\"1\" m=\"2\" s=\"-3\" A=\"-1\"",
          "N.m": "kg=\"1\" m=\"2\" s=\"-2\"", "kg.m2": "kg=\"1\" m=\"2\"",
          "Ohm": "kg=\"1\" m=\"2\" s=\"-3\" A=\"-2\"", "H": "kg=\"1\" m=\"2\" s=\"-2\" A=\"-2\"",
          "N.m/A": "kg=\"1\" m=\"2\" s=\"-2\" A=\"-1\"", "V.s/rad": "kg=\"1\" m=\"2\" s=\"-2\" A=\"-1\" rad=\"-1\"",
          "N.m.s/rad": "kg=\"1\" m=\"2\" s=\"-1\" rad=\"-1\"", "1/s": "s=\"-1\"", "m": "m=\"1\"",
          "m/s": "m=\"1\" s=\"-1\"", "m/s2": "m=\"1\" s=\"-2\""}


def vendor_rhs(x, u, tau, p):
    """The vendor table's equations (independent of the C file, for reference integrations):
    state ``x = (i, w, phi)``, command ``u`` [V], load torque ``tau`` [N.m], parameters ``p``."""
    i, w, _ = x
    volt = p["V_sat"] * math.tanh(u / p["V_sat"])
    di = (volt - p["R"] * i - p["ke"] * w) / p["L"]
    dw = (p["kt"] * i - p["c_v"] * w - p["T_C"] * math.tanh(w / p["w_eps"]) + tau) / p["J"]
    return [di, dw, w]


def model_description(model: str, names: dict | None = None, drop=(), cs_only: bool = False,
                      fmi_version: str = "3.0") -> str:
    """modelDescription.xml of ``model`` with variables renamed by ``names`` (key -> name) and the
    variables ``drop`` (keys) left out."""
    if fmi_version.startswith("2."):
        return _fmi2_description(model, names, drop, cs_only)
    names = names or {}
    vs = [v for v in MODELS[model] if v.key not in drop]
    ident = model
    kind = _interfaces(ident, cs_only, 3)
    units = sorted({v.unit for v in vs if v.unit})
    out = ['<?xml version="1.0" encoding="UTF-8"?>',
           f'<fmiModelDescription fmiVersion="{fmi_version}" modelName="{ident}" '
           f'instantiationToken="{TOKENS[model]}" generationTool="ratetable tests/_support/cfmu.py">',
           f"  {kind}"]
    if units:  # the schema wants at least one unit in a UnitDefinitions element
        out += ["  <UnitDefinitions>"] + [f'    <Unit name="{u}"><BaseUnit {_UNITS[u]}/></Unit>' for u in units]
        out += ["  </UnitDefinitions>"]
    out += ["  <ModelVariables>"]
    for v in vs:
        a = [f"name={quoteattr(names.get(v.key, v.key))}", f'valueReference="{v.vr}"',
             f'causality="{v.causality}"', f'variability="{v.variability}"']
        if v.initial:
            a.append(f'initial="{v.initial}"')
        if v.start is not None:
            a.append(f'start="{v.start}"')
        if v.unit and v.type == "Float64":
            a.append(f'unit="{v.unit}"')
        if v.derivative is not None:
            a.append(f'derivative="{v.derivative}"')
        if v.description:
            a.append(f"description={quoteattr(v.description)}")
        inner = "".join(f'<Dimension start="{d}"/>' for d in v.dims)
        out.append(f"    <{v.type} {' '.join(a)}>{inner}</{v.type}>" if inner else f"    <{v.type} {' '.join(a)}/>")
    out += ["  </ModelVariables>", "  <ModelStructure>"]
    out += [f'    <Output valueReference="{v.vr}"/>' for v in vs if v.causality == "output"]
    out += [f'    <ContinuousStateDerivative valueReference="{v.vr}"/>' for v in vs if v.derivative is not None]
    out += [f'    <InitialUnknown valueReference="{v.vr}"/>' for v in vs
            if (v.causality == "output" and v.initial != "exact") or v.derivative is not None]
    out += [f'    <EventIndicator valueReference="{vr}"/>' for vr in EVENT_INDICATORS.get(model, ())]
    out += ["  </ModelStructure>", "</fmiModelDescription>", ""]
    return "\n".join(out)


def _interfaces(ident: str, which, version: int) -> str:
    """The interface elements: ``which`` False/"me" Model Exchange, True/"cs" Co-Simulation, "both"."""
    which = {False: "me", True: "cs"}.get(which, which)
    needs = ident in NEEDS_COMPLETED_STEP
    flag = (f' needsCompletedIntegratorStep="{str(needs).lower()}"' if version == 3
            else ("" if needs else ' completedIntegratorStepNotNeeded="true"'))
    me = f'<ModelExchange modelIdentifier="{ident}"{flag}' + (' canGetAndSetFMUState="false"/>' if version == 3
                                                              else "/>")
    cs = f'<CoSimulation modelIdentifier="{ident}" canHandleVariableCommunicationStepSize="true"/>'
    return {"me": me, "cs": cs, "both": me + "\n  " + cs}[which]


def _fmi2_description(model: str, names: dict | None = None, drop=(), cs_only: bool = False) -> str:
    """The FMI 2.0 model description of ``model`` (scalar variables only: FMI 2.0 has no arrays, so
    they are left out; 1-based variable indices in the model structure)."""
    names = names or {}
    vs = [v for v in MODELS[model] if not v.dims and v.key not in drop]
    index = {v.vr: i + 1 for i, v in enumerate(vs)}
    kind = _interfaces(model, cs_only, 2)
    nz = len(EVENT_INDICATORS.get(model, ()))
    units = sorted({v.unit for v in vs if v.unit and v.type == "Float64"})
    out = ['<?xml version="1.0" encoding="UTF-8"?>',
           f'<fmiModelDescription fmiVersion="2.0" modelName="{model}" guid="{TOKENS[model]}" '
           f'numberOfEventIndicators="{nz}" generationTool="ratetable tests/_support/cfmu.py">',
           f"  {kind}"]
    if units:  # the schema wants at least one unit in a UnitDefinitions element
        out += ["  <UnitDefinitions>"] + [f'    <Unit name="{u}"><BaseUnit {_UNITS[u]}/></Unit>' for u in units]
        out += ["  </UnitDefinitions>"]
    out += ["  <ModelVariables>"]
    fmi2_type = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean"}
    for v in vs:
        attrs = []
        if v.derivative is not None:
            attrs.append(f'derivative="{index[v.derivative]}"')
        if v.start is not None and not (v.causality == "independent"):
            attrs.append(f'start="{v.start}"')
        if v.unit and v.type == "Float64":
            attrs.append(f'unit="{v.unit}"')
        init = f' initial="{v.initial}"' if v.initial else ""
        desc = f" description={quoteattr(v.description)}" if v.description else ""
        out.append(f'    <ScalarVariable name={quoteattr(names.get(v.key, v.key))} valueReference="{v.vr}" '
                   f'causality="{v.causality}" variability="{v.variability}"{init}{desc}>'
                   f'<{fmi2_type[v.type]} {" ".join(attrs)}/></ScalarVariable>')
    out += ["  </ModelVariables>", "  <ModelStructure>", "    <Outputs>"]
    out += [f'      <Unknown index="{index[v.vr]}"/>' for v in vs if v.causality == "output"]
    out += ["    </Outputs>", "    <Derivatives>"]
    out += [f'      <Unknown index="{index[v.vr]}"/>' for v in vs if v.derivative is not None]
    out += ["    </Derivatives>", "    <InitialUnknowns>"]
    out += [f'      <Unknown index="{index[v.vr]}"/>' for v in vs
            if (v.causality == "output" and v.initial != "exact") or v.derivative is not None]
    out += ["    </InitialUnknowns>", "  </ModelStructure>", "</fmiModelDescription>", ""]
    return "\n".join(out)


def _stubs(implemented: set[str], version: int = 3) -> str:
    """C definitions of the FMI functions of ``version`` not in ``implemented``: they fail."""
    from ratetable.compiler.fmu_export import fmi_headers

    text = (Path(fmi_headers()) / f"fmi{version}FunctionTypes.h").read_text()
    out = []
    ret_re = rf"fmi{version}Status|fmi{version}Instance|fmi{version}Component|void|const char\*"
    for ret, name, args in re.findall(rf"typedef\s+({ret_re})\s+(fmi{version}\w+)TYPE\s*\(([^;]*?)\);", text,
                                      flags=re.S):
        if name in implemented:
            continue
        args = " ".join(args.split())
        if ret.endswith("Status"):
            body = f"return fmi{version}Error;"
        elif ret.endswith(("Instance", "Component")):
            body = "return NULL;"
        elif ret == "void":
            body = ""
        else:
            body = f'return "{version}.0";'
        out.append(f"{ret} {name}({args}) {{ {body} }}")
    return "\n".join(out) + "\n"


def build(model: str, out: Path, *, names: dict | None = None, drop=(), cs_only: bool = False,
          fmi_version: str = "3.0") -> Path:
    """Build the FMU ``out`` (a ``.fmu`` path) of ``model``; returns ``out``."""
    from fmpy import platform, platform_tuple

    from ratetable.compiler.fmu_export import fmi_headers

    out = Path(out)
    version = int(fmi_version[0])
    runtime = (HERE / ("me2_runtime.c" if version == 2 else "me_runtime.c")).read_text()
    implemented = set(re.findall(rf"^[A-Za-z].*?\b(fmi{version}[A-Z]\w*)\(", runtime, flags=re.M))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        src = tmp / "all.c"
        src.write_text(f'#include "{model}.c"\n' + _stubs(implemented, version))
        so = tmp / f"{model}.so"
        cmd = ["gcc", "-shared", "-fPIC", "-O2", "-Wall", "-Werror", "-Wno-unused-function"] + \
              (["-DFMI2"] if version == 2 else []) + [
               f"-I{HERE}", f"-I{fmi_headers()}", "-o", str(so), str(src), "-lm"]
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode:
            raise RuntimeError(f"gcc failed:\n{res.stderr}")
        with zipfile.ZipFile(out, "w") as z:
            z.writestr("modelDescription.xml", model_description(model, names, drop, cs_only, fmi_version))
            z.write(so, f"binaries/{platform if version == 2 else platform_tuple}/{model}.so")
            z.write(HERE / f"{model}.c", f"sources/{model}.c")
    return out
