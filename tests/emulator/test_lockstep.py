"""The lockstep emulator's timeout (:data:`ratetable.hardware.protocol.LOCKSTEP_TIMEOUT_S`) on an in-process
server (the real EmulatedTable and EmulatorServer, threads of this process; the timeout shortened to 0.3 s):
it faults a table whose controlling stream is open and does not answer, and leaves alone a table whose host
has gone (its run ended, its stream closed): the next host's run works however long the table sat idle."""

from __future__ import annotations

import threading
import time

import pytest

from ratetable.hardware import TableDriver
from ratetable.hardware import protocol as P

TIMEOUT_S = 0.3


@pytest.fixture
def lockstep_server(table_fmu, monkeypatch):
    from ratetable.compose import build_table
    from ratetable.config.schema import validate
    from ratetable.emulator import EmulatedTable, EmulatorServer

    monkeypatch.setattr(P, "LOCKSTEP_TIMEOUT_S", TIMEOUT_S)
    cfg = validate({"reference": {"segments": [{"rate_dps": 0.0, "duration": 1.0}]}}, "<defaults>")
    emu = EmulatedTable(build_table(cfg, fmu_path=table_fmu), 1.0 / cfg.loop["rate"], lockstep=True)
    server = EmulatorServer(emu, "127.0.0.1", 0)
    th = threading.Thread(target=server.serve_forever, daemon=True)
    th.start()
    try:
        yield f"127.0.0.1:{server.port}"
    finally:
        server.close()
        th.join(timeout=5.0)


def _host_run(address):
    from ratetable.loop.controllers import PIRateController
    from ratetable.loop.runner import LoopRunner
    from ratetable.source.remote import RemoteTable

    with RemoteTable(address) as src:
        rec = LoopRunner(src, PIRateController(lambda t: 0.01, 1e-3)).run(0.05)
        return rec, src


def test_a_table_whose_host_went_away_does_not_fault_and_a_silent_host_does(lockstep_server):
    rec, src = _host_run(lockstep_server)
    assert len(rec["t"]) == 50 and src.late == 0
    time.sleep(3 * TIMEOUT_S)  # no stream open: nothing could answer, the table waits frozen
    rec, src = _host_run(lockstep_server)  # its *RST would report a latched lockstep fault
    assert len(rec["t"]) == 50 and src.late == 0
    # a host with its stream open that stops answering: the table faults, saying so
    with TableDriver(lockstep_server, timeout=5.0) as drv:
        drv.write("*RST")
        with drv.open_stream() as st:
            st.receive()
            drv.write("MODE:HOST")
            time.sleep(3 * TIMEOUT_S)
            errs = drv.errors()
            assert any(code == -200 and "lockstep: no command frame for frame 0" in msg for code, msg in errs), errs
            assert P.STATUS["fault"] & int(drv.query("READ:STATUS?"))
