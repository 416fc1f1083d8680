"""A user's FMU is never written: not through $RATETABLE_FMU, not through --fmu, not by build_fmu."""

from __future__ import annotations

import hashlib
import zipfile

import pytest

from ratetable.cli import main
from ratetable.compiler.build import build_fmu, ensure_fmu, fmu_hash
from ratetable.errors import FmuError

CFG = """
[run]
name = "user"
plots = false
csv = false
[sensors]
enabled = false
[reference]
segments = [{rate_dps = 1.0, duration = 0.2}]
"""


def _foreign_copy(src, dst):
    """ratetable's FMU with the source-hash tag taken out of its model description (a 'third-party' FMU)."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = data.replace(b"ratetable-source-sha256=", b"built-elsewhere=")
            zout.writestr(item, data)
    assert fmu_hash(dst) is None
    return hashlib.sha256(dst.read_bytes()).hexdigest()


def test_user_fmu_is_byte_identical_after_every_route(table_fmu, tmp_path, monkeypatch):
    user = tmp_path / "Vendor.fmu"
    before = _foreign_copy(table_fmu, user)
    # $RATETABLE_FMU pointing at it: used as given, not rebuilt (the old behaviour overwrote it)
    monkeypatch.setenv("RATETABLE_FMU", str(user))
    assert ensure_fmu() == user
    cfg = tmp_path / "c.toml"
    cfg.write_text(CFG)
    assert main(["run", str(cfg), "--out", str(tmp_path / "runs"), "--no-progress"]) == 0
    monkeypatch.delenv("RATETABLE_FMU")
    # --fmu and [source] fmu
    assert main(["run", str(cfg), "--out", str(tmp_path / "runs"), "--no-progress", "--fmu", str(user)]) == 0
    cfg.write_text(CFG + f'\n[source]\nfmu = "{user}"\n')
    assert main(["run", str(cfg), "--out", str(tmp_path / "runs"), "--no-progress"]) == 0
    # build_fmu refuses to write over it without --force
    with pytest.raises(FmuError, match=r"Vendor\.fmu exists and was not built by ratetable"):
        build_fmu(user)
    assert hashlib.sha256(user.read_bytes()).hexdigest() == before


def test_a_stale_ratetable_fmu_elsewhere_is_an_error_not_a_rebuild(table_fmu, tmp_path):
    stale = tmp_path / "Old.fmu"
    with zipfile.ZipFile(table_fmu) as zin, zipfile.ZipFile(stale, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                h = fmu_hash(table_fmu).encode()
                data = data.replace(h, b"0" * len(h))
            zout.writestr(item, data)
    before = stale.read_bytes()
    with pytest.raises(FmuError, match=r"Old\.fmu is a ratetable FMU built from other sources \(stale\)"):
        ensure_fmu(stale)
    assert stale.read_bytes() == before
