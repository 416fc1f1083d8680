"""Ctrl-C in a command: "interrupted", what was written is kept (and named), exit code 130, no traceback."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import ratetable.cli.profile
from ratetable.cli import main
from ratetable.profiles.ocp import ShootingProblem


def test_interrupt_keeps_and_names_what_was_written(tmp_path, monkeypatch, capsys):
    """Ctrl-C while the plot is drawn: the profile CSV, already written, stays and is named."""
    def ctrl_c(res, path):
        raise KeyboardInterrupt

    monkeypatch.setattr(ratetable.cli.profile, "plot", ctrl_c)
    out = tmp_path / "p.csv"
    rc = main(["profile", "--kind", "dwell", "--rate", "0.5", "--from", "0.5", "--duration", "1",
               "--out", str(out), "--plot", str(tmp_path / "p.png")])
    assert rc == 130
    err = capsys.readouterr().err
    assert "ratetable profile: interrupted" in err and f"kept what was written: {out}" in err
    assert out.stat().st_size > 0 and "Traceback" not in err


def test_ctrl_c_inside_ipopt_is_an_interrupt_not_a_solver_failure(tmp_path, monkeypatch, capsys):
    """IPOPT catches the KeyboardInterrupt and returns NonIpopt_Exception_Thrown: still reported as interrupted.

    The SIGINT is sent 0.3 s after the real solve starts (a min-time solve takes seconds), so it lands
    inside IPOPT's iterations.
    """
    real = ShootingProblem.solve
    sent = []

    def solve_then_ctrl_c(self, *a, **k):
        if not sent:
            sent.append(threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT)))
            sent[0].start()
        return real(self, *a, **k)

    monkeypatch.setattr(ShootingProblem, "solve", solve_then_ctrl_c)
    out = tmp_path / "p.csv"
    # --method ocp: by default this request gets the bang-bang closed form, no IPOPT
    rc = main(["profile", "--kind", "min-time", "--to", "20", "--method", "ocp", "--out", str(out),
               "--no-progress"])
    sent[0].join()
    err = capsys.readouterr().err
    assert rc == 130, err
    assert "ratetable profile: interrupted" in err
    assert "IPOPT failed" not in err and not out.exists()


def test_real_sigint_to_a_running_command(tmp_path):
    """A real Ctrl-C (SIGINT to the process group) during a long validate-fusion: 130, no traceback."""
    import select

    code = "import sys; from ratetable.cli import main; sys.exit(main())"
    p = subprocess.Popen([sys.executable, "-c", code, "validate-fusion", "--samples", "200000",
                          "--out", str(tmp_path / "v.md")],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    # the progress bar's first output on stderr: the command runs (its imports done, its handler set;
    # a fixed sleep sent the SIGINT during the imports on a loaded machine); at most 120 s
    first = b""
    deadline = time.monotonic() + 120.0
    while b"validate-fusion" not in first and time.monotonic() < deadline:
        ready, _, _ = select.select([p.stderr], [], [], 1.0)
        if ready:
            chunk = os.read(p.stderr.fileno(), 4096)
            if not chunk:
                break
            first += chunk
    assert b"validate-fusion" in first and p.poll() is None, (first, p.poll())
    time.sleep(1.0)  # into the first conditions; the whole run takes minutes
    os.killpg(p.pid, signal.SIGINT)
    out, rest = p.communicate(timeout=60)
    err = (first + rest).decode()
    assert p.returncode == 130, err
    assert "ratetable validate-fusion: interrupted" in err
    assert "Traceback" not in err and not (tmp_path / "v.md").exists()
