"""Rank, conditioning and unidentifiable directions of a stacked Jacobian, by SVD.

Columns of a calibration Jacobian carry different units (rad-like twist rotation parts, metre-like
translation parts), so the SVD is taken of the column-equilibrated matrix ``J D`` with
``D = diag(1 / ‖J[:, k]‖)``. A singular value counts as zero when ``s_k < rcond · s_max``
(default ``rcond = 1e-8``, :data:`DEFAULT_RCOND`); its right singular vector (mapped back through D and
normalised) is an unidentifiable parameter direction.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

DEFAULT_RCOND = 1e-8


@dataclass(frozen=True)
class Identifiability:
    """What a stacked Jacobian can determine.

    Attributes:
        n_parameters: number of columns.
        rank: numerical rank (singular values above ``rcond · s_max``).
        singular_values: (n_parameters,) of the column-equilibrated Jacobian, descending.
        condition_number: s_max / s_min over the identifiable part.
        rcond: the relative threshold used.
        unidentifiable: (n_parameters - rank, n_parameters) unit directions the data do not determine.
        parameter_names: names of the columns (optional).
    """

    n_parameters: int
    rank: int
    singular_values: np.ndarray
    condition_number: float
    rcond: float
    unidentifiable: np.ndarray
    parameter_names: list[str] = field(default_factory=list)

    @property
    def full_rank(self) -> bool:
        return self.rank == self.n_parameters

    def describe_directions(self, top: int = 3) -> list[str]:
        """Human-readable unidentifiable directions: the largest components of each, e.g. '0.71 j2.vx - 0.71 j3.vx'."""
        out = []
        names = self.parameter_names or [f"p{k}" for k in range(self.n_parameters)]
        for d in self.unidentifiable:
            idx = np.argsort(-np.abs(d))[:top]
            out.append(" ".join(f"{d[k]:+.2f}·{names[k]}" for k in idx if abs(d[k]) > 1e-3))
        return out

    def to_dict(self) -> dict:
        return {
            "n_parameters": int(self.n_parameters),
            "rank": int(self.rank),
            "full_rank": bool(self.full_rank),
            "condition_number": float(self.condition_number),
            "rcond": float(self.rcond),
            "singular_values": [float(s) for s in self.singular_values],
            "unidentifiable_directions": self.describe_directions(),
        }


@dataclass(frozen=True)
class CovarianceSummary:
    """How a solve's parameter covariance was computed, in ``metrics`` (flat keys, set once by
    :meth:`fgcal.records.result.CalibrationResult.set_covariance_summary`).

    Attributes:
        method: ``marginals`` (GTSAM's) or ``schur-pinv`` (the Schur complement's pseudo-inverse).
        rank: the pseudo-inverse's rank (``covariance_rank``; None: not written, as by the tracker and marginals).
        target_scale, target_scale_sigma, scale_determined: a solve with a ``target_scale`` parameter: its value,
            1σ and whether the data halve its prior at least (None: no such parameter, not written).
    """

    method: str
    rank: int | None = None
    target_scale: float | None = None
    target_scale_sigma: float | None = None
    scale_determined: bool | None = None

    #: the metrics keys, in the order :meth:`to_dict` writes them (the camera graph's order before the record)
    KEYS = ("covariance_rank", "covariance_method", "target_scale", "target_scale_sigma", "scale_determined")

    def to_dict(self) -> dict:
        values = (self.rank, self.method, self.target_scale, self.target_scale_sigma, self.scale_determined)
        return {k: v for k, v in zip(self.KEYS, values, strict=True) if v is not None}

    @staticmethod
    def from_metrics(metrics: dict) -> CovarianceSummary | None:
        """From a result's metrics (None without ``covariance_method``)."""
        if "covariance_method" not in metrics:
            return None
        opt = {k: metrics.get(k) for k in CovarianceSummary.KEYS}
        return CovarianceSummary(str(opt["covariance_method"]),
                                 None if opt["covariance_rank"] is None else int(opt["covariance_rank"]),
                                 None if opt["target_scale"] is None else float(opt["target_scale"]),
                                 None if opt["target_scale_sigma"] is None else float(opt["target_scale_sigma"]),
                                 None if opt["scale_determined"] is None else bool(opt["scale_determined"]))


