"""The diagonal of the hat matrix H = A (AᵀA)⁺ Aᵀ of a whitened sparse Jacobian, without forming AᵀA densely.

The variance-component estimate (:mod:`fgcal.solvers.core.noise`) needs each measurement group's redundancy
r_g = n_g − Σ_{i∈g} h_ii, i.e. only the diagonal of H. A camera graph's columns are mostly the per-configuration
joint variables (2,400 of 2,517 on a 500-image set), and a row of the Jacobian touches at most one of them, so
they are eliminated first, block by block:

    A = [A_l  A_g],   P_l = A_l (A_lᵀA_l)⁺ A_lᵀ   (block-diagonal AᵀA_l: one small block per local variable),
    Ã_g = (I − P_l) A_g,   S = Ã_gᵀ Ã_g   (the Schur complement of the local blocks, G x G),
    H = P_l + Ã_g S⁺ Ã_gᵀ,   so   h_ii = a_il N_ll⁺ a_ilᵀ + ã_ig S⁺ ã_igᵀ.

The two projectors are onto orthogonal subspaces whose sum is the column space of A, so this is the same H as
the dense formula in exact arithmetic (also for rank-deficient A: each pseudo-inverse drops eigenvalues below
``rcond`` x its largest). Memory: the sparse A, the G x G Schur complement and a block of Ã_g rows at a time —
linear in the number of configurations (G, the kinematic / hand-eye / marker / intrinsics columns, does not
grow with them).

"Local" variables are chosen from the sparsity, not by name: in order of how few rows touch them, every variable
that shares no row with a variable already chosen (per-configuration joint values and tool poses; markers, when
nothing per configuration is estimated).
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np
import scipy.sparse as sp

#: eigenvalues below this fraction of the largest one (of N_ll's block, of S) count as zero (as the dense formula)
RCOND = 1e-12
#: rows of Ã_g formed at a time
ROW_CHUNK = 8192


@dataclass(frozen=True)
class WhitenedSystem:
    """A linearised graph as a sparse whitened Jacobian ``A`` (rows in factor order), its right-hand side ``b`` and
    the column range ``[start, stop)`` of every variable (by key)."""

    A: sp.csr_matrix
    b: np.ndarray
    columns: dict[int, tuple[int, int]]


def whitened_system(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> WhitenedSystem:
    """``graph`` linearised at ``values``: the sparse whitened Jacobian, b and the columns of each variable."""
    lin = graph.linearize(values)
    ijs = lin.sparseJacobian_()                 # 3 x nnz: 1-based row, column, value; column n + 1 holds b
    keys = sorted(lin.keys())                   # sparseJacobian_ orders columns by key
    zero = values.zeroVectors()
    dims = [zero.at(k).size for k in keys]
    stops = np.cumsum(dims)
    n = int(stops[-1]) if len(stops) else 0
    m = sum(lin.at(k).rows() for k in range(lin.size()) if lin.at(k) is not None)
    rows, cols = ijs[0].astype(np.int64) - 1, ijs[1].astype(np.int64) - 1
    in_a = cols < n
    A = sp.csr_matrix((ijs[2][in_a], (rows[in_a], cols[in_a])), shape=(m, n))
    b = np.zeros(m)
    np.add.at(b, rows[~in_a], ijs[2][~in_a])
    columns = {k: (int(s - d), int(s)) for k, d, s in zip(keys, dims, stops, strict=True)}
    return WhitenedSystem(A, b, columns)


def local_variables(A: sp.csr_matrix, columns: dict[int, tuple[int, int]]) -> list[int]:
    """Keys to eliminate first: greedily, in order of how few rows touch them, each one that shares no row with a
    key already chosen (so AᵀA restricted to them is block-diagonal)."""
    csc = A.tocsc()
    touched = {}
    for key, (a, b) in columns.items():
        touched[key] = np.unique(csc.indices[csc.indptr[a]: csc.indptr[b]])
    owner = np.zeros(A.shape[0], bool)
    out = []
    for key in sorted(touched, key=lambda k: (len(touched[k]), k)):
        r = touched[key]
        if len(r) and not owner[r].any():
            owner[r] = True
            out.append(key)
    return out


def _pinv_blocks(N: np.ndarray, rcond: float = RCOND) -> np.ndarray:
    """Pseudo-inverses of a stack of symmetric positive semi-definite blocks (k, d, d)."""
    w, V = np.linalg.eigh(N)
    keep = w > w.max(axis=1, keepdims=True) * rcond
    inv_w = np.where(keep, 1.0 / np.where(keep, w, 1.0), 0.0)
    return np.einsum("kij,kj,klj->kil", V, inv_w, V)


def _local_projector(A_l: sp.csr_matrix, dims: list[int], rcond: float) -> sp.csr_matrix:
    """(A_lᵀA_l)⁺ as a sparse block-diagonal matrix (one block per local variable, ``dims`` its sizes)."""
    N = (A_l.T @ A_l).tocsr()
    starts = np.concatenate([[0], np.cumsum(dims)[:-1]]).astype(np.int64)
    rows, cols, vals = [], [], []
    for d in sorted(set(dims)):
        s = starts[np.asarray(dims) == d]
        idx = s[:, None] + np.arange(d)                                         # (k, d) columns of each block
        W = _pinv_blocks(_gather_blocks(N, idx), rcond)
        rows.append(np.repeat(idx, d, axis=1).ravel())
        cols.append(np.tile(idx, (1, d)).ravel())
        vals.append(W.ravel())
    L = int(sum(dims))
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(L, L))


def _gather_blocks(N: sp.csr_matrix, idx: np.ndarray) -> np.ndarray:
    """The diagonal blocks ``N[idx[k], idx[k]]`` (k, d, d) of a block-diagonal sparse matrix, vectorised."""
    k, d = idx.shape
    block_of = np.full(N.shape[0], -1, np.int64)
    pos_of = np.zeros(N.shape[0], np.int64)
    block_of[idx.ravel()] = np.repeat(np.arange(k), d)
    pos_of[idx.ravel()] = np.tile(np.arange(d), k)
    coo = N.tocoo()
    mine = (block_of[coo.row] >= 0) & (block_of[coo.row] == block_of[coo.col])
    out = np.zeros((k, d, d))
    np.add.at(out, (block_of[coo.row[mine]], pos_of[coo.row[mine]], pos_of[coo.col[mine]]), coo.data[mine])
    return out


def hat_diagonal(system: WhitenedSystem, rcond: float = RCOND) -> np.ndarray:
    """h_ii of every row of ``system.A``: the local variables eliminated block by block (module docstring)."""
    A, columns = system.A, system.columns
    local = local_variables(A, columns)
    l_cols = np.concatenate([np.arange(*columns[k]) for k in local]) if local else np.zeros(0, np.int64)
    g_mask = np.ones(A.shape[1], bool)
    g_mask[l_cols] = False
    csc = A.tocsc()
    A_l, A_g = csc[:, l_cols].tocsr(), csc[:, np.flatnonzero(g_mask)].tocsr()
    if local:
        W = _local_projector(A_l, [columns[k][1] - columns[k][0] for k in local], rcond)
        AW = A_l @ W
        h = np.asarray(AW.multiply(A_l).sum(axis=1)).ravel()
        M = (AW.T @ A_g).tocsr()                 # W A_lᵀ A_g (L x G): Ã_g = A_g − A_l M
    else:
        h, M = np.zeros(A.shape[0]), None

    def reduced(r0: int, r1: int) -> np.ndarray:
        block = A_g[r0:r1].toarray()
        return block - (A_l[r0:r1] @ M).toarray() if M is not None else block

    G = A_g.shape[1]
    if G == 0:
        return h
    S = np.zeros((G, G))
    for r0 in range(0, A.shape[0], ROW_CHUNK):
        R = reduced(r0, min(r0 + ROW_CHUNK, A.shape[0]))
        S += R.T @ R
    w, V = np.linalg.eigh(S)
    keep = w > w.max() * rcond
    Vs = V[:, keep] / np.sqrt(w[keep])
    for r0 in range(0, A.shape[0], ROW_CHUNK):
        r1 = min(r0 + ROW_CHUNK, A.shape[0])
        h[r0:r1] += np.einsum("ij,ij->i", *(2 * [reduced(r0, r1) @ Vs]))
    return h
