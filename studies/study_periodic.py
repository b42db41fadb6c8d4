"""The ``+periodic`` error-model term (issue 18): does the tracker's cross-validation pick it where the truth has it,
leave it where it does not, and what does it do on the real UR10 series?

Usage: ``python studies/study_periodic.py [--data DIR] [--out docs/studies/study-periodic.json] [--seeds 10]
[--skip-series] [--skip-tried]``.

Each default solve runs twice: with the default candidates (``before``: :data:`DEFAULT_CANDIDATES`) and with the opt-in
periodic candidates added (``now``: + :data:`PERIODIC_CANDIDATES`). CPU times are ``time.process_time`` of this
process (the machine is shared; wall times vary 2x with the load).

1. Series B, the dataset's 80/20 split by configuration (seed 0, what ``fgcal solve`` does; the CV sees the 80 %
   only): the default, its CV table, held-out mean; then calibrated on all of B, only ``T_tracker_base`` re-fitted on
   D and on a 1500-row subsample of A (as studies/study_tracker_defaults.py). ``tried``: fixed models (no CV, declared
   whitening) to show what the periodic term can and cannot do on B — never used to choose anything.
2. Rendered tracker sets with the simulator's ``joint_periodic`` effect in the truth (tests/tracker_sets.py,
   ``compliant`` truth: line errors + compliance 12 / 15 µrad/Nm, plus harmonics 1 and 2 of 1e-4 / 3e-5 rad on every
   joint, phases from the seed — :data:`fgcal.sim.variants.REALISTIC`): what the CV picks, the amplitudes it
   recovers, the held-out error against the truth; and the periodic model given at ridges none / 1 / 0.01 (its own
   0.2 mrad prior at both): how much that prior shrinks amplitudes of 100 / 30 µrad.
3. Exact-model renders (``perturbed`` truth, no periodic error: the 20-seed table of docs/tracker.md): the CV must not
   pick the term, and the truth error must stay within 1.1x of ``before``.
4. ``--rules`` (helper TRACKB, issue 18; written to ``--rules-out``): rules that could let the periodic term into the
   default, each decided on the calibration part only (the fast CV of :func:`fgcal.experiments.select_model_fast`, the
   default's estimated whitening of B's 80 % held fixed, :data:`RULE_SIGMAS`): the fold schemes of
   :data:`FOLD_SCHEMES` (blocked joint ranges as now, on all six joints, leave-region-out by k-means of the joint
   angles); a plausibility rule on the fitted peak periodic error per joint (:data:`PLAUSIBLE_BOUNDS`, from the
   catalogue and the prior, not from B); forward selection of the periodic joints one at a time by the same paired
   one-SE rule. For each: the model chosen on B's 80 % and its held-out 20 %, the model chosen on all of B and its
   B -> D / B -> A (``T_tracker_base`` re-fitted). Dense fits (the CV's own), not the graph: within 0.001 mm of the
   pipeline's numbers on the default (0.3662 / 0.4787 / 0.4247 mm against 0.366 / 0.478 / 0.425). ``RULE_FIXED``:
   fixed models on the same footing, to show what no rule reaches — never used to choose anything.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fgcal import (  # noqa: E402
    ErrorModel,
    MeasurementType,
    atomic_write_text,
    calibration_rows,
    evaluate_tracker,
    fit_frames,
    import_ipa_series,
    load_dataset,
    load_ipa_series,
    load_robot,
    solve_measurements,
    split_by_pose,
)
from fgcal.experiments import (  # noqa: E402
    DEFAULT_CANDIDATES,
    DEFAULT_PRIOR_SCALES,
    PERIODIC_CANDIDATES,
    REALISTIC,
    JointPeriodic,
    Split,
    blocked_splits,
    candidate_models,
    fit_tracker,
    select_model_fast,
    tracker_whitening,
)
from studies.study_tracker_defaults import _transfer  # noqa: E402 - B -> A / D with T_tracker_base re-fitted
from tests.tracker_sets import tracker_set, truth_error_mm  # noqa: E402
from tools._machine import machine_line  # noqa: E402

BEFORE = DEFAULT_CANDIDATES
WITH_PERIODIC = DEFAULT_CANDIDATES + PERIODIC_CANDIDATES
#: fixed models tried on B (no CV): the CV's periodic candidates at the scales the ridge grid has, the periodic term on
#: every joint but wrist 3 (which the identifiability check drops: the k-fold best) and a third harmonic
TRIED = (("dh+compliance[2,3]+periodic[1,3-5]x1", 1.0), ("dh+compliance[2,3]+periodic[1,3-5]x1", 0.01),
         ("dh+compliance[2,3]+periodic[3,4]x2", 1.0), ("dh+compliance[2,3]+periodic[3]x3", 1.0),
         ("dh+compliance[2,3]+periodic[1-5]x1", 0.01), ("dh+compliance[2,3]+periodic[1-5]x2", 1.0))


def _solve(ds, candidates: tuple[str, ...], **kw) -> tuple[object, float]:  # noqa: ANN001
    t = time.process_time()
    res = solve_measurements(ds, candidates=candidates, **kw)
    return res, time.process_time() - t


def _summary(res, cpu: float) -> dict:  # noqa: ANN001 - CalibrationResult
    val = res.validation
    return {"model": res.options.get("model"), "prior_scale": res.options.get("prior_scale"),
            "sigma_xyz": res.options.get("sigma_xyz"), "sigma_rot": res.options.get("sigma_rot"),
            "verdict": res.verdict.status if res.verdict else None,
            "held_out_mean_mm": None if val is None else val.position_mean_mm,
            "cal_mean_mm": res.calibration_scores.position_mean_mm, "cpu_s": cpu,
            "choices_s": res.timings.get("choices"),
            "periodic_amplitude_urad": res.model_values.periodic_amplitude_urad if res.model_values else None}


def _table(res) -> list[dict]:  # noqa: ANN001
    rows = res.model_selection.rows if res.model_selection is not None else []
    return [{"model": r.model, "prior_scale": r.prior_scale, "free_parameters": r.free_parameters,
             "blocked_mean_mm": r.blocked.mean, "kfold_mean_mm": r.kfold.mean} for r in rows]


def series(data: Path, work: Path, tried: bool, log) -> dict:  # noqa: ANN001
    ds = load_dataset(import_ipa_series(data / "Series_B", work / "B"))
    all_cal = replace(ds, samples=replace(ds.samples, split=np.full(len(ds.samples.split), "calibration")))
    A, D = load_ipa_series(data / "Series_A", max_rows=1500, seed=0), load_ipa_series(data / "Series_D")
    out: dict = {}
    for name, cands in (("before", BEFORE), ("now", WITH_PERIODIC)):
        r, cpu = _solve(ds, cands)
        t, _ = _solve(all_cal, cands)
        out[name] = {**_summary(r, cpu), "cv_table": _table(r), "all_of_B_model": t.options.get("model"),
                     "B_to_D_mean_mm": _transfer(t, D), "B_to_A_mean_mm": _transfer(t, A)}
        o = out[name]
        log(f"  B {name}: {o['model']} {o['prior_scale']} held-out {o['held_out_mean_mm']:.4f} mm "
            f"(cal {o['cal_mean_mm']:.4f}), B -> D {o['B_to_D_mean_mm']:.3f}, B -> A {o['B_to_A_mean_mm']:.3f}, "
            f"CPU {cpu:.1f} s")
    if tried:
        out["tried"] = []
        for model, scale in TRIED:
            kw = {"model": model, "prior_scale": scale, "estimate_noise": False}
            r, cpu = _solve(ds, WITH_PERIODIC, **kw)
            t, _ = _solve(all_cal, WITH_PERIODIC, **kw)
            row = {**_summary(r, cpu), "B_to_D_mean_mm": _transfer(t, D), "B_to_A_mean_mm": _transfer(t, A)}
            out["tried"].append(row)
            log(f"  tried {model} {scale}: held-out {row['held_out_mean_mm']:.4f} (cal {row['cal_mean_mm']:.4f}), "
                f"B -> D {row['B_to_D_mean_mm']:.3f}, B -> A {row['B_to_A_mean_mm']:.3f}")
    return out


def _validation_rows(ds) -> np.ndarray:  # noqa: ANN001
    s = ds.samples
    return ~calibration_rows(s.split, s.pose_id, None, where="samples.csv",
                             draw=lambda seed: split_by_pose(s.pose_id, 0.8, seed)[0])


#: the rendered periodic truth fitted with the periodic model given at these ridges (None: no prior; the periodic
#: coefficients keep their own 0.2 mrad prior at every other scale): how much the prior shrinks amplitudes of its size
BIAS_SCALES = (None, 1.0, 0.01)
BIAS_MODEL = "dh+compliance[2,3]+periodic[1-6]x2"


def _prior_bias(ds, s, seed: int, log) -> dict:  # noqa: ANN001 - Dataset, TrackerSet
    out: dict = {"seed": seed}
    T = s.truth.joint_periodic
    for whitening, kw in (("estimated", {}), ("declared", {"estimate_noise": False})):
        for scale in BIAS_SCALES:
            r, _ = _solve(ds, DEFAULT_CANDIDATES, model=BIAS_MODEL, prior_scale=scale, **kw)
            C = r.robot.joint_periodic
            ratio = np.hypot(C[..., 0], C[..., 1]) / np.hypot(T[:, :2, 0], T[:, :2, 1])   # (joints, harmonics)
            key = f"{whitening} {scale}"
            out[key] = {"coefficient_error_urad": float(1e6 * np.abs(C - T[:, :2]).max()),
                        "amplitude_ratio": ratio.mean(axis=0).tolist(), "sigma_xyz": r.options.get("sigma_xyz")}
            log(f"  seed {seed} {BIAS_MODEL} {whitening} whitening (sigma_xyz {r.options.get('sigma_xyz')}), "
                f"prior scale {scale}: coef. error {out[key]['coefficient_error_urad']:.1f} µrad, amplitude est. / "
                f"truth per harmonic {np.round(ratio.mean(axis=0), 3).tolist()}")
    return out


def rendered(seeds: int, work: Path, log) -> dict:  # noqa: ANN001
    amp = np.tile(REALISTIC["periodic_amplitude_rad"], (6, 1))
    rows, bias = [], []
    for seed in range(seeds):
        phase = np.random.default_rng([seed, 101]).uniform(0, 2 * np.pi, amp.shape)
        sets = (("periodic", tracker_set(work / f"periodic{seed}", seed=seed, truth="compliant",
                                         periodic=JointPeriodic(amp, phase))),
                ("exact", tracker_set(work / f"exact{seed}", seed=seed)))
        for truth, s in sets:
            ds = load_dataset(s.path)
            val = _validation_rows(ds)
            for name, cands in (("before", BEFORE), ("now", WITH_PERIODIC)):
                r, cpu = _solve(ds, cands)
                row = {"seed": seed, "truth": truth, "candidates": name, **_summary(r, cpu),
                       "truth_error_mm": truth_error_mm(r, s, np.flatnonzero(val))}
                if truth == "periodic" and r.robot.joint_periodic is not None:
                    C, T = r.robot.joint_periodic, s.truth.joint_periodic
                    k = C.shape[1]
                    row["coefficient_error_urad"] = float(1e6 * np.abs(C - T[:, :k]).max())
                    row["amplitude_est_urad"] = (1e6 * np.hypot(C[..., 0], C[..., 1])).round(1).tolist()
                rows.append(row)
            if truth == "periodic":
                bias.append(_prior_bias(ds, s, seed, log))
                log(f"  seed {seed} {truth} {name}: {row['verdict']} {row['model']} {row['prior_scale']} truth error "
                    f"{row['truth_error_mm']:.4f} mm, held-out {row['held_out_mean_mm']:.4f} mm, "
                    f"coef. error {row.get('coefficient_error_urad', float('nan')):.1f} µrad ({cpu:.1f} s CPU)")
    summary = {}
    for truth in ("periodic", "exact"):
        now = [x for x in rows if x["truth"] == truth and x["candidates"] == "now"]
        before = [x for x in rows if x["truth"] == truth and x["candidates"] == "before"]
        ratio = [a["truth_error_mm"] / b["truth_error_mm"] for a, b in zip(now, before, strict=True)]
        summary[truth] = {"n": len(now), "periodic_chosen": sum("periodic" in x["model"] for x in now),
                          "calibrated": sum(x["verdict"] == "calibrated" for x in now),
                          "truth_error_now_median_mm": float(np.median([x["truth_error_mm"] for x in now])),
                          "truth_error_before_median_mm": float(np.median([x["truth_error_mm"] for x in before])),
                          "ratio_now_before_max": float(np.max(ratio)),
                          "ratio_now_before_median": float(np.median(ratio)),
                          "cpu_now_median_s": float(np.median([x["cpu_s"] for x in now])),
                          "cpu_before_median_s": float(np.median([x["cpu_s"] for x in before]))}
        log(f"  {truth}: {summary[truth]}")
    keys = [k for k in (bias[0] if bias else {}) if k != "seed"]
    summary["prior_bias"] = {
        k: {"coefficient_error_median_urad": float(np.median([b[k]["coefficient_error_urad"] for b in bias])),
            "coefficient_error_max_urad": float(np.max([b[k]["coefficient_error_urad"] for b in bias])),
            "amplitude_ratio_median": np.median([b[k]["amplitude_ratio"] for b in bias], axis=0).round(3).tolist()}
        for k in keys}
    log(f"  prior bias: {summary['prior_bias']}")
    return {"amplitude_rad": amp.tolist(), "rows": rows, "prior_bias": bias, "summary": summary}


# ---------------------------------------------------------------------------------------------------------
# 4. rules that could let the periodic term into the default (helper TRACKB)

#: the whitening the default estimates on B's 80 % (study-periodic.json, series.before): held fixed for every rule
RULE_SIGMAS = (2.344e-4, 4.867e-4)
#: the whitening of the base re-fit on D / A (as studies/study_tracker_defaults.py)
TRANSFER_SIGMAS = (2.5e-4, 5e-4)
#: bounds on a joint's fitted peak periodic error max_q |Δq_j| <= Σ_k amplitude_jk [rad]: the catalogue's largest
#: amplitude (half the 4.4e-4 rad peak-to-peak positioning accuracy, Harmonic Drive CSF/CSG sizes 11-17, ratio >= 50;
#: docs/error-models.md "Prior"), and the 95 % / 99 % quantiles of an amplitude under the 0.2 mrad prior (Rayleigh:
#: 2.45 / 3.03 σ). Set from the catalogue and the prior before any solve with them; not from B, D or A
PLAUSIBLE_BOUNDS = {"catalogue 0.22 mrad": 0.22e-3, "prior 95 % (2.45 x 0.2 mrad)": 2.45 * 0.2e-3,
                    "prior 99 % (3.03 x 0.2 mrad)": 3.03 * 0.2e-3}
#: fixed models on the same footing as the rules (dense fit at the scale given; no CV): what none of them reaches
RULE_FIXED = (("dh+compliance[2,3]", 0.01), ("dh+compliance[2,3]+periodic[1]x1", 0.01),
              ("dh+compliance[2,3]+periodic[1]x1", 1.0), ("dh+compliance[2,3]+periodic[3]x1", 0.01),
              ("dh+compliance[2,3]+periodic[4]x1", 0.01), ("dh+compliance[2,3]+periodic[5]x1", 0.01),
              ("dh+compliance[2,3]+periodic[3,4]x1", 0.01), ("dh+compliance[2,3]+periodic[1,3]x1", 0.01),
              ("dh+compliance[2,3]+periodic[1-3]x1", 0.01), ("dh+compliance[2,3]+periodic[1,3-5]x1", 0.01),
              ("dh+compliance[2,3]+periodic[1-3]x2", 1.0), ("dh+compliance[2,3]+periodic[3,4]x2", 0.01))


def region_splits(Q: np.ndarray, pose_id: np.ndarray, joints: tuple[int, ...], n: int = 8, seed: int = 0
                  ) -> list[Split]:
    """Leave-region-out folds: the configurations clustered (k-means, 50 rounds) on (cos q_j, sin q_j) of ``joints``
    into ``n`` regions of joint space, each held out in turn (kind ``blocked``, so the rule scores them)."""
    ids, first = np.unique(pose_id, return_index=True)
    X = np.concatenate([np.cos(Q[first][:, joints]), np.sin(Q[first][:, joints])], axis=1)
    C = X[np.random.default_rng(seed).choice(len(X), n, replace=False)]
    for _ in range(50):
        lab = np.argmin(((X[:, None] - C[None]) ** 2).sum(axis=2), axis=1)
        C = np.array([X[lab == c].mean(axis=0) if np.any(lab == c) else C[c] for c in range(n)])
    out = []
    for c in range(n):
        val = np.isin(pose_id, ids[lab == c])
        if 0 < val.sum() < len(val):
            out.append(Split("blocked", f"region {c + 1}/{n}", ~val, val))
    return out


_BLOCKED = blocked_splits    # the CV's own blocked folds (select_model_fast's default fold_splits)
FOLD_SCHEMES = {
    "blocked q1-3, 20 % (today)": lambda Q, pid, _j, _s, names: _BLOCKED(Q, pid, (0, 1, 2), 0.2, names),
    "blocked q1-6, 20 %": lambda Q, pid, _j, _s, names: _BLOCKED(Q, pid, range(6), 0.2, names),
    "8 regions of q1-3": lambda Q, pid, _j, _s, _n: region_splits(Q, pid, (0, 1, 2)),
    "8 regions of q1-6": lambda Q, pid, _j, _s, _n: region_splits(Q, pid, tuple(range(6))),
}


class _Rows:
    """B's rows (all, the 80 % calibration part, the 20 % held out), D, A, the robot: what every rule needs."""

    def __init__(self, data: Path) -> None:
        self.robot = load_robot(ROOT / "configs" / "robots" / "ur10.yaml")
        self.B = load_ipa_series(data / "Series_B")
        self.D, self.A = load_ipa_series(data / "Series_D"), load_ipa_series(data / "Series_A", max_rows=1500, seed=0)
        self.cal = split_by_pose(self.B.pose_id, 0.8, 0)[0]

    def part(self, which: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        m = self.cal if which == "80" else np.ones(len(self.cal), bool)
        return self.B.Q[m], self.B.T_tracker_probe[m], self.B.pose_id[m]

    def select(self, which: str, candidates: tuple[str, ...], scheme: str, prior: bool = True):  # noqa: ANN201
        """The fast CV's choice on a part of B with ``scheme``'s blocked folds (the rule decides on those)."""
        return select_model_fast(
            self.robot, *self.part(which), MeasurementType.POSE, *RULE_SIGMAS, candidates,
            DEFAULT_PRIOR_SCALES if prior else (1.0,), T_tool_probe0=self.B.T_tool_probe_init,
            choose_prior=prior, fold_splits=FOLD_SCHEMES[scheme]).selection

    def fit(self, which: str, name: str, scale: float | None):  # noqa: ANN201
        Q, M, _ = self.part(which)
        m = ErrorModel.from_name(name, self.robot)
        return m, fit_tracker(m, self.robot, Q, M, "pose", *RULE_SIGMAS, scale, T_tool_probe0=self.B.T_tool_probe_init)

    def held_out(self, name: str, scale: float | None) -> float:
        _, f = self.fit("80", name, scale)
        v = ~self.cal
        return evaluate_tracker(f.robot, f.T_tracker_base, f.T_tool_probe, self.B.Q[v], self.B.T_tracker_probe[v])[
            "position_mean_mm"]

    def transfers(self, name: str, scale: float | None) -> dict:
        m, f = self.fit("B", name, scale)
        out = {"periodic_amplitude_urad": m.values(self.robot, f.delta).get("periodic_amplitude_urad")}
        for key, S in (("B_to_D_mean_mm", self.D), ("B_to_A_mean_mm", self.A)):
            ff = fit_frames(f.robot, S.Q, S.T_tracker_probe, "pose", *TRANSFER_SIGMAS, None, f.T_tool_probe,
                            estimate_probe=False)
            out[key] = evaluate_tracker(f.robot, ff.T_tracker_base, ff.T_tool_probe, S.Q, S.T_tracker_probe)[
                "position_mean_mm"]
        return out


def plausible_candidate(r: _Rows, which: str, name: str, bound: float, log) -> str | None:  # noqa: ANN001
    """``name``'s periodic joints (the identifiability check first), then, fitted at scale 1 on the part, the joint
    with the largest peak error above ``bound`` dropped and the rest re-fitted until every joint is within it."""
    Q, M, _ = r.part(which)
    ff = fit_frames(r.robot, Q, M, "pose", *RULE_SIGMAS, None, r.B.T_tool_probe_init)
    w = tracker_whitening(MeasurementType.POSE, *RULE_SIGMAS)
    [m] = candidate_models((name,), r.robot, Q, "plausibility", M, MeasurementType.POSE, w,
                                           (ff.T_tracker_base, ff.T_tool_probe))
    while m.periodic:
        f = fit_tracker(m, r.robot, Q, M, "pose", *RULE_SIGMAS, 1.0, T_tool_probe0=r.B.T_tool_probe_init)
        peak = {j: float(sum(a)) for j, a in m.values(r.robot, f.delta)["periodic_amplitude_urad"].items()}
        worst = max(peak, key=peak.get)
        log(f"    {which}: {m.name} peak {({j: round(v) for j, v in peak.items()})} µrad (bound {bound * 1e6:.0f})")
        if peak[worst] <= bound * 1e6:
            return m.name
        keep = tuple(j for j in m.periodic if r.robot.joint_names[j] != worst)
        if not keep:
            return None
        m = ErrorModel(m.kind, m.n_joints, m.compliance, m.gains, m.estimate_home, m.payload, m.gravity, keep,
                       m.harmonics)
    return None


def forward_periodic(r: _Rows, which: str, scheme: str, base: str, pool: tuple[int, ...], log) -> str:  # noqa: ANN001
    """Periodic x1 joints added one at a time (1-based ``pool``) while the paired one-SE rule prefers a larger set."""
    chosen: list[int] = []
    while True:
        def name(js: list[int]) -> str:
            return base if not js else f"{base}+periodic[{','.join(map(str, sorted(js)))}]x1"
        names = [name(chosen)] + [name(chosen + [j]) for j in pool if j not in chosen]
        if len(names) == 1:
            return names[0]
        sel = r.select(which, tuple(names), scheme, prior=False)
        log(f"    {which}: step {chosen}: " + ", ".join(f"{x.model} {x.blocked.mean:.4f}"
                                                      for x in sel.rows) + f" -> {sel.chosen_model}")
        if sel.chosen_model == names[0]:
            return names[0]
        chosen = [j + 1 for j in ErrorModel.from_name(sel.chosen_model, r.robot).periodic]


def rules(data: Path, log) -> dict:  # noqa: ANN001
    r = _Rows(data)
    out: dict = {"sigmas": RULE_SIGMAS, "rules": [], "fixed": []}

    def record(rule: str, scheme: str, c80: tuple[str, ...], cB: tuple[str, ...]) -> None:
        s80, sB = r.select("80", c80, scheme), r.select("B", cB, scheme)
        row = {"rule": rule, "folds": scheme, "candidates_80": list(c80), "candidates_B": list(cB),
               "chosen_80": [s80.chosen_model, s80.chosen_prior_scale],
               "held_out_mean_mm": r.held_out(s80.chosen_model, s80.chosen_prior_scale),
               "chosen_B": [sB.chosen_model, sB.chosen_prior_scale],
               **r.transfers(sB.chosen_model, sB.chosen_prior_scale),
               "cv_80": [{"model": x.model, "prior_scale": x.prior_scale,
                          "blocked_mean_mm": x.blocked.mean, "kfold_mean_mm": x.kfold.mean}
                         for x in s80.rows]}
        out["rules"].append(row)
        log(f"  {rule} / {scheme}: 80 % -> {row['chosen_80']}, held-out {row['held_out_mean_mm']:.4f}; all of B -> "
            f"{row['chosen_B']}: B -> D {row['B_to_D_mean_mm']:.4f}, B -> A {row['B_to_A_mean_mm']:.4f}")

    for scheme in FOLD_SCHEMES:
        for label, cands in (("default candidates", BEFORE), ("+ periodic candidates", WITH_PERIODIC)):
            record(label, scheme, cands, cands)
    scheme = next(iter(FOLD_SCHEMES))
    for label, bound in PLAUSIBLE_BOUNDS.items():
        c = {w: BEFORE + tuple(dict.fromkeys(n for n in (plausible_candidate(r, w, p, bound, log)
                                                           for p in PERIODIC_CANDIDATES) if n)) for w in ("80", "B")}
        record(f"plausibility: peak <= {label}", scheme, c["80"], c["B"])
    for scheme in (next(iter(FOLD_SCHEMES)), "8 regions of q1-3"):
        m = {w: forward_periodic(r, w, scheme, "dh+compliance[2,3]", (1, 3, 4, 5), log) for w in ("80", "B")}
        # the model from the forward selection, its prior scale by the ridge rule (the default's second step)
        record("forward selection of periodic joints", scheme, (m["80"],), (m["B"],))
    for name, scale in RULE_FIXED:
        row = {"model": name, "prior_scale": scale, "held_out_mean_mm": r.held_out(name, scale),
               **r.transfers(name, scale)}
        out["fixed"].append(row)
        log(f"  fixed {name} {scale}: held-out {row['held_out_mean_mm']:.4f}, B -> D {row['B_to_D_mean_mm']:.4f}, "
            f"B -> A {row['B_to_A_mean_mm']:.4f}")
    return out


def residual_diagnostics(data: Path, log) -> dict:  # noqa: ANN001
    """What the default leaves on B, looked at without choosing anything: the residuals of dh+compliance[2,3] (prior
    0.01, fitted on B's 80 %) on the held-out 20 % against (a) the mean residual of the k nearest calibration
    configurations in some joints (how much of it a smooth function of those joints could predict), (b) a single
    joint's harmonic k (1..419) fitted to the residual through that joint's column, other parameters held (where a
    periodic error would show as a peak, e.g. at the gear ratio), (c) a probe-mount deflection linear in gravity in
    the probe frame (9 numbers, Δp = R_probe C g_probe), (d) the temperature range of B."""
    r = _Rows(data)
    _, f = r.fit("80", "dh+compliance[2,3]", 0.01)
    Q, M, cal = r.B.Q, r.B.T_tracker_probe, r.cal

    def res(Qx: np.ndarray) -> np.ndarray:
        P = np.einsum("ij,mjk,kl->mil", f.T_tracker_base, f.robot.fk(Qx), f.T_tool_probe)   # predicted probe poses
        return 1e3 * (P[:, :3, 3] - M[:, :3, 3])

    E = res(Q)

    def mean_err(X: np.ndarray) -> float:
        return float(np.linalg.norm(X[~cal], axis=1).mean())

    out: dict = {"held_out_mean_mm": mean_err(E), "knn": {}, "harmonic_scan": {}}
    for label, joints in (("q1-q6", range(6)), ("q1-q3", (0, 1, 2)), ("q4-q6", (3, 4, 5)), ("q1", (0,)),
                          ("q2", (1,)), ("q3", (2,))):
        j = list(joints)
        D = np.linalg.norm(Q[~cal][:, None, j] - Q[cal][None, :, j], axis=2)
        order = np.argsort(D, axis=1, kind="stable")
        out["knn"][label] = {k: float(np.linalg.norm(E[~cal] - E[cal][order[:, :k]].mean(axis=1), axis=1).mean())
                             for k in (1, 5, 10, 20)}
    for j in range(6):
        Qp = Q.copy()
        Qp[:, j] += 1e-6
        J = (res(Qp) - E) / 1e-6
        best = []
        for k in range(1, 420):
            basis = np.stack([np.sin(k * Q[:, j]), np.cos(k * Q[:, j])], axis=1)
            cols = J[:, :, None] * basis[:, None, :]                         # (m, 3, 2)
            c = np.linalg.lstsq(cols[cal].reshape(-1, 2), -E[cal].reshape(-1), rcond=None)[0]
            best.append((mean_err(E + cols @ c), k, float(1e6 * np.hypot(*c))))
        best.sort()
        out["harmonic_scan"][r.robot.joint_names[j]] = [{"k": k, "held_out_mean_mm": h, "amplitude_urad": a}
                                                         for h, k, a in best[:5]]
    Rp = M[:, :3, :3]
    g_p = np.einsum("mji,j->mi", Rp, f.T_tracker_base[:3, :3] @ np.array([0.0, 0.0, -1.0]))
    cols = np.stack([Rp[:, :, a] * g_p[:, b:b + 1] for a in range(3) for b in range(3)], axis=-1)   # (m, 3, 9)
    c = np.linalg.lstsq(cols[cal].reshape(-1, 9), -E[cal].reshape(-1), rcond=None)[0]
    out["probe_mount"] = {"held_out_mean_mm": mean_err(E + cols @ c), "C_mm": c.reshape(3, 3).tolist()}
    import csv

    with open(data / "Series_B" / "measurements_joint_configurations.csv", newline="") as fh:
        rows = list(csv.reader(fh, delimiter=";"))
    t = np.array([float(x[rows[0].index("measurement_temperature")].replace(",", ".")) for x in rows[1:]])
    out["temperature_C"] = {"min": float(t.min()), "max": float(t.max())}
    log(f"  residual diagnostics: {json.dumps(out, default=str)[:2000]}")
    return out


def rules_rendered(seeds: int, work: Path, log) -> dict:  # noqa: ANN001
    """The one rule that keeps B as today (the periodic candidates in the list, blocked folds on all six joints)
    against today's default on the renders of section 2 / 3: the default solve end to end (graph, verdict)."""
    amp = np.tile(REALISTIC["periodic_amplitude_rad"], (6, 1))
    rows = []
    for seed in range(seeds):
        phase = np.random.default_rng([seed, 101]).uniform(0, 2 * np.pi, amp.shape)
        for truth, s in (("periodic", tracker_set(work / f"rp{seed}", seed=seed, truth="compliant",
                                                  periodic=JointPeriodic(amp, phase))),
                         ("exact", tracker_set(work / f"re{seed}", seed=seed))):
            ds = load_dataset(s.path)
            val = np.flatnonzero(_validation_rows(ds))
            for name, cands, blocked in (("today", BEFORE, None),                    # blocked q1-3, 20 %
                                         ("periodic + blocked q1-6", WITH_PERIODIC, tuple(range(6)))):
                r, cpu = _solve(ds, cands, cv_blocked_joints=blocked)
                rows.append({"seed": seed, "truth": truth, "rule": name, **_summary(r, cpu),
                             "truth_error_mm": truth_error_mm(r, s, val)})
                x = rows[-1]
                log(f"  rendered seed {seed} {truth} {name}: {x['verdict']} {x['model']} {x['prior_scale']} "
                    f"truth error {x['truth_error_mm']:.4f} mm")
    return {"rows": rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "datasets" / "ipa-ur10-lasertracker")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "studies" / "study-periodic.json")
    ap.add_argument("--seeds", type=int, default=10, help="rendered seeds (0: skip the renders)")
    ap.add_argument("--skip-series", action="store_true")
    ap.add_argument("--skip-tried", action="store_true")
    ap.add_argument("--rules", action="store_true", help="only section 4 (the rules and the residual diagnostics; "
                    "with --skip-series the diagnostics only; with --seeds N also the renders of the rule that keeps "
                    "B), written to --rules-out")
    ap.add_argument("--rules-out", type=Path, default=ROOT / "docs" / "studies" / "study-periodic-rules.json")
    args = ap.parse_args()
    t0 = time.perf_counter()

    def log(msg: str) -> None:
        print(f"[{time.perf_counter() - t0:6.0f} s] {msg}", flush=True)

    out = {"machine": machine_line(), "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
           "load_average": os.getloadavg()}
    if args.rules:
        if not (args.data / "Series_B").is_dir():
            log(f"skipped: data folder {args.data} not found")
            return
        out["residual_diagnostics"] = residual_diagnostics(args.data, log)
        if not args.skip_series:
            out["rules"] = rules(args.data, log)
        if args.seeds > 0:
            with tempfile.TemporaryDirectory() as tmp:
                out["rules_rendered"] = rules_rendered(args.seeds, Path(tmp), log)
        out["total_s"] = time.perf_counter() - t0
        atomic_write_text(args.rules_out, json.dumps(out, indent=1, default=str) + "\n")
        log(f"wrote {args.rules_out}")
        return
    with tempfile.TemporaryDirectory() as tmp:
        if not args.skip_series and (args.data / "Series_B").is_dir():
            out["series"] = series(args.data, Path(tmp), not args.skip_tried, log)
        if args.seeds > 0:
            out["rendered"] = rendered(args.seeds, Path(tmp), log)
    out["total_s"] = time.perf_counter() - t0
    atomic_write_text(args.out, json.dumps(out, indent=1, default=str) + "\n")
    log(f"wrote {args.out}")


if __name__ == "__main__":
    main()
