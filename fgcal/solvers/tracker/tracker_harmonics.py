"""Higher joint harmonics for the tracker CV (issue 18, docs/tracker.md "Load-dependent terms and higher joint
harmonics"): which (joint, harmonic number) pairs of a periodic joint error the calibration rows support.

Public API::

    from fgcal.solvers.tracker.tracker_harmonics import forward_harmonics
    sel = forward_harmonics(fit, robot, Q, M, pose_id, kind, sigma_xyz, sigma_rot)   # fit: a TrackerFit (prior 1)
    sel.model            # e.g. "dh+compliance[2,3]+periodic[1k17,3k17]" (the fit's model when nothing is kept)
    sel.steps            # per step: joint (1-based), k, decrease, nested fold means, paired difference / SE, kept

Procedure, on the rows given (the calibration rows only): at the current model's fit (prior scale 1), every joint j
and harmonic k = ``kmin`` … ``kmax`` is scored by the cost decrease of one Gauss–Newton step with ``sin / cos(k q_j)``
added (Schur complement of the linearised system; the pair's prior is the periodic term's 0.2 mrad); the best pair is
a step. The step is kept when the grouped k-fold CV of *the scan itself* (each fold re-scans on its own calibration
rows and scores the pair it finds, one Gauss–Newton step without its validation rows) beats the current model by more
than one paired standard error; then the model is re-fitted and the next step follows, at most ``max_pairs``. The
nesting matters: scored with the pair chosen on all rows the CV keeps noise harmonics on exact-model renders.
``kmin`` = 3 because harmonics 1 and 2 are ``+periodic x2``'s (docs/error-models.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fgcal.errors import InputError
from fgcal.factors.tracker import model_tracker_residual, whitening
from fgcal.kinematics.error_model import PRIOR_SIGMAS, ErrorModel
from fgcal.kinematics.lie import exp_se3
from fgcal.kinematics.robot import Robot
from fgcal.kinematics.setup import MeasurementType
from fgcal.solvers.core.model_selection import Split, TrackerFit, fit_tracker, grouped_kfold, linearise
from fgcal.solvers.tracker.tracker import HeldOutRows

#: the scan's harmonic numbers (cycles per joint revolution) and the most pairs one solve adds
KMIN, KMAX, MAX_PAIRS = 3, 400, 8
REFIT_TOLERANCE = 1e-6


@dataclass
class HarmonicSelection:
    """The model :func:`forward_harmonics` arrived at and its steps (see the module doc)."""

    model: str
    pairs: tuple[tuple[int, int], ...] = ()
    steps: list[dict] = field(default_factory=list)
    fit: TrackerFit | None = None


def with_pairs(model: ErrorModel, pairs: tuple[tuple[int, int], ...]) -> ErrorModel:
    """``model`` with the periodic joint-harmonic ``pairs`` (0-based joint, harmonic number) as its periodic term."""
    return ErrorModel(model.kind, model.n_joints, model.compliance, model.gains, model.estimate_home, model.payload,
                      model.gravity, pairs=tuple(pairs))


class _System:
    """The cost of a fit linearised (A = [δ | base | probe], e), the joint columns ∂e/∂q_eff and the prior (the fit's
    own :class:`~fgcal.solvers.core.model_selection.Linearisation` when it is this cost's)."""

    def __init__(self, fit: TrackerFit, robot: Robot, Q, M, kind, w, loss, loss_k,  # noqa: ANN001
                 own: bool = False) -> None:
        m = fit.model
        lin = fit.linearisation     # fit_tracker's, at the fit: reused when it is this cost's (same residuals)
        ok = lin is not None and lin.Jq is not None and lin.d == len(w) and len(lin.e) == len(Q) * len(w)
        if ok and not own:          # ``own``: fitted here by fit_tracker with these rows, whitening and loss
            e, _ = model_tracker_residual(m, robot, fit.delta, Q, fit.T_tracker_base, fit.T_tool_probe, M, kind, w,
                                          loss, loss_k)
            ok = np.array_equal(e, lin.e)
        if not ok:
            lin = linearise(m, robot, fit.delta, fit.T_tracker_base, fit.T_tool_probe, Q, M, kind, w, loss, loss_k)
        self.e, self.A, self.Jq, self.d = lin.e, lin.A, lin.Jq, lin.d
        self.p = m.n_params
        self.pw = 1.0 / m.prior_sigmas(robot, 1.0)
        self.delta = fit.delta
        self._normal: dict = {}
        self._rows_j: dict = {}

    def normal(self, rows: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """(H, g) of the rows (None: all), the prior included; formed once per rows (callers must not change them)."""
        key = None if rows is None else np.asarray(rows).tobytes()
        if key not in self._normal:
            self._normal[key] = self._form(rows)
        return self._normal[key]

    def _form(self, rows: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        A, e = (self.A, self.e) if rows is None else (self.A[np.repeat(rows, self.d)], self.e[np.repeat(rows, self.d)])
        H, g = A.T @ A, A.T @ e
        H[: self.p, : self.p] += np.diag(self.pw**2)
        g[: self.p] += self.pw**2 * self.delta
        return H, g

    def pair_terms(self, Q: np.ndarray, rows: np.ndarray, j: int, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Aᵀt (p', 2), tᵀt (2, 2), tᵀe (2,)) of the pair's two columns t = sin / cos(k q_j) ∂e/∂q_eff,j on ``rows``
        (bool), from the joint's per-row products (formed once per joint)."""
        if j not in self._rows_j:
            col, m = self.Jq[:, :, j], len(self.Jq)
            self._rows_j[j] = (np.einsum("md,mdp->mp", col, self.A.reshape(m, self.d, -1)),
                               np.einsum("md,md->m", col, col), np.einsum("md,md->m", col, self.e.reshape(m, self.d)))
        colA, cc, ce = self._rows_j[j]
        B = np.stack([np.sin(k * Q[rows, j]), np.cos(k * Q[rows, j])], axis=1)
        return colA[rows].T @ B, (B * cc[rows, None]).T @ B, B.T @ ce[rows]

    def scan_folds(self, basis: _FoldBasis, taken: set[tuple[int, int]]) -> list[tuple[float, int, int] | None]:
        """The scan of the pairs sin / cos(k q_j) on all rows and on each of ``basis.splits``' calibration rows at
        once: the best pair not ``taken`` as (decrease, joint, k) of all rows, then of each split (None: every pair
        taken); the decrease is the cost's by the pair's Gauss–Newton step with the system's other columns
        (tests/test_tracker_harmonics.py checks it against a direct scan of each row set).

        The pair's sums over rows (its cross terms with the system, its own terms) are formed per validation block
        once (the rows in block order, :class:`_FoldBasis`), all rows' as their sum and a split's calibration rows'
        as that less its block; a split's own normal equations are formed directly."""
        perm, cuts, K = basis.perm, basis.cuts, len(basis.ks)
        m, d = len(perm), self.d
        A = self.A.reshape(m, d, -1)[perm]
        e = self.e.reshape(m, d)[perm]
        W = np.ones((1 + len(cuts) - 1, m))                                 # (1 + F, m): all rows, then each split
        for f in range(len(cuts) - 1):
            W[1 + f, cuts[f]: cuts[f + 1]] = 0.0
        inv = []
        for rows in [None] + [sp.calibration for sp in basis.splits]:
            H, g = self.normal(rows)
            Hp = np.linalg.pinv(H, rcond=1e-12)
            inv.append((Hp, Hp @ g))
        pt = 1.0 / PRIOR_SIGMAS["periodic_rad"] ** 2
        dec = np.full((len(inv), len(basis.joints), K), -np.inf)
        for jj, j in enumerate(basis.joints):
            col = self.Jq[perm, :, j]                                         # (m, d) ∂e/∂q_eff,j, block order
            B, P = basis[j]
            colA = np.einsum("md,mdp->mp", col, A)
            Cv = np.stack([colA[a:b].T @ B[a:b] for a, b in zip(cuts[:-1], cuts[1:], strict=True)])  # (F, p', 2K)
            C_all = Cv.sum(axis=0)
            Wc = W * np.einsum("md,md->m", col, col)
            ss, cs, sc = np.split(Wc @ P, 3, axis=1)                          # (1 + F, K) each
            be = (W * np.einsum("md,md->m", col, e)) @ B                      # (1 + F, 2K)
            for i, (Hp, Hg) in enumerate(inv):
                C = C_all if i == 0 else C_all - Cv[i - 1]
                b = be[i] - C.T @ Hg
                Z = Hp @ C
                S11 = ss[i] + pt - np.einsum("pk,pk->k", C[:, :K], Z[:, :K])
                S22 = cs[i] + pt - np.einsum("pk,pk->k", C[:, K:], Z[:, K:])
                S12 = sc[i] - np.einsum("pk,pk->k", C[:, :K], Z[:, K:])
                b1, b2 = b[:K], b[K:]
                dec[i, jj] = (S22 * b1**2 - 2 * S12 * b1 * b2 + S11 * b2**2) / (S11 * S22 - S12**2)
        kpos = {int(k): i for i, k in enumerate(basis.ks)}
        for j, k in taken:
            if j in basis.joints and k in kpos:
                dec[:, basis.joints.index(j), kpos[k]] = -np.inf
        out = []
        for i in range(len(dec)):
            flat = np.where(np.isnan(dec[i]), -np.inf, dec[i]).ravel()
            a = int(np.argmax(flat))
            out.append(None if flat[a] == -np.inf else (float(flat[a]), basis.joints[a // K], int(basis.ks[a % K])))
        return out


#: the most bytes :class:`_FoldBasis` keeps for all joints (else formed per joint and scan)
BASIS_CACHE_BYTES = 400e6


class _FoldBasis:
    """The scan's ``[sin(k q_j) | cos(k q_j)]`` (m, 2K) and ``[sin² | cos² | sin cos]`` (m, 3K) per joint for the
    harmonic numbers ``ks``, their rows ordered by the k-fold ``splits``' validation blocks (``perm``; block f is rows
    ``cuts[f]:cuts[f + 1]``). Kept for every joint when they fit :data:`BASIS_CACHE_BYTES` (first the basis, then the
    products), else formed per request."""

    def __init__(self, Q: np.ndarray, joints, ks: np.ndarray, splits: list[Split]) -> None:  # noqa: ANN001
        V = np.stack([sp.validation for sp in splits])
        if not np.array_equal(V.sum(axis=0), np.ones(V.shape[1])):
            raise InputError("harmonic scan: the splits' validation rows must partition the rows (a k-fold)")
        self.splits, self.joints, self.ks = list(splits), [int(j) for j in joints], np.asarray(ks)
        self.perm = np.concatenate([np.flatnonzero(v) for v in V])
        self.cuts = np.concatenate([[0], np.cumsum(V.sum(axis=1))])
        self._q = np.asarray(Q, float)[self.perm]
        size = len(self.perm) * len(self.ks) * 8 * len(self.joints)     # one (m, K) block for every joint
        self._basis = {j: self._form(j) for j in self.joints} if 2 * size <= BASIS_CACHE_BYTES else {}
        self._products = {j: self._times(self._basis[j]) for j in self.joints} if 5 * size <= BASIS_CACHE_BYTES else {}

    def _form(self, j: int) -> np.ndarray:
        if len(self.ks) > 1 and np.all(np.diff(self.ks) == 1):   # consecutive k: powers of exp(i q), ~k eps accurate
            z = np.exp(1j * self._q[:, j])
            Z = np.empty((len(z), len(self.ks)), complex)
            Z[:, 0] = z ** int(self.ks[0])
            Z[:, 1:] = z[:, None]
            Z = np.cumprod(Z, axis=1)
            return np.concatenate([Z.imag, Z.real], axis=1)
        kq = np.outer(self._q[:, j], self.ks)
        return np.concatenate([np.sin(kq), np.cos(kq)], axis=1)

    def _times(self, B: np.ndarray) -> np.ndarray:
        s, c = B[:, : len(self.ks)], B[:, len(self.ks):]
        return np.concatenate([s * s, c * c, s * c], axis=1)

    def __getitem__(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        B = self._basis[j] if j in self._basis else self._form(j)
        return B, (self._products[j] if j in self._products else self._times(B))


def _pair_step(fit: TrackerFit, robot: Robot, system: _System, Q: np.ndarray, rows: np.ndarray,
               pair: tuple[int, int] | None) -> TrackerFit:
    """One Gauss–Newton step from ``fit`` on ``rows`` (bool) with ``pair`` added to the model (None: none)."""
    H, g = system.normal(rows)
    p = fit.model.n_params
    model = fit.model
    if pair is not None:
        C, T, te = system.pair_terms(Q, rows, *pair)
        pt = 1.0 / PRIOR_SIGMAS["periodic_rad"] ** 2
        H = np.block([[H, C], [C.T, T + pt * np.eye(2)]])
        g = np.concatenate([g, te])
        model = with_pairs(fit.model, tuple(sorted(set(fit.model.pairs) | {pair})))
    s = np.sqrt(np.maximum(np.diag(H), 1e-300))
    dx = -np.linalg.lstsq(H / np.outer(s, s), g / s, rcond=1e-12)[0] / s
    delta = fit.delta + dx[:p]
    if pair is not None:
        pos = {n: i for i, n in enumerate(model.parameter_names(robot))}
        full = model.delta_from(fit.model, robot, delta)
        for f, v in zip(("sin", "cos"), dx[-2:], strict=True):
            full[pos[f"{robot.joint_names[pair[0]]}.periodic_{f}{pair[1]}"]] = v
        delta = full
    return TrackerFit(model, delta, fit.T_tracker_base @ exp_se3(dx[p: p + 6]),
                      fit.T_tool_probe @ exp_se3(dx[p + 6: p + 12]), 0, float("nan"), False)


def _step_score(fit: TrackerFit, robot: Robot, system: _System, Q: np.ndarray, rows: np.ndarray, val: HeldOutRows,
                pair: tuple[int, int] | None) -> float:
    """Mean position error [mm] on the rows ``val`` after one Gauss–Newton step on ``rows`` with ``pair`` added
    (None: none)."""
    f = _pair_step(fit, robot, system, Q, rows, pair)
    return float(val.position_mm(f.model.apply(robot, f.delta, checked=False), f.T_tracker_base, f.T_tool_probe).mean())


def forward_harmonics(fit: TrackerFit, robot: Robot, Q: np.ndarray, M: np.ndarray, pose_id: np.ndarray,
                      kind: MeasurementType, sigma_xyz: float, sigma_rot: float, loss: str = "huber",
                      loss_k: float = 3.0, kmin: int = KMIN, kmax: int = KMAX, max_pairs: int = MAX_PAIRS,
                      folds: int = 5, seed: int = 0) -> HarmonicSelection:
    """Forward selection of joint-harmonic pairs from ``fit`` (a :func:`fit_tracker` fit at prior scale 1 of the
    rows given) by the k-fold-nested paired one-SE rule of the module doc."""
    w = whitening(kind, sigma_xyz, sigma_rot)
    joints = tuple(i for i, jt in enumerate(robot.joints) if jt.type == "revolute")
    splits = grouped_kfold(pose_id, folds, seed)
    held_out = HeldOutRows.of_splits(Q, M, kind, splits)
    out = HarmonicSelection(fit.model.name, tuple(fit.model.pairs), [], fit)
    basis = _FoldBasis(Q, joints, np.arange(kmin, kmax + 1), splits)
    for step in range(int(max_pairs)):
        system = _System(fit, robot, Q, M, kind, w, loss, loss_k, own=step > 0)
        taken = set(fit.model.pairs)
        best, *fold_best = system.scan_folds(basis, taken)
        if best is None:
            break
        cur, new, picks = [], [], []
        for sp, val, fb in zip(splits, held_out, fold_best, strict=True):
            pick = fb[1:] if fb else None
            picks.append([pick[0] + 1, pick[1]] if pick else None)
            cur.append(_step_score(fit, robot, system, Q, sp.calibration, val, None))
            new.append(_step_score(fit, robot, system, Q, sp.calibration, val, pick))
        diff = np.asarray(new) - np.asarray(cur)
        se = float(np.std(diff, ddof=1) / np.sqrt(len(diff)))
        kept = bool(diff.mean() < -se)
        out.steps.append({"joint": best[1] + 1, "k": best[2], "decrease": best[0], "fold_picks": picks,
                          "current_mm": float(np.mean(cur)), "nested_mm": float(np.mean(new)),
                          "paired_diff_mm": float(diff.mean()), "paired_se_mm": se, "kept": kept})
        if not kept:
            break
        # the re-fit starts from the scan's step on all rows with the pair (its LM stops at the same minimum)
        start = _pair_step(fit, robot, system, Q, np.ones(len(Q), bool), best[1:])
        model = start.model
        fit = fit_tracker(model, robot, Q, M, kind, sigma_xyz, sigma_rot, 1.0, loss, loss_k, start=start,
                          relative_tolerance=REFIT_TOLERANCE)
        out.model, out.pairs, out.fit = model.name, tuple(model.pairs), fit
    return out


__all__ = ["KMAX", "KMIN", "MAX_PAIRS", "HarmonicSelection", "forward_harmonics", "with_pairs"]
