"""The profile OCP's assembled derivatives (profiles/ocp_derivatives.py, ShootingProblem._elements).

Reference: CasADi's own automatic derivatives of the same MX NLP (``ca.gradient``, ``ca.jacobian``,
``ca.hessian`` of ``nlp['f']``, ``nlp['g']`` and ``lam_f f + lam_g . g``), an independent construction
(sweeps over the mapped functions, not the per-element blocks).  At random points ``(x, p, lam)`` the
assembled values must equal it to 1e-10 of each matrix's largest entry; the assembled sparsity patterns
must lie within the reference's (the reference may keep structural entries that are zero; those must
be zero).  Then solutions: the public requests solved with the assembled derivatives and with nlpsol's
own (``ocp.DEFAULT_DERIVATIVES = 'casadi'``, the code before) must agree to IPOPT's tolerance; and the
compiled library must carry the assembled functions.
"""

from __future__ import annotations

import ctypes
import os
import shutil

import casadi as ca
import numpy as np
import pytest

from ratetable.profiles import Limits, min_jerk, min_time, ocp
from ratetable.profiles.limits import LIMIT_NAMES
from ratetable.profiles.ocp import ShootingProblem

RTOL = 1e-10

CASES = [  # kind, N, n_sub, limit families, node limits as variable bounds
    ("min_time", 9, 3, ("voltage", "current", "acceleration", "jerk"), True),
    ("min_time", 9, 3, ("voltage", "current", "acceleration", "jerk"), False),
    ("min_time", 7, 1, ("voltage", "current", "rate"), False),
    ("min_time", 6, 4, ("jerk",), True),
    ("min_jerk", 9, 2, ("voltage", "current", "acceleration", "jerk"), True),
    ("min_jerk", 5, 3, LIMIT_NAMES, False),
    ("min_jerk", 5, 2, LIMIT_NAMES, True),
    ("min_jerk", 4, 1, (), False),
]


def _reference(prob: ShootingProblem):
    nlp = prob.nlp
    x, p = nlp["x"], nlp["p"]
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", prob.ng)
    H = ca.triu(ca.hessian(lam_f * nlp["f"] + ca.dot(lam_g, nlp["g"]), x)[0])
    return (ca.Function("ref_fg", [x, p], [nlp["f"], ca.gradient(nlp["f"], x), nlp["g"], ca.jacobian(nlp["g"], x)]),
            ca.Function("ref_h", [x, p, lam_f, lam_g], [H]))


def _point(prob: ShootingProblem, rng):
    nx, n_p = prob.nlp["x"].shape[0], prob.nlp["p"].shape[0]
    x = rng.uniform(-1.5, 1.5, nx)
    p = rng.uniform(-1.0, 1.0, n_p)
    nl = len(LIMIT_NAMES)
    p[7:13 + nl] = rng.uniform(0.3, 3.0, 6 + nl)  # limits and scales positive
    if prob.kind == "min_time":
        x[-1] = rng.uniform(0.5, 2.0)  # the scaled horizon
    else:
        p[-1] = rng.uniform(0.1, 1.0)  # T
    return x, p, rng.uniform(0.1, 2.0), rng.normal(size=prob.ng)


def _assert_same(mine: ca.DM, ref: ca.DM, what: str) -> None:
    a, b = np.asarray(ca.densify(mine)), np.asarray(ca.densify(ref))
    assert a.shape == b.shape, what
    scale = np.max(np.abs(b))
    assert scale > 0 and np.isfinite(a).all(), what
    err = np.max(np.abs(a - b))
    assert err <= RTOL * scale, f"{what}: max |diff| {err:.3g}, max |ref| {scale:.3g}"
    # sparsity: the assembled pattern within the reference's; the reference's extra entries zero
    ms, rs = mine.sparsity(), ref.sparsity()
    assert ms.is_subset(rs), f"{what}: assembled pattern has entries the reference has not"
    only_ref = np.asarray(ca.DM(rs, 1).full(), bool) & ~np.asarray(ca.DM(ms, 1).full(), bool)
    assert np.all(b[only_ref] == 0.0), f"{what}: the reference is nonzero where the assembled pattern has no entry"


@pytest.mark.parametrize("kind,N,n_sub,families,bounds", CASES)
def test_assembled_derivatives_equal_casadis(plant, kind, N, n_sub, families, bounds):
    prob = ShootingProblem(plant, kind, N, n_sub, families, linear_bounds=bounds)
    ref_fg, ref_h = _reference(prob)
    D = prob.derivatives
    rng = np.random.default_rng(N * 10 + n_sub)
    for _ in range(3):
        x, p, lf, lg = _point(prob, rng)
        f0, gf0, g0, J0 = ref_fg(x, p)
        f1, gf1 = D["grad_f"](x, p)
        g1, J1 = D["jac_g"](x, p)
        assert float(f1) == pytest.approx(float(f0), rel=RTOL)
        _assert_same(gf1, gf0, "grad_f")
        _assert_same(g1, g0, "g")
        _assert_same(J1, J0, "jac_g")
        _assert_same(D["hess_lag"](x, p, lf, lg), ref_h(x, p, lf, lg), "hess_lag")
    # the functions nlpsol looks up by name, with its input and output names
    assert [D[k].name() for k in ("grad_f", "jac_g", "hess_lag")] == ["nlp_grad_f", "nlp_jac_g", "nlp_hess_l"]
    assert D["hess_lag"].name_out() == ["triu_hess_gamma_x_x"]
    assert D["hess_lag"].sparsity_out(0).is_triu()