@dataclass(frozen=True)
class SubspaceSolve:
    """A least-squares step restricted to the identifiable subspace, with its diagnostics."""

    x: np.ndarray
    identifiability: Identifiability


def analyse(J: np.ndarray, rcond: float = DEFAULT_RCOND, parameter_names: list[str] | None = None) -> Identifiability:
    """SVD-based identifiability of the (rows, n) Jacobian ``J`` (see module docstring)."""
    return _svd(J, rcond, parameter_names)[0]


def _svd(J: np.ndarray, rcond: float, names: list[str] | None):
    J = np.asarray(J, dtype=float)
    col = np.linalg.norm(J, axis=0)
    D = np.where(col > 0, 1.0 / np.where(col > 0, col, 1.0), 1.0)
    U, s, Vt = np.linalg.svd(J * D, full_matrices=False)
    s_max = s[0] if s.size else 0.0
    keep = s > rcond * s_max
    rank = int(keep.sum())
    null = Vt[~keep] * D  # back to parameter units
    null = null / np.linalg.norm(null, axis=1, keepdims=True) if len(null) else np.zeros((0, J.shape[1]))
    cond = float(s_max / s[keep][-1]) if rank else float("inf")
    ident = Identifiability(J.shape[1], rank, s, cond, rcond, null, list(names or []))
    return ident, U, s, Vt, D, keep


def block_independence(J: np.ndarray, blocks: list[list[int]], rcond: float = 1e-6) -> np.ndarray:
    """(len(blocks),) how far each block of columns of ``J`` lies outside the span of all the other columns.

    Columns are equilibrated to unit norm; for a block B the other columns' span (numerical rank by ``rcond``, so
    gauge directions among them do not matter) is projected out and the smallest singular value of what is left
    is returned: 1 when the block is orthogonal to the rest (and its own columns to each other), 0 when some
    combination of it is in their span (not identifiable beside them). Its inverse square is the variance
    inflation of the block's weakest combination: 0.1 means that combination's variance is 100 times what the
    block alone would have. A block of a zero column gets 0. Computed on the Gram matrix (p x p, cheap), so the
    rank threshold is ``rcond`` = 1e-6 of the largest singular value (the Gram's rounding hides smaller ones)."""
    J = np.asarray(J, dtype=float)
    col = np.linalg.norm(J, axis=0)
    Jn = J / np.where(col > 0, col, 1.0)
    G = Jn.T @ Jn                      # the Gram matrix: each block's Schur complement in it is what is left of it
    out = np.zeros(len(blocks))
    for b, cols in enumerate(blocks):
        cols = list(cols)
        if not cols or np.any(col[cols] == 0):
            continue
        rest = np.setdiff1d(np.arange(J.shape[1]), cols)
        S = G[np.ix_(cols, cols)]
        if len(rest):
            w, V = np.linalg.eigh(G[np.ix_(rest, rest)])
            keep = w > rcond**2 * w[-1]
            P = G[np.ix_(cols, rest)] @ V[:, keep]
            S = S - (P / w[keep]) @ P.T
        out[b] = np.sqrt(max(float(np.linalg.eigvalsh((S + S.T) / 2)[0]), 0.0))
    return out


def solve_identifiable(J: np.ndarray, y: np.ndarray, rcond: float = DEFAULT_RCOND,
                       parameter_names: list[str] | None = None) -> SubspaceSolve:
    """Minimum-norm least-squares solution of ``J x ≈ y`` on the identifiable subspace.

    Equivalent to eq. (32) ``x = (JᵀJ)⁻¹ Jᵀ y`` when J has full column rank; when it does not, the
    unidentifiable directions get a zero update instead of an arbitrary one (never a silent inverse of a
    singular matrix).
    """
    ident, U, s, Vt, D, keep = _svd(J, rcond, parameter_names)
    z = Vt[keep].T @ ((U[:, keep].T @ np.asarray(y, dtype=float)) / s[keep])
    return SubspaceSolve(D * z, ident)
