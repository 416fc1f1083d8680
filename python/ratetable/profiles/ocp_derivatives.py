"""Exact NLP derivatives assembled from small dense blocks (for :class:`ratetable.profiles.ocp.ShootingProblem`).

The profile NLPs are sums of *elements*: each constraint row belongs to one
element instance (an interval, a node, a second difference, the boundary
conditions), and the objective is a sum of the instances' contributions.  An
element type is one SX function ``E(z, p) -> (r, f)`` of a few decision
variables ``z`` (at most nine: two nodes' scaled states and voltages and the
scaled horizon) and the NLP parameters ``p``; its instances differ only in
which variables ``z`` are (``z_idx``, one column per instance) and which rows
``r`` are (``rows``).  The scalings are inside ``E`` (it takes the *scaled*
variables), so its derivatives already carry the chain rule.

From it, per element type, SX differentiates the dense block Jacobian
``dr/dz``, the gradient ``df/dz`` and the upper triangle of the Hessian of
``lam_f f + lam_r . r`` (``lam_r`` the multipliers of the element's rows),
keeping their structural nonzeros; each is mapped over the instances
(``Function.map``, serial), and their stacked entries are scattered into the
NLP's sparse matrices by a constant index permutation (Jacobian: every entry
has its own place) or a constant sparse 0/1 matrix (gradient, Hessian: the
entries of instances that share a variable are summed).  The three functions
have the names, inputs and outputs that ``nlpsol`` looks up (``nlp_grad_f``:
``(x, p) -> (f, grad_f_x)``; ``nlp_jac_g``: ``(x, p) -> (g, jac_g_x)``;
``nlp_hess_l``: ``(x, p, lam_f, lam_g) -> triu_hess_gamma_x_x``, the upper
triangle), so a library compiled from them is found by
``nlpsol(..., "lib.so")`` (:mod:`ratetable.profiles.ocp_cache`).

Why: ``nlpsol``'s own derivatives of the MX graph over mapped functions are
forward and reverse sweeps over all intervals, one per colour of the
Jacobian's and the Hessian's graph colouring (the horizon's column couples
every row), each a full pass; the blocks here are one pass each.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

__all__ = ["Element", "derivative_functions", "DERIVATIVE_NAMES"]

#: ``nlpsol`` option -> the name of its function (what ``nlpsol(..., "lib.so")`` looks up).
DERIVATIVE_NAMES = {"grad_f": "nlp_grad_f", "jac_g": "nlp_jac_g", "hess_lag": "nlp_hess_l"}


@dataclass
class Element:
    """One element type of the NLP.

    Attributes
    ----------
    name : str
    fn : casadi.Function
        SX ``(z (n, 1), p (np, 1)) -> (r (m, 1), f (1, 1))``.
    z_idx : (n, K) int array
        Decision-variable indices of instance ``k`` in column ``k``, strictly
        increasing down each column (so the local upper triangle is the NLP's).
    rows : (m, K) int array
        Constraint rows of instance ``k`` (every row of ``g`` belongs to exactly
        one instance of one element).
    """

    name: str
    fn: ca.Function
    z_idx: np.ndarray
    rows: np.ndarray

    def __post_init__(self):
        self.z_idx = np.asarray(self.z_idx, dtype=np.int64).reshape(self.fn.size1_in(0), -1)
        self.rows = np.asarray(self.rows, dtype=np.int64).reshape(self.fn.size1_out(0), self.z_idx.shape[1])
        if self.z_idx.shape[0] > 1 and not np.all(np.diff(self.z_idx, axis=0) > 0):
            raise ValueError(f"element {self.name!r}: variable indices must increase down each column")

    @property
    def K(self) -> int:
        return self.z_idx.shape[1]


def _gather(v: ca.MX, idx: np.ndarray) -> ca.MX:
    """``v[idx]`` as an ``idx.shape`` matrix (column ``k`` = instance ``k``)."""
    n, K = idx.shape
    return ca.reshape(v[idx.ravel(order="F").tolist()], n, K)


def _scatter(entries: ca.MX, row: np.ndarray, col: np.ndarray, nrow: int, ncol: int) -> ca.MX:
    """The ``nrow x ncol`` sparse matrix with ``entries[i]`` added at ``(row[i], col[i])``."""
    key = col.astype(np.int64) * nrow + row
    uniq, inv = np.unique(key, return_inverse=True)
    r, c = (uniq % nrow).astype(np.int64), (uniq // nrow).astype(np.int64)
    sp = ca.Sparsity.triplet(nrow, ncol, r.tolist(), c.tolist())  # column-major: the order of uniq
    if uniq.size == key.size:  # every entry its own place: a permutation of the entries
        order = np.empty(key.size, dtype=np.int64)
        order[inv] = np.arange(key.size)
        nz = entries[order.tolist()]
    else:  # entries sharing a place are summed by a constant 0/1 matrix
        S = ca.DM(ca.Sparsity.triplet(uniq.size, key.size, inv.tolist(), list(range(key.size))), 1.0)
        nz = ca.mtimes(S, entries)
    return ca.MX(sp, ca.densify(nz))


def _nonzeros(M: ca.SX) -> tuple[ca.SX, np.ndarray, np.ndarray]:
    """(structural nonzeros as a column, their rows, their columns)."""
    r, c = M.sparsity().get_triplet()
    return M.nz[:] if M.nnz() else ca.SX(0, 1), np.asarray(r, np.int64), np.asarray(c, np.int64)


def derivative_functions(elements: list[Element], nx: int, ng: int, n_p: int) -> dict[str, ca.Function]:
    """``{'grad_f', 'jac_g', 'hess_lag'}`` (nlpsol options) of the NLP that ``elements`` make up.

    ``nx`` decision variables, ``ng`` constraints, ``n_p`` parameters.  The functions' ``g`` and ``f``
    outputs are the elements' (equal to the NLP's to rounding: the same operations).
    """
    x, p = ca.MX.sym("x", nx), ca.MX.sym("p", n_p)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", ng)
    f_parts, g_parts, g_rows = [], [], []
    grad_parts, grad_idx = [], []
    jac_parts, jac_r, jac_c = [], [], []
    hess_parts, hess_r, hess_c = [], [], []
    for e in elements:
        n, m = e.fn.size1_in(0), e.fn.size1_out(0)
        z, ps, sig, lam = ca.SX.sym("z", n), ca.SX.sym("p", n_p), ca.SX.sym("lam_f"), ca.SX.sym("lam", m)
        r, f = e.fn(z, ps)
        Z = _gather(x, e.z_idx)
        K = e.K
        opts = {"cse": True}
        # values and Jacobian of the rows
        jnz, jr, jc = _nonzeros(ca.jacobian(r, z))
        gnz, _, gc = _nonzeros(ca.jacobian(f, z))
        fj = ca.Function(f"{e.name}_jac", [z, ps], [r, jnz], opts).map(K, "serial")
        R, JNZ = fj(Z, p)
        g_parts.append(ca.vec(R))
        g_rows.append(e.rows.ravel(order="F"))
        if jnz.numel():
            jac_parts.append(ca.vec(JNZ))
            jac_r.append(e.rows[jr].ravel(order="F"))
            jac_c.append(e.z_idx[jc].ravel(order="F"))
        # objective and its gradient
        fg = ca.Function(f"{e.name}_grad", [z, ps], [f, gnz], opts).map(K, "serial")
        Fv, GNZ = fg(Z, p)
        f_parts.append(ca.sum2(Fv))
        if gnz.numel():
            grad_parts.append(ca.vec(GNZ))
            grad_idx.append(e.z_idx[gc].ravel(order="F"))
        # upper triangle of the Hessian of lam_f f + lam . r
        H = ca.triu(ca.hessian(sig * f + ca.dot(lam, r), z)[0])
        hnz, hr, hc = _nonzeros(H)
        if hnz.numel():
            fh = ca.Function(f"{e.name}_hess", [z, ps, sig, lam], [hnz], opts).map(K, "serial")
            hess_parts.append(ca.vec(fh(Z, p, lam_f, _gather(lam_g, e.rows))))
            hess_r.append(e.z_idx[hr].ravel(order="F"))
            hess_c.append(e.z_idx[hc].ravel(order="F"))
    rows = np.concatenate(g_rows)
    if not np.array_equal(np.sort(rows), np.arange(ng)):
        raise ValueError(f"the elements' rows are not a permutation of the {ng} constraints")
    order = np.empty(ng, dtype=np.int64)
    order[rows] = np.arange(ng)
    g = ca.vertcat(*g_parts)[order.tolist()]
    f = ca.sum1(ca.vertcat(*f_parts))
    cat = np.concatenate
    gi = cat(grad_idx)
    grad = ca.densify(_scatter(ca.vertcat(*grad_parts), gi, np.zeros(gi.size, np.int64), nx, 1))
    jac = _scatter(ca.vertcat(*jac_parts), cat(jac_r), cat(jac_c), ng, nx)
    hess = _scatter(ca.vertcat(*hess_parts), cat(hess_r), cat(hess_c), nx, nx)
    return {
        "grad_f": ca.Function(DERIVATIVE_NAMES["grad_f"], [x, p], [f, grad], ["x", "p"], ["f", "grad_f_x"]),
        "jac_g": ca.Function(DERIVATIVE_NAMES["jac_g"], [x, p], [g, jac], ["x", "p"], ["g", "jac_g_x"]),
        "hess_lag": ca.Function(DERIVATIVE_NAMES["hess_lag"], [x, p, lam_f, lam_g], [hess],
                                ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]),
    }
