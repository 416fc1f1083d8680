"""Reading run configs (TOML, stdlib ``tomllib``) and writing the resolved config back.

The bundled demo scenario is ``ratetable/data/demo.toml``, found through
``importlib.resources`` so it works from an installed wheel as from a
checkout.  :func:`dumps` writes a :class:`~ratetable.config.schema.RunConfig`
with every default filled in: a run folder's ``config.toml`` re-runs the
same run with ``ratetable run``.  (No TOML writer in the stdlib; the config
only holds strings, numbers, booleans and a list of flat tables, so a
small writer suffices, and a test loads its output back with ``tomllib``.)
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from ratetable.config.schema import SCHEMA, SEGMENT_KEYS, RunConfig, validate
from ratetable.errors import ConfigError

__all__ = ["load_config", "loads", "load_demo", "demo_text", "dumps", "DEMO"]

#: Resource name of the bundled demo scenario (in package ``ratetable``).
DEMO = "data/demo.toml"

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def loads(text: str, source: str = "<config>", base_dir: Path | None = None) -> RunConfig:
    """Parse and validate TOML text (``source`` names it in messages)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML: {exc}") from None
    return validate(data, source, base_dir)


def load_config(path: str | Path) -> RunConfig:
    """Read a run config file; relative paths inside it are relative to its folder."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")  # -sig: accept a UTF-8 BOM (Excel, Notepad)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the config: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text: {exc}") from None
    return loads(text, str(path), path.resolve().parent)


def demo_text() -> str:
    """Text of the bundled demo config."""
    return resources.files("ratetable").joinpath(DEMO).read_text(encoding="utf-8")


def load_demo() -> RunConfig:
    """The bundled demo scenario."""
    return loads(demo_text(), "ratetable/" + DEMO)


# --------------------------------------------------------------------------- writing
def _key(k: str) -> str:
    return k if _BARE_KEY.match(k) else json.dumps(k)


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ConfigError(f"cannot write non-finite value {v!r} to TOML")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string (JSON escapes are TOML escapes)
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise ConfigError(f"cannot write {type(v).__name__} value {v!r} to TOML")


def dumps(cfg: RunConfig, header: str = "") -> str:
    """The resolved config as TOML (units as comments); ``tomllib.loads`` reads it back."""
    d = cfg.to_dict()
    lines = [f"# {h}" for h in header.splitlines()] if header else []
    for sec, vals in d.items():
        lines.append(f"\n[{sec}]")
        spec = SCHEMA.get(sec, {})
        for k, v in vals.items():
            if k == "segments":
                units = ", ".join(f"{n} [{s.unit}]" for n, s in SEGMENT_KEYS.items() if s.unit)
                lines.append(f"segments = [  # {units}")
                lines += [f"  {_value(s)}," for s in v]
                lines.append("]")
                continue
            unit = spec[k].unit if k in spec else ("SI" if sec == "plant" else "")
            lines.append(f"{_key(k)} = {_value(v)}" + (f"  # {unit}" if unit and unit != "1" else ""))
    return "\n".join(lines).lstrip("\n") + "\n"
