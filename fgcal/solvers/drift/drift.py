"""Is a calibration still good? A quick check of a few new poses against it, without re-calibrating.

``check_data(result, data)`` scores a short verification set (5–10 poses: images + joints, or tracker rows) against
a calibration (:mod:`fgcal.solvers.drift.drift_models` predicts the measurements and their covariance under "nothing
changed") and answers STILL GOOD / DRIFTED / NOT ENOUGH DATA, naming *which part* moved:

1. **Test of no change.** With ``r`` the whitened residuals of the check set and ``C = I + U Uᵀ`` their covariance
   when nothing changed (the calibration's noise, the check's encoder noise and the calibration's own parameter
   covariance), ``χ²₀ = rᵀC⁻¹r`` is χ²-distributed with M − n_nuisance degrees of freedom (after refitting the
   nuisance: a tracker's base).
2. **Hypotheses** (:mod:`fgcal.solvers.drift.drift_hypotheses`): the camera / target / probe bumped (6), the intrinsics
   (4), one joint offset (1 each), one link length (1 each), thermal growth (1). Each is a small constrained refit
   of only its parameters from the calibration's values (Gauss–Newton on the same χ²): ``χ²_k``, and the
   likelihood-ratio statistic ``Λ_k = χ²₀ − χ²_k``, χ²(d_k)-distributed under no change (d_k: the parameters the
   data determine beyond the nuisance; a hypothesis the nuisance absorbs completely, e.g. a tracker's first joint
   offset, is not testable).
3. **Decision at a stated false-alarm rate** α (default 1 %): DRIFTED when ``χ²₀`` or any ``Λ_k`` exceeds its
   (1 − α / (K + 1)) quantile (Bonferroni over the K + 1 tests, so an unchanged cell is called DRIFTED with
   probability ≤ α); else STILL GOOD — unless the check set is too small (fewer than ``min_poses`` poses) or too
   weak (it could not detect a camera / probe shift of ``tolerance_mm`` with 90 % power): NOT ENOUGH DATA.
4. **Which part**: among the significant hypotheses, the one with the smallest information criterion
   ``χ²_k + ln(M) · d_k`` (BIC); its size with 1σ (the refit's covariance); it *explains* the drift
   when its residual χ² passes the test of step 1; hypotheses within :data:`TIE` of it are named as not separable.
   A rigid change of the hand-eye that explains the drift is answered by that refit (a new calibration entry).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import optimize, stats

from fgcal.errors import InputError
from fgcal.io.dataset import Kind
from fgcal.kinematics.lie import pose_parameters
from fgcal.records.result import CalibrationResult, plain
from fgcal.solvers.drift.drift_hypotheses import Chain, Hypothesis, describe, hypotheses, size_summary
from fgcal.solvers.drift.drift_models import CheckData

log = logging.getLogger(__name__)

STILL_GOOD, DRIFTED, NOT_ENOUGH_DATA = "STILL GOOD", "DRIFTED", "NOT ENOUGH DATA"
VERDICTS = (STILL_GOOD, DRIFTED, NOT_ENOUGH_DATA)
#: hypotheses whose information criterion is within this of the best are "not separable" from it (a Bayes factor
#: below e^(TIE/2) ≈ 20)
TIE = 6.0
#: relative eigenvalue below which a direction of a hypothesis' information is not determined by the check
RANK_RCOND = 1e-9
#: translation 1σ a hand-eye refit should reach: the advice says how many poses that takes [mm]
HAND_EYE_TARGET_MM = 0.1
#: a check refits the hand-eye only when its worst translation 1σ is below this fraction of ``tolerance_mm``
REFIT_MAX_SIGMA = 0.25


@dataclass(frozen=True)
class CheckOptions:
    """How a drift check decides (units in the names).

    Attributes:
        false_alarm: probability that a check of an unchanged cell says DRIFTED (split over the tests by Bonferroni).
        min_poses: fewer check poses than this: NOT ENOUGH DATA.
        tolerance_mm: the check must detect a camera (or probe) shift of this size in its weakest direction with
            ``power``; if it cannot, a check without drift says NOT ENOUGH DATA instead of STILL GOOD [mm].
        power: detection probability of the minimal detectable changes.
        penalty_per_dof: the information criterion's price of a parameter; None: ln(number of residuals) (BIC).
        iterations: Gauss–Newton steps of each hypothesis' refit.
        refit: answer a drift that a rigid hand-eye change explains by that refit (:attr:`CheckResult.refit`).
    """

    false_alarm: float = 0.01
    min_poses: int = 4
    tolerance_mm: float = 1.0
    power: float = 0.9
    penalty_per_dof: float | None = None
    iterations: int = 3
    refit: bool = True

    def __post_init__(self) -> None:
        if not 0 < self.false_alarm < 0.5:
            raise InputError(f"false_alarm must be in (0, 0.5), got {self.false_alarm!r}")
        if not 0 < self.power < 1:
            raise InputError(f"power must be in (0, 1), got {self.power!r}")
        if int(self.min_poses) < 1 or int(self.iterations) < 1:
            raise InputError("min_poses and iterations must be >= 1")
        if not self.tolerance_mm > 0 or (self.penalty_per_dof is not None and self.penalty_per_dof < 0):
            raise InputError("tolerance_mm must be > 0 and penalty_per_dof None or >= 0")


@dataclass
class HypothesisFit:
    """One hypothesis refitted to the check set.

    Attributes:
        key, family, label: the hypothesis (:class:`~fgcal.solvers.drift.drift_hypotheses.Hypothesis`).
        dof: parameters the check determines (0: not testable, e.g. absorbed by the nuisance).
        estimate, covariance: the change and its covariance (parameter units of the hypothesis).
        chi2: residual χ² after the refit; lr: χ²₀ − χ² (likelihood-ratio statistic); p_value: P(χ²(dof) > lr).
        significant: lr above the per-test critical value; criterion: chi2 + penalty · dof.
        size: readable size with 1σ (:func:`~fgcal.solvers.drift.drift_hypotheses.size_summary`).
        detectable: minimal detectable change with the check's power (``translation_mm``, ``rotation_deg``,
            ``offset_mrad``, ... as in ``size``).
    """

    key: str
    family: str
    label: str
    dof: int
    estimate: np.ndarray
    covariance: np.ndarray
    chi2: float
    lr: float
    p_value: float
    significant: bool
    criterion: float
    size: dict
    detectable: dict
    text: str = ""

    def to_dict(self) -> dict:
        return plain({"key": self.key, "family": self.family, "label": self.label, "dof": self.dof,
                      "estimate": self.estimate, "sigma": np.sqrt(np.clip(np.diag(self.covariance), 0, None)),
                      "chi2": self.chi2, "lr": self.lr, "p_value": self.p_value, "significant": self.significant,
                      "criterion": self.criterion, "size": {k: list(v) for k, v in self.size.items()},
                      "detectable": self.detectable, "text": self.text})


@dataclass
class CheckResult:
    """The answer of a drift check.

    Attributes:
        verdict: STILL GOOD / DRIFTED / NOT ENOUGH DATA; reasons, advice: why, and what to do.
        n_poses, n_residuals: the check set; dof: degrees of freedom of the test of no change.
        measured_rms, predicted_rms: RMS residual per raw unit (``px``; a tracker's ``mm`` / ``mrad``) measured at
            the calibration vs what its noise + covariance predict.
        chi2, p_value: the test of no change; false_alarm: the stated rate; level: per-test level (Bonferroni).
        hypotheses: every hypothesis' fit; best: the key of the one that explains the drift (or None);
            explained: the best hypothesis leaves residuals that pass the test of no change;
            indistinguishable: keys within :data:`TIE` of the best.
        covariance_source: what the predicted scatter includes; notes: what the check left out.
        refit: a hand-eye refit of the calibration answering the drift (not saved in :meth:`to_dict`), or None.
    """

    verdict: str
    reasons: list[str]
    advice: list[str]
    n_poses: int
    n_residuals: int
    dof: int
    measured_rms: dict
    predicted_rms: dict
    chi2: float
    p_value: float
    false_alarm: float
    level: float
    hypotheses: list[HypothesisFit]
    best: str | None
    explained: bool
    indistinguishable: list[str]
    covariance_source: str
    notes: list[str] = field(default_factory=list)
    refit: CalibrationResult | None = None
    check_id: int | None = None       # the history's entry numbers, when the check was recorded
    refit_id: int | None = None

    @property
    def exit_code(self) -> int:
        """0 when STILL GOOD; 2 otherwise (the calibration in force cannot be confirmed)."""
        return 0 if self.verdict == STILL_GOOD else 2

    def fit(self, key: str) -> HypothesisFit:
        for h in self.hypotheses:
            if h.key == key:
                return h
        raise InputError(f"no hypothesis {key!r} in this check (known: {[h.key for h in self.hypotheses]})")

    def headline(self) -> str:
        return self.verdict + (f": {self.reasons[0]}" if self.reasons else "")

    def lines(self, detail: bool = True) -> list[str]:
        """Readable lines: the verdict with its reasons and advice, the measured vs predicted error, and with
        ``detail`` the test's numbers and the best-ranked hypotheses."""
        out = [self.headline(), *[f"  {r}" for r in self.reasons[1:]], *[f"  to do: {a}" for a in self.advice]]
        meas = ", ".join(f"{v:.4g} {u}" for u, v in self.measured_rms.items())
        pred = ", ".join(f"{v:.4g} {u}" for u, v in self.predicted_rms.items())
        out.append(f"  {self.n_poses} poses, {self.n_residuals} residuals: RMS measured {meas} vs predicted {pred} "
                   f"(no change: χ² {self.chi2:.1f} on {self.dof} dof, p = {self.p_value:.3g})")
        if not detail:
            return out
        out.append(f"  false-alarm rate {100 * self.false_alarm:g} % (per test {self.level:.2g}, "
                   f"{sum(h.dof > 0 for h in self.hypotheses) + 1} tests); predicted scatter: {self.covariance_source}")
        ranked = sorted((h for h in self.hypotheses if h.dof), key=lambda h: h.criterion)
        for h in ranked[:4]:
            mark = "*" if h.key == self.best else " "
            out.append(f"  {mark} {h.key}: Λ {h.lr:.1f} on {h.dof} dof (p {h.p_value:.2g}), criterion "
                       f"{h.criterion:.1f} — {h.text}")
        return out

    def to_dict(self) -> dict:
        return plain({"verdict": self.verdict, "reasons": self.reasons, "advice": self.advice,
                      "n_poses": self.n_poses, "n_residuals": self.n_residuals, "dof": self.dof,
                      "measured_rms": self.measured_rms, "predicted_rms": self.predicted_rms, "chi2": self.chi2,
                      "p_value": self.p_value, "false_alarm": self.false_alarm, "level": self.level,
                      "best": self.best, "explained": self.explained, "indistinguishable": self.indistinguishable,
                      "covariance_source": self.covariance_source, "notes": self.notes,
                      "hypotheses": [h.to_dict() for h in self.hypotheses]})


class _Noise:
    """C = I + U Uᵀ and C⁻¹ X by Woodbury (no M x M matrix: a tracker series has thousands of residuals)."""

    def __init__(self, U: np.ndarray) -> None:
        self.U = U
        self.L = np.linalg.cholesky(np.eye(U.shape[1]) + U.T @ U) if U.shape[1] else None

    def solve(self, X: np.ndarray) -> np.ndarray:
        if self.L is None:
            return X
        from scipy.linalg import cho_solve

        return X - self.U @ cho_solve((self.L, True), self.U.T @ X)

    def diagonal(self) -> np.ndarray:
        return 1.0 + np.sum(self.U * self.U, axis=1)


@dataclass
class _Fit:
    phi: np.ndarray          # all fitted parameters: hypothesis then nuisance
    chi2: float
    info: np.ndarray         # AᵀC⁻¹A at the solution
    residual: np.ndarray


def _apply(data: CheckData, blocks: list[Hypothesis], phi: np.ndarray) -> Chain:
    chain, k = data.chain, 0
    for h in blocks:
        chain = h.apply(chain, phi[k: k + h.dim])
        k += h.dim
    return chain


def residual_jacobian(data: CheckData, blocks: list[Hypothesis], phi: np.ndarray) -> np.ndarray:
    """Central differences of the residuals w.r.t. every parameter of ``blocks`` at ``phi``."""
    steps = np.concatenate([h.steps for h in blocks]) if blocks else np.zeros(0)
    cols = []
    for i, h in enumerate(steps):
        d = np.zeros_like(phi)
        d[i] = h
        cols.append((data.residual(_apply(data, blocks, phi + d)) - data.residual(_apply(data, blocks, phi - d)))
                    / (2 * h))
    return np.column_stack(cols) if cols else np.zeros((len(data.sigma), 0))


def _pinv(info: np.ndarray) -> tuple[np.ndarray, int]:
    """Pseudo-inverse of an information matrix on its determined subspace (column-equilibrated) and its rank."""
    if not info.size:
        return info.copy(), 0
    d = np.sqrt(np.clip(np.diag(info), 1e-300, None))
    w, V = np.linalg.eigh(info / d[:, None] / d[None, :])
    keep = w > RANK_RCOND * max(float(w.max()), 1e-300)
    inv = (V[:, keep] / w[keep]) @ V[:, keep].T
    return inv / d[:, None] / d[None, :], int(keep.sum())


def _refit(data: CheckData, noise: _Noise, blocks: list[Hypothesis], iterations: int) -> _Fit:
    """Gauss–Newton on rᵀC⁻¹r over the parameters of ``blocks`` (from zero: the calibration's values)."""
    phi = np.zeros(sum(h.dim for h in blocks))
    info = np.zeros((len(phi), len(phi)))
    for _ in range(iterations if blocks else 0):
        r = data.residual(_apply(data, blocks, phi))
        A = residual_jacobian(data, blocks, phi)
        CA = noise.solve(A)
        info = A.T @ CA
        step = -_pinv(info)[0] @ (CA.T @ r)
        phi = phi + step
        if np.all(np.abs(step) < 1e-3 * np.concatenate([h.steps for h in blocks])):
            break          # the information at the previous point is the one at this point to first order
    r = data.residual(_apply(data, blocks, phi))
    return _Fit(phi, float(r @ noise.solve(r)), info, r)


def _critical_noncentrality(dof: int, level: float, power: float) -> float:
    """λ with P(χ²(dof, λ) > χ²(dof) quantile at 1 − level) = power."""
    crit = stats.chi2.isf(level, dof)
    return float(optimize.brentq(lambda lam: stats.ncx2.sf(crit, dof, lam) - power, 1e-6, 1e6))


def detectable(h: Hypothesis, info_h: np.ndarray, dof: int, level: float, power: float) -> dict:
    """Minimal detectable change of each readable quantity with ``power`` by this hypothesis' test."""
    if dof == 0:
        return {}
    lam = _critical_noncentrality(dof, level, power)

    def worst(F: np.ndarray) -> float:
        w = np.linalg.eigvalsh((F + F.T) / 2)
        return float(np.sqrt(lam / w.min())) if w.min() > 0 else float("inf")

    if h.family == "rigid":
        return {"rotation_deg": float(np.degrees(worst(info_h[:3, :3]))),
                "translation_mm": 1e3 * worst(info_h[3:, 3:])}
    if h.family == "intrinsics":
        return {f"{n[:2]}_px": worst(info_h[k:k + 1, k:k + 1]) for k, n in enumerate(h.names)}
    v = worst(info_h)
    if h.key == "thermal":
        return {"strain_ppm": 1e6 * v, "longest_link_mm": 1e3 * h.scale_m * v}
    return {"offset_mrad": 1e3 * v} if h.family == "offset" else {"length_mm": 1e3 * v}


def _rms(data: CheckData, values: np.ndarray) -> dict:
    return {str(u): float(np.sqrt(np.mean(values[data.unit == u]))) for u in dict.fromkeys(data.unit.tolist())}


def check_data(result: CalibrationResult, data: CheckData, options: CheckOptions | None = None,
               hyps: list[Hypothesis] | None = None) -> CheckResult:
    """Score a check set against its calibration (module docstring): tests, attribution, sizes, advice, refit."""
    opts = options or CheckOptions()
    setup = result.setup
    hyps = hyps if hyps is not None else hypotheses(result.robot, setup, data.chain.intrinsics is not None,
                                                    result.robot_nominal)
    noise = _Noise(data.noise)
    nuis = [data.nuisance] if data.nuisance is not None else []
    h0 = _refit(data, noise, nuis, opts.iterations)
    n_nuis = _pinv(h0.info)[1] if nuis else 0
    dof0 = len(h0.residual) - n_nuis
    penalty = np.log(len(h0.residual)) if opts.penalty_per_dof is None else opts.penalty_per_dof
    fits = [_hypothesis_fit(data, noise, h, nuis, h0, n_nuis, opts.iterations, penalty) for h in hyps]
    testable = [f for f in fits if f.dof > 0]
    level = opts.false_alarm / (len(testable) + 1)
    for f in testable:
        f.significant = f.p_value < level
        f.detectable = detectable(next(h for h in hyps if h.key == f.key), _marginal_info(f), f.dof, level,
                                   opts.power)
    p0 = float(stats.chi2.sf(h0.chi2, dof0)) if dof0 > 0 else 1.0
    drifted = p0 < level or any(f.significant for f in testable)
    significant = [f for f in testable if f.significant]
    best = min(significant, key=lambda f: f.criterion) if significant else None
    explained = bool(best is not None and dof0 - best.dof > 0
                     and stats.chi2.sf(best.chi2, dof0 - best.dof) >= level)
    ties = [f.key for f in testable if best is not None and f.key != best.key and f.criterion - best.criterion < TIE]
    raw = (h0.residual * data.sigma) ** 2
    out = CheckResult(verdict=STILL_GOOD, reasons=[], advice=[], n_poses=data.n_poses, n_residuals=len(h0.residual),
                      dof=dof0, measured_rms=_rms(data, raw),
                      predicted_rms=_rms(data, noise.diagonal() * data.sigma**2),
                      chi2=h0.chi2, p_value=p0, false_alarm=opts.false_alarm, level=level, hypotheses=fits,
                      best=None if best is None else best.key, explained=explained, indistinguishable=ties,
                      covariance_source=data.covariance_source, notes=list(data.notes))
    _decide(out, result, data, opts, drifted, best, next((h for h in hyps if best and h.key == best.key), None))
    return out


def _marginal_info(f: HypothesisFit) -> np.ndarray:
    """Information of the hypothesis' own parameters with the nuisance eliminated: inverse of its covariance."""
    return _pinv(f.covariance)[0]


def _hypothesis_fit(data: CheckData, noise: _Noise, h: Hypothesis, nuis: list[Hypothesis], h0: _Fit, n_nuis: int,
                    iterations: int, penalty: float) -> HypothesisFit:
    fit = _refit(data, noise, [h, *nuis], iterations)
    cov_all, rank = _pinv(fit.info)
    dof = max(rank - n_nuis, 0)
    est, cov = fit.phi[: h.dim], cov_all[: h.dim, : h.dim]
    lr = max(h0.chi2 - fit.chi2, 0.0)
    p = float(stats.chi2.sf(lr, dof)) if dof else 1.0
    size = size_summary(h, est, cov) if dof else {}
    text = describe(h, size, data.chain.intrinsics) if dof else f"{h.label}: not testable with this check set"
    return HypothesisFit(h.key, h.family, h.label, dof, est, cov, fit.chi2, lr, p, False,
                         fit.chi2 + penalty * dof, size, {}, text)


def _primary_rigid(out: CheckResult) -> HypothesisFit | None:
    for key in ("camera", "probe"):
        if any(h.key == key for h in out.hypotheses):
            return out.fit(key)
    return None


def _decide(out: CheckResult, result: CalibrationResult, data: CheckData, opts: CheckOptions, drifted: bool,
            best: HypothesisFit | None, hyp: Hypothesis | None) -> None:
    """Verdict, reasons and advice (and the hand-eye refit) of a scored check, in place."""
    n = out.n_poses
    if n < opts.min_poses:
        out.verdict = NOT_ENOUGH_DATA
        out.reasons.append(f"{n} check pose(s) with measurements; at least {opts.min_poses} are needed")
        out.advice.append(f"record {max(opts.min_poses, 6)}-8 planned check poses: fgcal plan --check ROBOT -n 8")
        return
    if not drifted:
        rigid = _primary_rigid(out)
        mdc = (rigid.detectable or {}).get("translation_mm", 0.0) if rigid else 0.0
        if mdc > opts.tolerance_mm:
            out.verdict = NOT_ENOUGH_DATA
            out.reasons.append(f"no change detected, but this check set could not see a {rigid.key} shift of "
                               f"{mdc:.2f} mm (> {opts.tolerance_mm:g} mm) with {100 * opts.power:.0f} % power")
            out.advice.append("add check poses that move the target across the image and in depth: fgcal plan --check "
                              "ROBOT -n 8")
            return
        out.verdict = STILL_GOOD
        out.reasons.append(f"no change detected at a {100 * opts.false_alarm:g} % false-alarm rate (measured "
                           f"{_fmt(out.measured_rms)} vs predicted {_fmt(out.predicted_rms)})")
        if rigid is not None:
            out.reasons.append(f"the check would have seen a {rigid.key} shift of "
                               f"{rigid.detectable.get('translation_mm', float('nan')):.2f} mm / "
                               f"{rigid.detectable.get('rotation_deg', float('nan')):.3f}° ({100 * opts.power:.0f} % "
                               "power)")
        return
    out.verdict = DRIFTED
    if best is None:
        out.reasons.append(f"the measurements do not fit the calibration (χ² {out.chi2:.1f} on {out.dof} dof, p = "
                           f"{out.p_value:.2g}) and no single tested change explains it")
        out.advice.append("the kinematics changed elsewhere or several parts moved: recalibrate (fgcal plan CELL "
                          "-n 30, then fgcal solve --history ROBOT)")
        return
    out.reasons.append(best.text + ("" if out.explained else " — but it does not explain all of the change"))
    if out.indistinguishable:
        out.reasons.append(f"the data cannot tell it from: {', '.join(out.indistinguishable)}")
    _advice(out, result, data, opts, best, hyp)


def hand_eye_poses(n_poses: int, sigma_mm: float) -> int:
    """Poses a hand-eye refit needs for a translation 1σ of :data:`HAND_EYE_TARGET_MM`, when ``n_poses`` like these
    gave ``sigma_mm`` (σ ∝ 1/√N), within 6..30."""
    if not np.isfinite(sigma_mm) or sigma_mm <= 0:
        return 6
    return int(np.clip(np.ceil(n_poses * (sigma_mm / HAND_EYE_TARGET_MM) ** 2), 6, 30))


def _advice(out: CheckResult, result: CalibrationResult, data: CheckData, opts: CheckOptions, best: HypothesisFit,
            hyp: Hypothesis) -> None:
    if best.family == "rigid":
        n_he = hand_eye_poses(out.n_poses, best.size["translation_mm"][1])
    determined = best.family == "rigid" and float(np.sqrt(np.linalg.eigvalsh(best.covariance[3:, 3:]).max())) \
        < REFIT_MAX_SIGMA * 1e-3 * opts.tolerance_mm
    if best.family == "rigid" and out.explained and opts.refit and determined:
        out.refit = hand_eye_refit(result, data, hyp, best)
        out.advice.append(f"answered by a hand-eye refit from these {out.n_poses} poses (recorded as the calibration "
                          f"in force, translation 1σ {best.size['translation_mm'][1]:.3f} mm); to confirm it, check "
                          f"again with {n_he} new poses (fgcal plan --check ROBOT -n {n_he})")
    elif best.family == "rigid":
        why = "" if determined else " (these poses do not determine all of its translation: no refit)"
        out.advice.append(f"re-run the hand-eye only with {n_he} planned poses (fgcal plan --check ROBOT -n {n_he}), "
                          f"then check again{why}")
    elif best.family == "intrinsics":
        out.advice.append("recalibrate the intrinsics (calibration/ images), then check again; if it still drifts, "
                          "recalibrate (fgcal plan CELL -n 30)")
    elif best.family == "offset":
        out.advice.append("re-zero that joint (the robot's own joint calibration) or recalibrate the kinematics: fgcal "
                          "plan CELL -n 30, then fgcal solve --history ROBOT")
    else:
        out.advice.append("the kinematics changed: recalibrate (fgcal plan CELL -n 30, then fgcal solve --history "
                          "ROBOT); a thermal change goes away when the robot is at its calibration temperature")


def _fmt(d: dict) -> str:
    return ", ".join(f"{v:.3g} {u}" for u, v in d.items())


def hand_eye_refit(result: CalibrationResult, data: CheckData, hyp: Hypothesis, fit: HypothesisFit
                   ) -> CalibrationResult:
    """The calibration with the refitted rigid transform (``X · Exp(φ̂)``): its parameters, 1σ from the check's refit
    (correlations of that pose with the other parameters set to 0), ``metrics["hand_eye_refit"]`` saying so."""
    chain = hyp.apply(data.chain, fit.estimate)
    name = hyp.names[0].split(".")[0]
    T = chain.X_base if hyp.side == "base" else chain.X_tool
    refit = plain({"transform": name, "change": fit.size, "from_check_poses": data.n_poses,
                   "note": "the refitted pose's correlations with the other parameters are set to 0"})
    out = replace(result, transforms={**result.transforms, name: T},
                  metrics={**result.metrics, "hand_eye_refit": refit},
                  parameter_values=np.array(result.parameter_values, float, copy=True),
                  parameter_sigmas=np.array(result.parameter_sigmas, float, copy=True),
                  correlation=None if result.correlation is None else np.array(result.correlation, copy=True),
                  message=f"hand-eye refit of {name} from a drift check ({fit.text})")
    idx = [out.parameter_names.index(f"{name}.{c}") for c in ("rx_rad", "ry_rad", "rz_rad", "x_m", "y_m", "z_m")
           if f"{name}.{c}" in out.parameter_names]
    sig = np.sqrt(np.clip(np.diag(fit.covariance), 0, None))
    if len(idx) == 6:
        out.parameter_values[idx] = pose_parameters(T)
        out.parameter_sigmas[idx] = sig
        if out.correlation is not None:
            out.correlation[idx, :] = 0.0
            out.correlation[:, idx] = 0.0
            s = np.where(sig > 0, sig, 1.0)
            out.correlation[np.ix_(idx, idx)] = fit.covariance / s[:, None] / s[None, :]
    return out


def calibration_noise(result: CalibrationResult) -> dict[str, float]:
    """The noise a calibration ended with (its estimated sigmas, else the ones it used): ``corner_scale``
    (estimated / declared corner sigma), ``joint_sigma_rad`` (None if unknown), ``sigma_xyz`` [m], ``sigma_rot``
    [rad] (tracker results)."""
    ne = result.noise_estimation
    est, declared = ({}, {}) if ne is None else (ne.estimated, ne.declared)
    opts = result.options or {}

    def estimated(group: str, fallback: float | None) -> float | None:
        return float(est[group]) if est.get(group) else fallback

    scale = float(est["corners"]) / float(declared["corners"]) if declared.get("corners") else 1.0
    return {"corner_scale": scale, "joint_sigma_rad": estimated("encoder", opts.get("joint_sigma_rad")),
            "sigma_xyz": estimated("tracker_position", opts.get("sigma_xyz")),
            "sigma_rot": estimated("tracker_rotation", opts.get("sigma_rot"))}


def check_dataset(result: CalibrationResult, ds, options: CheckOptions | None = None, *, workers: int = 1,
                  refine: str = "auto", progress=None) -> CheckResult:  # noqa: ANN001 - Dataset, progress callback
    """A dataset folder as a check set: every configuration (both splits) of a camera dataset with joint readings
    (detections as ``fgcal solve`` makes them) or every row of a tracker dataset, scored by :func:`check_data`."""
    from fgcal.solvers.drift.drift_models import camera_check_data, tracker_check_data

    where = ds.root / "dataset.yaml"
    if result.robot is None or ds.kind is Kind.HAND_EYE:
        raise InputError(f"{where}: a drift check needs joint readings (q1..qn) and a calibrated robot")
    if ds.robot is not None and ds.robot.n_joints != result.robot.n_joints:
        raise InputError(f"{where}: the robot has {ds.robot.n_joints} joints, the calibration's "
                         f"{result.robot.n_joints}")
    noise = calibration_noise(result)
    if ds.kind is Kind.TRACKER:
        if result.kind is not Kind.TRACKER:
            raise InputError(f"{where}: a tracker dataset cannot check a {result.setup_name} calibration")
        white_xyz, white_rot = ds.measurement.whitening_sigmas()
        sx, sr = noise["sigma_xyz"] or white_xyz, noise["sigma_rot"] or white_rot
        data = tracker_check_data(result, ds.samples.joints, ds.samples.measured, ds.measurement.type, sx, sr)
        return check_data(result, data, options)
    if result.setup != ds.setup:
        raise InputError(f"{where}: setup {ds.setup.name!r}, but the calibration is {result.setup_name!r}")
    from fgcal.solvers.core.inputs import prepare

    problem, _ = prepare(ds, workers=workers, progress=progress, refine=refine)
    joint_sigma = noise["joint_sigma_rad"] or problem.joint_sigma_rad
    data = camera_check_data(result, problem, noise["corner_scale"], float(joint_sigma))
    return check_data(result, data, options)


__all__ = ["DRIFTED", "NOT_ENOUGH_DATA", "STILL_GOOD", "VERDICTS", "CheckOptions", "CheckResult", "HypothesisFit",
           "calibration_noise", "check_data", "check_dataset", "detectable", "hand_eye_poses", "hand_eye_refit",
           "residual_jacobian"]
