"""Build the table FMU from the bundled Modelica library, skipping when fresh.

The FMU carries the SHA-256 of its inputs (every ``.mo`` and ``package.order``
file of the library, plus the compiler's own Python sources) in the
``description`` attribute of its model description.  :func:`ensure_fmu`
rebuilds when that hash differs from the sources', so anything that loads the
FMU through it never runs a stale one.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import os
import re
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path

from ratetable.compiler.causalise import CausalModel, causalise
from ratetable.compiler.flatten import flatten_library
from ratetable.compiler.fmu_export import export_fmu
from ratetable.errors import FmuError

__all__ = [
    "TOP_MODEL",
    "library_path",
    "default_fmu_path",
    "source_hash",
    "fmu_hash",
    "build_fmu",
    "ensure_fmu",
    "own_fmu",
    "BuildResult",
    "table_model",
]

log = logging.getLogger(__name__)

#: The Modelica class exported as the table FMU.
TOP_MODEL = "RateTable.Tables.DirectDriveTable"
_HASH_TAG = "ratetable-source-sha256="


def library_path() -> Path:
    """The bundled Modelica library folder (``modelica/`` of the source tree)."""
    return Path(__file__).resolve().parent.parent / "modelica"


def default_fmu_path() -> Path:
    """Where the table FMU lives unless told otherwise.

    ``$RATETABLE_FMU`` if set; else ``fmu/RateTable.fmu`` of the source tree
    when running from a checkout; else ``$XDG_CACHE_HOME/ratetable`` (or
    ``~/.cache/ratetable``).
    """
    env = os.environ.get("RATETABLE_FMU")
    if env:
        return Path(env)
    pkg = Path(__file__).resolve().parent.parent
    repo = pkg.parent.parent
    if (repo / "fmu").is_dir() and (repo / "modelica" / "RateTable").is_dir():
        return repo / "fmu" / "RateTable.fmu"
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return cache / "ratetable" / "RateTable.fmu"


def source_hash(library: str | os.PathLike | None = None, model: str = TOP_MODEL) -> str:
    """SHA-256 of the library sources, the top model name and the compiler code."""
    lib = Path(library) if library is not None else library_path()
    h = hashlib.sha256(model.encode())
    files = sorted(p for p in lib.rglob("*") if p.is_file() and p.name.endswith((".mo", "package.order")))
    if not files:
        raise FmuError(f"no Modelica sources under {lib}")
    for p in files:
        h.update(p.relative_to(lib).as_posix().encode() + b"\0" + p.read_bytes() + b"\0")
    for p in sorted(Path(__file__).parent.glob("*.py")):
        h.update(p.name.encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()


def fmu_hash(path: str | os.PathLike) -> str | None:
    """The source hash an FMU carries, or None if absent or unreadable."""
    try:
        with zipfile.ZipFile(path) as z:
            xml = z.read("modelDescription.xml").decode("utf-8", "replace")
    except (OSError, KeyError, zipfile.BadZipFile):
        return None
    m = re.search(re.escape(_HASH_TAG) + r"([0-9a-f]{64})", xml)
    return m.group(1) if m else None


@dataclass(frozen=True)
class BuildResult:
    path: Path
    built: bool  # False: skipped, the FMU was up to date
    hash: str


@functools.lru_cache(maxsize=8)
def _table_model_cached(library: str, model: str, digest: str) -> CausalModel:
    return causalise(flatten_library(library, model))


def table_model(library: str | os.PathLike | None = None, model: str = TOP_MODEL) -> CausalModel:
    """The causalised symbolic table model (cached per source hash).

    This is the same CasADi model the FMU is generated from; use it for
    optimisation and linearisation.
    """
    lib = str(Path(library) if library is not None else library_path())
    return _table_model_cached(lib, model, source_hash(lib, model))


def build_fmu(out: str | os.PathLike | None = None, *, library: str | os.PathLike | None = None,
              model: str = TOP_MODEL, force: bool = False, progress: bool | None = None) -> BuildResult:
    """Build the FMU unless ``out`` already carries the current source hash.

    ``progress`` (default: stderr is a terminal) shows the two stages of a
    build (pymoca flattening and causalisation; CasADi export and gcc) on
    stderr; nothing is shown when the FMU is up to date.
    """
    out = Path(out) if out is not None else default_fmu_path()
    lib = Path(library) if library is not None else library_path()
    digest = source_hash(lib, model)
    if out.exists() and not force and fmu_hash(out) is None:
        # not an FMU ratetable built (no source hash in it): a user's file is never written over
        raise FmuError(f"{out} exists and was not built by ratetable (no {_HASH_TAG.rstrip('=')} in its model "
                       f"description); ratetable does not write over it (use --force to replace it, or another path)")
    if not force and out.exists() and fmu_hash(out) == digest:
        log.info("%s is up to date (%s)", out, digest[:12])
        return BuildResult(out, False, digest)
    from tqdm import tqdm

    show = sys.stderr.isatty() if progress is None else progress
    with tqdm(total=2, bar_format="{desc}[{elapsed}]", disable=not show, leave=False, file=sys.stderr) as bar:
        bar.set_description(f"building {out.name}: 1/2 flatten + causalise (pymoca)")
        causal = _table_model_cached(str(lib), model, digest)
        bar.update(1)
        bar.set_description(f"building {out.name}: 2/2 export + compile (CasADi, gcc)")
        export_fmu(causal, out, identifier=model.split(".")[-1],
                   description=f"{model} built by ratetable from Modelica; {_HASH_TAG}{digest}")
        bar.update(1)
    log.info("built %s (%s)", out, digest[:12])
    return BuildResult(out, True, digest)


def own_fmu() -> BuildResult:
    """ratetable's FMU at the default location (:func:`default_fmu_path`, ``$RATETABLE_FMU`` included),
    built there first when missing or built from other sources; a file there that ratetable did not build
    (no source hash) is used as given, never rebuilt (``built`` False)."""
    out = default_fmu_path()
    if out.exists() and fmu_hash(out) is None:
        log.info("%s was not built by ratetable: used as given, not rebuilt", out)
        return BuildResult(out, False, "")
    return build_fmu(out)


def ensure_fmu(path: str | os.PathLike | None = None) -> Path:
    """Path of the table FMU to load: ratetable's own, built first if missing or stale; never a user's file
    written.

    * ``path`` None: :func:`own_fmu`.
    * ``path`` given: used as given when it exists and is not a stale ratetable FMU (a stale one is an error
      naming the command that rebuilds it: a file outside the default location is never written).
    """
    if path is None:
        return own_fmu().path
    out = Path(path)
    if not out.is_file():
        raise FmuError(f"FMU not found: {out}")
    h = fmu_hash(out)
    if h is not None and h != source_hash():
        raise FmuError(f"{out} is a ratetable FMU built from other sources (stale); ratetable rebuilds only its own "
                       f"default FMU -- rebuild this one with 'ratetable build-fmu --out {out} --force'")
    return out
