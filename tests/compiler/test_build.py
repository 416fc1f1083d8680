"""The FMU build is skipped when the sources are unchanged and redone when they change."""

from __future__ import annotations

import shutil

import pytest

from ratetable.compiler.build import build_fmu, fmu_hash, library_path, source_hash
from ratetable.errors import FmuError


def test_rebuild_only_when_sources_change(tmp_path):
    lib = tmp_path / "modelica"
    shutil.copytree(library_path(), lib)
    out = tmp_path / "RateTable.fmu"
    first = build_fmu(out, library=lib)
    assert first.built and fmu_hash(out) == first.hash == source_hash(lib)
    mtime = out.stat().st_mtime_ns

    again = build_fmu(out, library=lib)
    assert not again.built and out.stat().st_mtime_ns == mtime

    mo = lib / "RateTable" / "Components" / "Inertia.mo"
    mo.write_text(mo.read_text().replace("= 1 \"Moment of inertia", "= 1.5 \"Moment of inertia"))
    changed = build_fmu(out, library=lib)
    assert changed.built and changed.hash != first.hash and fmu_hash(out) == changed.hash


def test_a_file_ratetable_did_not_build_is_rebuilt_only_with_force(tmp_path):
    """Our builds are atomic (packed to a temporary name, then renamed), so a file at the path without our
    source hash is somebody else's: refused, and replaced only on request."""
    out = tmp_path / "RateTable.fmu"
    out.write_bytes(b"not a zip")
    assert fmu_hash(out) is None
    with pytest.raises(FmuError, match="exists and was not built by ratetable"):
        build_fmu(out)
    assert out.read_bytes() == b"not a zip"
    assert build_fmu(out, force=True).built