@pytest.mark.parametrize("bounds", [False, True])
def test_elements_cover_every_row_once(plant, bounds):
    prob = ShootingProblem(plant, "min_jerk", 5, 2, LIMIT_NAMES, linear_bounds=bounds)
    rows = np.concatenate([e.rows.ravel() for e in prob._elements(plant)])
    np.testing.assert_array_equal(np.sort(rows), np.arange(prob.ng))
    # the node voltage, current and rate rows are variable bounds instead: 3 (N + 1) rows fewer
    rows_before = ShootingProblem(plant, "min_jerk", 5, 2, LIMIT_NAMES, linear_bounds=False).ng
    assert prob.ng == rows_before - (3 * 6 if bounds else 0)


def _solve_both(monkeypatch, run):
    """``run()`` with this code's problems, and with the formulation before (nlpsol's own derivatives,
    the node limits as rows of ``g``): each in its own problem cache entry."""
    new = run()
    monkeypatch.setattr(ocp, "DEFAULT_DERIVATIVES", "casadi")
    monkeypatch.setattr(ocp, "DEFAULT_LINEAR_BOUNDS", False)
    old = run()
    monkeypatch.undo()
    return new, old


def _assert_same_solution(new, old, rtol_T=1e-8, rtol_state=1e-6):
    a, b = new.ocp[-1], old.ocp[-1]
    assert a.success and b.success
    assert a.T == pytest.approx(b.T, rel=rtol_T)
    scale = np.max(np.abs(b.x), axis=1, keepdims=True)
    assert np.all(np.abs(a.x - b.x) <= rtol_state * scale), np.max(np.abs(a.x - b.x) / scale, axis=1)
    assert np.max(np.abs(a.v - b.v)) <= rtol_state * np.max(np.abs(b.v))


def test_min_time_solution_equals_nlpsols_derivatives(plant, monkeypatch):
    lim = Limits.from_plant(plant, a_max=20.0, j_max=1000.0)
    new, old = _solve_both(monkeypatch, lambda: min_time(plant, 0.0, 2.5, lim, N=40, warm=False))
    assert new.ocp[-1].T > 0.1  # a real motion (a and j bind: ~0.145 s)
    _assert_same_solution(new, old)
    # the current limit binding
    new, old = _solve_both(monkeypatch, lambda: min_time(plant, 0.0, 5.0, N=40, warm=False))
    assert new.ocp[-1].peaks()["current"] > 0.999 * new.limits.i_max
    _assert_same_solution(new, old)


def test_linear_limits_as_bounds_give_the_solution_to_a_looser_tolerance(plant, monkeypatch):
    # the node voltage/current/rate limits as variable bounds (ocp.DEFAULT_LINEAR_BOUNDS, off by default):
    # IPOPT stops farther inside a binding bound than inside a slack's, so T agrees to 1e-6, not 1e-8, and the
    # voltages to 1e-4 of their peak
    lim = Limits.from_plant(plant, a_max=20.0, j_max=1000.0)
    for w1, limits in ((5.0, None), (2.5, lim)):
        monkeypatch.setattr(ocp, "DEFAULT_LINEAR_BOUNDS", True)
        new = min_time(plant, 0.0, w1, limits, N=40, warm=False)
        monkeypatch.setattr(ocp, "DEFAULT_LINEAR_BOUNDS", False)
        old = min_time(plant, 0.0, w1, limits, N=40, warm=False)
        _assert_same_solution(new, old, rtol_T=2e-6, rtol_state=1e-4)  # measured 5e-7, 1.7e-5 (voltages)
        assert new.ocp[-1].T >= old.ocp[-1].T * (1 - 1e-9)  # more inside the bound: not shorter


def test_min_jerk_solution_equals_nlpsols_derivatives(plant, monkeypatch):
    new, old = _solve_both(monkeypatch, lambda: min_jerk(plant, 0.0, 3.0, 0.25, N=40, warm=False))
    _assert_same_solution(new, old)


@pytest.mark.skipif(shutil.which(os.environ.get("CC", "gcc")) is None, reason="no C compiler")
def test_compiled_library_carries_the_assembled_derivatives(plant, tmp_path, monkeypatch):
    monkeypatch.setenv("RATETABLE_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("RATETABLE_OCP_COMPILE", "wait")
    fams = ("voltage", "current", "acceleration", "jerk")
    prob = ShootingProblem(plant, "min_time", 5, 2, fams)
    assert prob.solver.source == "compiled"
    lib = ctypes.CDLL(str(prob.solver.path))
    for name in ("nlp_grad_f", "nlp_jac_g", "nlp_hess_l"):
        assert hasattr(lib, name), name
    solver = prob.solver.current()
    x, p, lf, lg = _point(prob, np.random.default_rng(3))
    for key, args in (("grad_f", (x, p)), ("jac_g", (x, p)), ("hess_lag", (x, p, lf, lg))):
        fn = solver.get_function(prob.derivatives[key].name())
        got, want = fn(*args), prob.derivatives[key](*args)
        got, want = (got if isinstance(got, tuple) else (got,)), (want if isinstance(want, tuple) else (want,))
        for g_, w_ in zip(got, want):
            np.testing.assert_allclose(np.asarray(ca.densify(g_)), np.asarray(ca.densify(w_)), rtol=1e-12,
                                       atol=1e-14 * float(np.max(np.abs(np.asarray(ca.densify(w_))))))
    # another derivative construction is another structure: another library
    other = ShootingProblem(plant, "min_time", 5, 2, fams, derivatives="casadi")
    assert other.solver.path != prob.solver.path and other.solver.source == "compiled"
