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
from fgcal.factors.tracker import model_tracker_residual, tracker_residual, whitening
from fgcal.kinematics.error_model import PRIOR_SIGMAS, ErrorModel
from fgcal.kinematics.lie import exp_se3
from fgcal.kinematics.robot import Robot
from fgcal.kinematics.setup import MeasurementType
from fgcal.solvers.core.model_selection import Split, TrackerFit, fit_tracker, grouped_kfold
from fgcal.solvers.tracker.tracker import evaluate

#: the scan's harmonic numbers (cycles per joint revolution) and the most pairs one solve adds
KMIN, KMAX, MAX_PAIRS = 3, 400, 8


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
    """The cost of a fit linearised (A = [δ | base | probe], e), the joint columns ∂e/∂q_eff and the prior."""

    def __init__(self, fit: TrackerFit, robot: Robot, Q, M, kind, w, loss, loss_k) -> None:  # noqa: ANN001
        m = fit.model
        lin = fit.linearisation     # fit_tracker's, at the fit: reused when it is this cost's (same residuals)
        e = None
        if lin is not None and lin.d == len(w) and len(lin.e) == len(Q) * len(w):
            e, _ = model_tracker_residual(m, robot, fit.delta, Q, fit.T_tracker_base, fit.T_tool_probe, M, kind, w,
                                          loss, loss_k)
            e = lin.e if np.array_equal(e, lin.e) else None
        if e is None:
            e, J = model_tracker_residual(m, robot, fit.delta, Q, fit.T_tracker_base, fit.T_tool_probe, M, kind, w,
                                          loss, loss_k, jacobians=True, joint_jacobian=False)
            A = np.concatenate([J["delta"], J["base"], J["probe"]], axis=1)
        else:
            A = lin.A
        _, Jq = tracker_residual(m.twists(robot, fit.delta), m.home(robot, fit.delta),
                                 m.effective_joints(robot, fit.delta, Q), fit.T_tracker_base, fit.T_tool_probe, M,
                                 kind, w, loss, loss_k, jacobians=True)
        self.e, self.Jq, self.d = e, Jq["q"], len(w)
        self.A = A
        self.p = m.n_params
        self.pw = 1.0 / m.prior_sigmas(robot, 1.0)
        self.delta = fit.delta
        self._normal: dict = {}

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

    def scan(self, Q: np.ndarray, joints, kmin: int, kmax: int, rows: np.ndarray | None = None  # noqa: ANN001
             ) -> list[tuple[float, int, int]]:
        """[(decrease, joint, k)] of adding sin / cos(k q_j), best first (on ``rows`` only, if given)."""
        sel = np.ones(len(Q), bool) if rows is None else rows
        H, g = self.normal(rows)
        Hp = np.linalg.pinv(H, rcond=1e-12)
        Hg = Hp @ g
        m, d = int(sel.sum()), self.d
        A = self.A[np.repeat(sel, d)].reshape(m, d, -1)
        e = self.e[np.repeat(sel, d)].reshape(m, d)
        ks = np.arange(kmin, kmax + 1)
        pt = 1.0 / PRIOR_SIGMAS["periodic_rad"] ** 2
        out = []
        for j in joints:
            col = self.Jq[sel][:, :, j]                                      # (m, d) ∂e/∂q_eff,j
            B = np.concatenate([np.sin(np.outer(Q[sel, j], ks)), np.cos(np.outer(Q[sel, j], ks))], axis=1)  # (m, 2K)
            C = np.einsum("md,mdp->mp", col, A).T @ B                        # (p', 2K) Aᵀ Jt
            cc = np.einsum("md,md->m", col, col)
            b = np.einsum("md,md->m", col, e) @ B - C.T @ Hg                 # (2K,)
            Z = Hp @ C
            K = len(ks)
            s, c = B[:, :K], B[:, K:]
            S11 = cc @ (s * s) + pt - np.einsum("pk,pk->k", C[:, :K], Z[:, :K])
            S22 = cc @ (c * c) + pt - np.einsum("pk,pk->k", C[:, K:], Z[:, K:])
            S12 = cc @ (s * c) - np.einsum("pk,pk->k", C[:, :K], Z[:, K:])
            b1, b2 = b[:K], b[K:]
            det = S11 * S22 - S12**2
            dec = (S22 * b1**2 - 2 * S12 * b1 * b2 + S11 * b2**2) / det
            out += [(float(v), int(j), int(k)) for v, k in zip(dec, ks, strict=True)]
        return sorted(out, reverse=True)

    def scan_folds(self, basis: dict[int, np.ndarray], splits: list[Split], taken: set[tuple[int, int]],
                   ks: np.ndarray) -> list[tuple[float, int, int] | None]:
        """:meth:`scan` on all rows and on each split's calibration rows at once: the best pair not ``taken`` as
        (decrease, joint, k) of all rows, then of each split (None: every pair taken).

        The splits' validation rows must partition the rows (a k-fold): the rows' sums (the pair's cross terms
        with the system, its own terms) are formed per validation block once, all rows' as their sum and a
        split's calibration rows' as that less its block; a split's own normal equations are formed directly.
        ``basis``: per joint ``[sin(k q_j) | cos(k q_j)]`` (m, 2K) for the ``ks``."""
        V = np.stack([sp.validation for sp in splits])                       # (F, m)
        if not np.array_equal(V.sum(axis=0), np.ones(V.shape[1])):
            raise InputError("harmonic scan: the splits' validation rows must partition the rows (a k-fold)")
        m, d, K = V.shape[1], self.d, len(ks)
        A = self.A.reshape(m, d, -1)
        e = self.e.reshape(m, d)
        W = np.concatenate([np.ones((1, m)), ~V], axis=0)                   # (1 + F, m): all rows, then each split
        inv = []
        for rows in [None] + [sp.calibration for sp in splits]:
            H, g = self.normal(rows)
            Hp = np.linalg.pinv(H, rcond=1e-12)
            inv.append((Hp, Hp @ g))
        pt = 1.0 / PRIOR_SIGMAS["periodic_rad"] ** 2
        dec = np.full((1 + len(splits), len(basis), K), -np.inf)
        joints = sorted(basis)
        for jj, j in enumerate(joints):
            col = self.Jq[:, :, j]                                            # (m, d) ∂e/∂q_eff,j
            B = basis[j]
            s, c = B[:, :K], B[:, K:]
            colA = np.einsum("md,mdp->mp", col, A)
            Cv = np.stack([colA[v].T @ B[v] for v in V])                      # (F, p', 2K): per validation block
            C_all = Cv.sum(axis=0)
            cc = np.einsum("md,md->m", col, col)
            Wc = W * cc
            ss, cs, sc = Wc @ (s * s), Wc @ (c * c), Wc @ (s * c)             # (1 + F, K)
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
        kpos = {int(k): i for i, k in enumerate(ks)}
        for j, k in taken:
            if j in basis and k in kpos:
                dec[:, joints.index(j), kpos[k]] = -np.inf
        out = []
        for i in range(len(dec)):
            flat = np.where(np.isnan(dec[i]), -np.inf, dec[i]).ravel()
            a = int(np.argmax(flat))
            out.append(None if flat[a] == -np.inf else (float(flat[a]), joints[a // K], int(ks[a % K])))
        return out


def _basis(Q: np.ndarray, joints, ks: np.ndarray) -> dict[int, np.ndarray]:  # noqa: ANN001
    """Per joint ``[sin(k q_j) | cos(k q_j)]`` (m, 2K) for the harmonic numbers ``ks`` (the scan's, once)."""
    return {int(j): np.concatenate([np.sin(np.outer(Q[:, j], ks)), np.cos(np.outer(Q[:, j], ks))], axis=1)
            for j in joints}


def _step_score(fit: TrackerFit, robot: Robot, system: _System, Q, M, kind, rows: np.ndarray, val: np.ndarray,  # noqa: ANN001
                pair: tuple[int, int] | None) -> float:
    """Mean position error [mm] on ``val`` after one Gauss–Newton step on ``rows`` with ``pair`` added (None: none)."""
    H, g = system.normal(rows)
    p = fit.model.n_params
    model = fit.model
    if pair is not None:
        j, k = pair
        col = system.Jq[:, :, j]
        Jt = np.stack([(col * np.sin(k * Q[:, j])[:, None]).ravel(), (col * np.cos(k * Q[:, j])[:, None]).ravel()],
                      axis=1)[np.repeat(rows, system.d)]
        A = system.A[np.repeat(rows, system.d)]
        e = system.e[np.repeat(rows, system.d)]
        C = A.T @ Jt
        pt = 1.0 / PRIOR_SIGMAS["periodic_rad"] ** 2
        H = np.block([[H, C], [C.T, Jt.T @ Jt + pt * np.eye(2)]])
        g = np.concatenate([g, Jt.T @ e])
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
    Xb = fit.T_tracker_base @ exp_se3(dx[p: p + 6])
    Xt = fit.T_tool_probe @ exp_se3(dx[p + 6: p + 12])
    return float(evaluate(model.apply(robot, delta), Xb, Xt, Q[val], M[val], kind)["position_mean_mm"])


def forward_harmonics(fit: TrackerFit, robot: Robot, Q: np.ndarray, M: np.ndarray, pose_id: np.ndarray,
                      kind: MeasurementType, sigma_xyz: float, sigma_rot: float, loss: str = "huber",
                      loss_k: float = 3.0, kmin: int = KMIN, kmax: int = KMAX, max_pairs: int = MAX_PAIRS,
                      folds: int = 5, seed: int = 0) -> HarmonicSelection:
    """Forward selection of joint-harmonic pairs from ``fit`` (a :func:`fit_tracker` fit at prior scale 1 of the
    rows given) by the k-fold-nested paired one-SE rule of the module doc."""
    w = whitening(kind, sigma_xyz, sigma_rot)
    joints = tuple(i for i, jt in enumerate(robot.joints) if jt.type == "revolute")
    splits = grouped_kfold(pose_id, folds, seed)
    out = HarmonicSelection(fit.model.name, tuple(fit.model.pairs), [], fit)
    ks = np.arange(kmin, kmax + 1)
    basis = _basis(Q, joints, ks)
    for _ in range(int(max_pairs)):
        system = _System(fit, robot, Q, M, kind, w, loss, loss_k)
        taken = set(fit.model.pairs)
        best, *fold_best = system.scan_folds(basis, splits, taken, ks)
        if best is None:
            break
        cur, new, picks = [], [], []
        for sp, fb in zip(splits, fold_best, strict=True):
            pick = fb[1:] if fb else None
            picks.append([pick[0] + 1, pick[1]] if pick else None)
            cur.append(_step_score(fit, robot, system, Q, M, kind, sp.calibration, sp.validation, None))
            new.append(_step_score(fit, robot, system, Q, M, kind, sp.calibration, sp.validation, pick))
        diff = np.asarray(new) - np.asarray(cur)
        se = float(np.std(diff, ddof=1) / np.sqrt(len(diff)))
        kept = bool(diff.mean() < -se)
        out.steps.append({"joint": best[1] + 1, "k": best[2], "decrease": best[0], "fold_picks": picks,
                          "current_mm": float(np.mean(cur)), "nested_mm": float(np.mean(new)),
                          "paired_diff_mm": float(diff.mean()), "paired_se_mm": se, "kept": kept})
        if not kept:
            break
        model = with_pairs(fit.model, tuple(sorted(taken | {(best[1], best[2])})))
        start = TrackerFit(model, model.delta_from(fit.model, robot, fit.delta), fit.T_tracker_base,
                           fit.T_tool_probe, 0, float("nan"), False)
        fit = fit_tracker(model, robot, Q, M, kind, sigma_xyz, sigma_rot, 1.0, loss, loss_k, start=start)
        out.model, out.pairs, out.fit = model.name, tuple(model.pairs), fit
    return out


__all__ = ["KMAX", "KMIN", "MAX_PAIRS", "HarmonicSelection", "forward_harmonics", "with_pairs"]
