"""The compiled-solver cache (profiles/ocp_cache.py) on a small parametric NLP: the compiled solver agrees
with CasADi's virtual machine, a second instance loads the library instead of compiling, a changed problem
gets another key, an abandoned lock is taken over, and a bad mode is named."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time

import casadi as ca
import numpy as np
import pytest

from ratetable.errors import ConfigError
from ratetable.profiles import ocp_cache

pytestmark = pytest.mark.skipif(shutil.which(os.environ.get("CC", "gcc")) is None, reason="no C compiler")

OPTS = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False, "ipopt.tol": 1e-10}


def _nlp(b: float = 100.0) -> dict:
    # a chained Rosenbrock with a parameter shift and a constraint: minimum away from the start
    x = ca.MX.sym("x", 6)
    p = ca.MX.sym("p", 2)
    f = sum(b * (x[k + 1] - x[k] ** 2) ** 2 + (p[0] - x[k]) ** 2 for k in range(5))
    return {"x": x, "p": p, "f": f, "g": ca.sumsqr(x) - p[1]}


def _solve(solver):
    r = solver(x0=np.full(6, 0.5), p=[1.2, 4.0], lbg=-np.inf, ubg=0.0)
    return np.asarray(r["x"]).ravel(), solver.stats()


@pytest.fixture()
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv(ocp_cache.ENV_DIR, str(tmp_path))
    monkeypatch.setenv(ocp_cache.ENV_MODE, "wait")
    return tmp_path / "ocp"


def test_compiled_equals_vm_and_is_reused(cache):
    first = ocp_cache.CachedSolver(_nlp(), OPTS)
    assert first.source == "compiled" and first.path.parent == cache and first.path.exists()
    assert not first.lock.exists() and [p.name for p in cache.iterdir()] == [first.path.name]
    x_vm, st_vm = _solve(first.vm)
    x_c, st_c = _solve(first.current())
    assert st_vm["success"] and st_c["success"]
    # the constraint is active (|x|^2 = 4 < the unconstrained optimum's 6 * 1.2^2): a nontrivial solution
    assert abs(np.sum(x_vm**2) - 4.0) < 1e-8
    np.testing.assert_allclose(x_c, x_vm, rtol=1e-12, atol=1e-14)
    assert st_c["iter_count"] == st_vm["iter_count"]
    second = ocp_cache.CachedSolver(_nlp(), OPTS)
    assert second.source == "cache" and second.path == first.path
    other = ocp_cache.CachedSolver(_nlp(b=50.0), OPTS)  # a constant of the graph changed: another key
    assert other.path != first.path and other.source == "compiled"


def test_option_variants_run_the_same_library_under_other_options(cache, monkeypatch):
    s = ocp_cache.CachedSolver(_nlp(), OPTS)
    # a variant with one iteration at most: its options are really applied (it stops), the default's are not
    short = s.current({"ipopt.max_iter": 1})
    assert short is not s.current() and short is s.current({"ipopt.max_iter": 1})  # made once, kept
    assert _solve(short)[1]["return_status"] == "Maximum_Iterations_Exceeded"
    x_c, st = _solve(s.current())
    assert st["success"] and st["iter_count"] > 1
    # a variant that changes only the linear algebra reaches the same point as the virtual machine's default
    amd = s.current({"ipopt.mumps_pivot_order": 0})
    np.testing.assert_allclose(_solve(amd)[0], _solve(s.vm)[0], rtol=1e-8, atol=1e-10)
    # without a compiled library the variant is the virtual machine's, with the same options applied
    monkeypatch.setenv(ocp_cache.ENV_MODE, "off")
    vm_only = ocp_cache.CachedSolver(_nlp(), OPTS)
    assert _solve(vm_only.current({"ipopt.max_iter": 1}))[1]["return_status"] == "Maximum_Iterations_Exceeded"


def test_abandoned_lock_is_taken_over(cache):
    probe = ocp_cache.CachedSolver(_nlp(b=7.0), {**OPTS})
    probe.path.unlink()
    # a lock left by a process that no longer exists
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True).stdout.strip()
    probe.lock.write_text(dead + "\n")
    again = ocp_cache.CachedSolver(_nlp(b=7.0), OPTS)
    assert again.source == "compiled" and again.path.exists() and not again.lock.exists()


def test_background_mode_uses_the_vm_until_compiled(cache, monkeypatch):
    monkeypatch.setenv(ocp_cache.ENV_MODE, "background")
    s = ocp_cache.CachedSolver(_nlp(b=3.0), OPTS)
    assert s.source == "vm" and s.lock.exists()
    s._job.wait()
    assert s.current() is s.compiled and s.source == "compiled" and not s.lock.exists()


def test_off_mode_and_bad_mode(cache, monkeypatch):
    monkeypatch.setenv(ocp_cache.ENV_MODE, "off")
    s = ocp_cache.CachedSolver(_nlp(b=5.0), OPTS)
    assert s.current() is s.vm and not cache.exists()
    monkeypatch.setenv(ocp_cache.ENV_MODE, "sometimes")
    with pytest.raises(ConfigError, match="RATETABLE_OCP_COMPILE='sometimes'"):
        ocp_cache.CachedSolver(_nlp(), OPTS)


def test_a_short_process_still_publishes_its_library(cache, monkeypatch, tmp_path):
    # a process that starts the background compile and exits at once (a CLI call): the detached
    # compiler publishes the library, and a later process loads it
    monkeypatch.setenv(ocp_cache.ENV_MODE, "background")
    code = ("import sys; sys.path.insert(0, %r); import test_ocp_cache as t; "
            "from ratetable.profiles import ocp_cache; s = ocp_cache.CachedSolver(t._nlp(b=11.0), t.OPTS); "
            "print(s.source, s.path)") % os.path.dirname(__file__)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=os.environ)
    source, path = out.stdout.split()
    assert source == "vm"
    deadline = time.monotonic() + 120
    while not os.path.exists(path) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert os.path.exists(path)
    while os.path.exists(path[:-3] + ".lock") and time.monotonic() < deadline:
        time.sleep(0.2)
    later = ocp_cache.CachedSolver(_nlp(b=11.0), OPTS)
    assert later.source == "cache" and str(later.path) == path
    np.testing.assert_allclose(_solve(later.current())[0], _solve(later.vm)[0], rtol=1e-12, atol=1e-14)


# --- compiled helper functions (CachedFunction, fast) -------------------------------------------------------
def _sx_function(c: float = 2.0) -> ca.Function:
    x = ca.SX.sym("x", 2)
    p = ca.SX.sym("p", 3)
    y = ca.vertcat(p[0] * ca.sin(x[0]) ** 2 + ca.tanh(x[1] / p[1]), ca.exp(-(x[0] / p[2]) ** 2) * c + x[1] ** 3)
    return ca.Function("helper", [x, p], [y, ca.jacobian(y, x)], ["x", "p"], ["y", "J"])


def test_compiled_function_equals_the_vm_bit_for_bit_and_is_reused(cache):
    fn = _sx_function()
    first = ocp_cache.CachedFunction(fn)
    assert first.source == "compiled" and first.path.exists() and not first.lock.exists()
    rng = np.random.default_rng(4)
    x, p = rng.normal(0, 3, (2, 500)), np.array([1.5, 0.3, 2.0])
    vm = fn.map(500)(x, np.repeat(p[:, None], 500, 1))
    cc = first.current().map(500)(x, np.repeat(p[:, None], 500, 1))
    for a, b in zip(vm, cc):
        assert np.array_equal(np.asarray(a), np.asarray(b))
    assert ocp_cache.CachedFunction(_sx_function()).source == "cache"
    assert ocp_cache.CachedFunction(_sx_function(c=3.0)).path != first.path  # a constant changed: another key
    with pytest.raises(TypeError, match="SX functions only"):
        ocp_cache.CachedFunction(fn.expand().wrap())


def test_fast_is_the_function_itself_when_off(cache, monkeypatch):
    monkeypatch.setenv(ocp_cache.ENV_MODE, "off")
    fn = _sx_function(c=5.0)
    assert ocp_cache.fast(fn) is fn and not cache.exists()
