"""Load-dependent error terms and higher joint harmonics, tried on the UR10 tracker series (issue 18, helper TRACKC).

Usage: ``python studies/study_load_terms.py [--data DIR] [--out docs/studies/study-load-terms.json] [--nested
blocked|kfold|no] [--rendered 5]``; ``--diagnostics`` / ``--graph 'NAME80;NAMEB'`` / ``--pipeline B|D|A``: only that
section (:func:`pair_diagnostics`, :func:`graph_section`, :func:`pipeline_section`). Sections of a full run: the load
terms below, :func:`harmonics_section` (higher joint harmonics by :func:`forward_harmonics`, the study's version of
:func:`fgcal.solvers.tracker.tracker_harmonics.forward_harmonics`), :func:`own_split_section` (D and A as the dataset
at hand), :func:`rendered_section` (clean renders). Numbers: docs/tracker.md "Load-dependent terms and higher joint
harmonics".

What the default (dh+compliance[2,3], prior 0.01) leaves on B is a function of the arm's configuration (the
nearest-neighbour diagnostics of docs/tracker.md). Terms tried here, each physically motivated and with a physical
prior, each a *left perturbation* of the calibrated forward kinematics ``T_base_tool(q) = Exp(A(q) θ) F(q; δ)``
(A: space-frame twists (m, 6, k), linear in the k new numbers θ):

* ``tilt[j]`` — tilt of joint j's bearing (cross-roller bearing moment stiffness) and bending of the link inboard of
  it under the gravity moment *perpendicular* to the joint axis: everything beyond joint j rotates by
  ``k_j M⊥_j(q)`` about the point of joint j's line nearest the COM of link j (``M⊥`` from the robot's mass model,
  the part of the subtree's gravity moment ⊥ ω_j; ``+compliance`` is the part along ω_j). 1 number per joint
  [rad/Nm], prior 20 µrad/Nm (a UR-size aluminium tube of 0.6 m, EI ~ 1e5 Nm², gives ~7 µrad/Nm; a harmonic-drive
  cross-roller bearing's tilt compliance is 1-10 µrad/Nm).
* ``bend[j]`` — in-plane bending of the link beyond joint j: the compliance rotation c_j τ_j about a point moved
  along the link (a cantilever's tip rotation is about the link's middle, not the joint): a translation
  ``τ_j (ω_j × u_j)`` with u_j the unit common normal from line j to line j+1; 1 number [m rad/Nm], prior 10 µm/Nm.
* ``sign[j]`` (``x`` the knee) — a torque-sign joint offset, ``Δq_j = h_j tanh(τ_j / τ0_j)`` (harmonic-drive lost
  motion / the soft first stiffness segment flip with the gravity load): τ0_j = 5 % (lost motion, ``sign``) or 25 %
  (stiffness knee T1, ``knee``) of joint j's peak gravity torque over its range (a robot property: uniform joint
  samples over the limits, not B's configurations); prior 0.3 mrad (catalogue lost motion <= 1 arcmin).

Protocol (as studies/study_periodic.py ``--rules``): the dense fit of the default on B's 80 % (the dataset's split,
seed 0) with the default's estimated whitening of B's 80 % held fixed (0.2344 mm / 0.4867 mrad); each term fitted
with it (LM on δ, both frames and θ: cost exact, θ's Jacobian through the base-frame Jacobian of the residual); the
fast CV's folds (5 grouped random + 6 blocked q1-q3 20 %), each one Gauss-Newton step without the fold's rows from
the fit on the part (the CV of :mod:`fgcal.solvers.tracker.tracker_choices`); rule: the default unless the term's
blocked mean beats it by more than one paired standard error. Candidates are compared at prior scale 1 (the CV's
model step), the ridge scale then by the same rule over the grid. Scores (never used to choose): B's held-out 20 %,
and calibrated on all of B, B -> D / B -> A with only ``T_tracker_base`` re-fitted (D all rows, A 1500 rows, seed 0).
Residual diagnostics first (look before building): the held-out residual of the default regressed on the sign of τ_j.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fgcal import (  # noqa: E402
    ErrorModel,
    atomic_write_text,
    exp_se3,
    fit_frames,
    gravity_torque,
    load_ipa_series,
    load_robot,
    split_by_pose,
)
from fgcal.experiments import (  # noqa: E402
    DEFAULT_PRIOR_SCALES,
    blocked_splits,
    fit_tracker,
    grouped_kfold,
    model_tracker_residual,
    prefix_products,
    raw_errors,
    robust_scale,
    space_jacobian,
    subtree_moments,
)
from fgcal.experiments import tracker_whitening as whitening  # noqa: E402
from tools._machine import machine_line  # noqa: E402

SIG = (2.344e-4, 4.867e-4)          # the default's estimated whitening on B's 80 % (study-periodic.json)
TRANSFER_SIG = (2.5e-4, 5e-4)       # the base re-fit on D / A (as studies/study_tracker_defaults.py)
BASE = "dh+compliance[2,3]"
PRIORS = {"tilt": 20e-6, "bend": 10e-6, "sign": 3e-4, "knee": 3e-4, "harm": 2e-4}
KNEE = {"sign": 0.05, "knee": 0.25}
#: the forward harmonic selection scores the scan chosen inside each blocked fold (nested; else the pair chosen on
#: all rows: optimistic, it keeps noise harmonics on clean renders)
NESTED: bool | str = True


def _peak_torque(robot) -> np.ndarray:  # noqa: ANN001
    lim = np.clip(robot.limits, -np.pi, np.pi)
    Qs = np.random.default_rng(0).uniform(lim[:, 0], lim[:, 1], size=(400, robot.n_joints))
    return np.abs(gravity_torque(robot.mass_model, Qs)).max(axis=0)


def term_columns(robot, Q: np.ndarray, term: str, joints: tuple[int, ...]) -> np.ndarray:  # noqa: ANN001
    """(m, 6, k) space-frame twists per unit of each new number (the mass model's reference kinematics)."""
    mm = robot.mass_model
    g = mm.gravity_base
    P = prefix_products(mm.twists, Q)
    Js = np.swapaxes(space_jacobian(mm.twists, P), 1, 2)            # (m, n, 6)
    _, S, Mass = subtree_moments(mm, Q)
    out = []
    for j in joints:
        w, v = Js[:, j, :3], Js[:, j, 3:]
        if term == "tilt":
            line = np.cross(w, v)                                     # point of line j nearest the origin
            com = (P[:, j + 1, :3, :3] @ mm.coms_home_m[j]) + P[:, j + 1, :3, 3]
            p = line + np.einsum("mi,mi->m", com - line, w)[:, None] * w
            Mv = np.cross(S[:, j] - Mass[j] * p, g[None])             # gravity moment of the subtree about p
            Mp = Mv - np.einsum("mi,mi->m", Mv, w)[:, None] * w
            out.append(np.concatenate([Mp, -np.cross(Mp, p)], axis=1))
        elif term == "bend":
            tau = gravity_torque(mm, Q)[:, j]
            w2, v2 = Js[:, j + 1, :3], Js[:, j + 1, 3:]
            p1, p2 = np.cross(w, v), np.cross(w2, v2)
            d = p2 - p1
            d = d - np.einsum("mi,mi->m", d, w)[:, None] * w           # ⊥ line j (lines j, j+1 parallel on a UR)
            u = d / np.linalg.norm(d, axis=1, keepdims=True)
            out.append(np.concatenate([np.zeros_like(w), tau[:, None] * np.cross(w, u)], axis=1))
        elif term.startswith("harm"):
            k = int(term[4:])
            out += [np.sin(k * Q[:, j])[:, None] * Js[:, j], np.cos(k * Q[:, j])[:, None] * Js[:, j]]
            continue
        else:
            tau = gravity_torque(mm, Q)[:, j]
            t0 = KNEE[term] * _peak_torque(robot)[j]
            out.append(np.tanh(tau / t0)[:, None] * Js[:, j])
    return np.stack(out, axis=2)


class Aug:
    """The default model with extra left-perturbation columns: prediction, residual, LM fit, one-step folds."""

    def __init__(self, robot, name: str, terms: list[tuple[str, tuple[int, ...]]]) -> None:  # noqa: ANN001
        self.robot, self.model, self.terms = robot, ErrorModel.from_name(name, robot), terms
        self.k = sum(len(j) * (2 if t.startswith("harm") else 1) for t, j in terms)
        self.theta_sig = (np.concatenate([np.full(len(j) * (2 if t.startswith("harm") else 1),
                                                  PRIORS["harm" if t.startswith("harm") else t]) for t, j in terms])
                          if terms else np.zeros(0))

    def columns(self, Q: np.ndarray) -> np.ndarray:
        if not self.terms:
            return np.zeros((len(Q), 6, 0))
        return np.concatenate([term_columns(self.robot, Q, t, j) for t, j in self.terms], axis=2)

    def predict(self, x: dict, Q: np.ndarray, A: np.ndarray | None = None) -> np.ndarray:
        F = self.model.fk(self.robot, x["delta"], Q)
        if self.k:
            A = self.columns(Q) if A is None else A
            F = exp_se3(A @ x["theta"]) @ F
        return x["Xb"] @ F @ x["Xt"]

    def residual(self, x: dict, Q, M, A, w, jac: bool = False):  # noqa: ANN001, ANN201
        r = raw_errors(self.predict(x, Q, A), M, _POSE) * w
        s, _ = robust_scale(np.linalg.norm(r, axis=1), "huber", 3.0)
        e = (r * s[:, None]).ravel()
        if not jac:
            return e, None
        _, J = model_tracker_residual(self.model, self.robot, x["delta"], Q, x["Xb"], x["Xt"], M, _POSE, w,
                                      "huber", 3.0, jacobians=True, joint_jacobian=False)
        m = len(Q)
        Jt = (J["base"].reshape(m, 6, 6) @ A).reshape(m * 6, -1)   # left perturbation = a base-frame η
        return e, np.concatenate([J["delta"], Jt, J["base"], J["probe"]], axis=1)

    def prior_w(self, scale: float | None) -> np.ndarray:
        pd = 1.0 / self.model.prior_sigmas(self.robot, scale) if scale is not None else np.zeros(self.model.n_params)
        return np.concatenate([pd, 1.0 / self.theta_sig]) if self.k else pd

    def retract(self, x: dict, dx: np.ndarray) -> dict:
        p, k = self.model.n_params, self.k
        return {"delta": x["delta"] + dx[:p], "theta": x["theta"] + dx[p:p + k],
                "Xb": x["Xb"] @ exp_se3(dx[p + k:p + k + 6]), "Xt": x["Xt"] @ exp_se3(dx[p + k + 6:])}

    def fit(self, Q, M, scale: float | None, start: dict, iters: int = 30) -> tuple[dict, np.ndarray, np.ndarray]:  # noqa: ANN001
        """LM from ``start``; returns the solution and its linearisation (e, J)."""
        w, A = whitening(_POSE, *SIG), self.columns(Q)
        pw = self.prior_w(scale)
        x = dict(start)
        x.setdefault("theta", np.zeros(self.k))
        pv = lambda x: np.concatenate([x["delta"], x["theta"]])  # noqa: E731
        e, J = self.residual(x, Q, M, A, w, jac=True)
        cost, lam = e @ e + np.sum((pw * pv(x)) ** 2), 1e-4
        for _ in range(iters):
            q = len(pw)
            H, g = J.T @ J, J.T @ e
            H[:q, :q] += np.diag(pw**2)
            g[:q] += pw**2 * pv(x)
            D = np.sqrt(np.maximum(np.diag(H), 1e-12 * np.diag(H).max()))
            while True:
                dx = -np.linalg.lstsq(H + lam * np.diag(D**2), g, rcond=1e-14)[0]
                xn = self.retract(x, dx)
                en, _ = self.residual(xn, Q, M, A, w)
                cn = en @ en + np.sum((pw * pv(xn)) ** 2)
                if cn <= cost or lam > 1e8:
                    break
                lam *= 10
            if cn > cost:
                break
            rel = (cost - cn) / cost
            x, cost, lam = xn, cn, max(lam / 10, 1e-12)
            e, J = self.residual(x, Q, M, A, w, jac=True)
            if rel < 1e-9:
                break
        return x, e, J

    def fold_scores(self, x: dict, e: np.ndarray, J: np.ndarray, Q, M, splits, scale: float | None) -> dict:  # noqa: ANN001
        """One GN step without each fold's rows from ``x`` (fit on all rows); mean position error of the fold."""
        pw = self.prior_w(scale)
        q = len(pw)
        H0, g0 = J.T @ J, J.T @ e
        A = self.columns(Q)
        pv = np.concatenate([x["delta"], x["theta"]])
        out = {"kfold": [], "blocked": []}
        for sp in splits:
            rows = np.repeat(sp.validation, 6)
            H = H0 - J[rows].T @ J[rows]
            g = g0 - J[rows].T @ e[rows]
            H[:q, :q] += np.diag(pw**2)
            g[:q] += pw**2 * pv
            s = np.sqrt(np.maximum(np.diag(H), 1e-300))
            dx = -np.linalg.lstsq(H / np.outer(s, s), g / s, rcond=1e-12)[0] / s
            xf = self.retract(x, dx)
            v = sp.validation
            err = 1e3 * np.linalg.norm(self.predict(xf, Q[v], A[v])[:, :3, 3] - M[v][:, :3, 3], axis=1)
            out[sp.kind].append(float(err.mean()))
        return out


_POSE = None


def held_out(aug: Aug, x: dict, Q, M) -> float:  # noqa: ANN001
    return float(1e3 * np.linalg.norm(aug.predict(x, Q)[:, :3, 3] - M[:, :3, 3], axis=1).mean())


def transfer(aug: Aug, x: dict, S) -> float:  # noqa: ANN001
    """Only T_tracker_base re-fitted on series S (robust GN on 6 numbers), then the mean position error."""
    w = whitening(_POSE, *TRANSFER_SIG)
    A = aug.columns(S.Q)
    F = aug.model.fk(aug.robot, x["delta"], S.Q)
    if aug.k:
        F = exp_se3(A @ x["theta"]) @ F
        G = F @ x["Xt"]
    else:
        G = F @ x["Xt"]
    P = G[:, :3, 3]
    Xb = np.eye(4)
    R, t = _kabsch(P, S.T_tracker_probe[:, :3, 3])
    Xb[:3, :3], Xb[:3, 3] = R, t
    for _ in range(30):
        r = raw_errors(Xb @ G, S.T_tracker_probe, _POSE) * w
        s, _ = robust_scale(np.linalg.norm(r, axis=1), "huber", 3.0)
        e = (r * s[:, None]).ravel()
        # right perturbation of Xb: numerical Jacobian (6 columns)
        Jc = []
        for i in range(6):
            d = np.zeros(6)
            d[i] = 1e-7
            rp = raw_errors(Xb @ exp_se3(d) @ G, S.T_tracker_probe, _POSE) * w
            Jc.append(((rp * s[:, None]).ravel() - e) / 1e-7)
        Jm = np.stack(Jc, axis=1)
        dx = -np.linalg.lstsq(Jm, e, rcond=None)[0]
        Xb = Xb @ exp_se3(dx)
        if np.linalg.norm(dx) < 1e-12:
            break
    return float(1e3 * np.linalg.norm((Xb @ G)[:, :3, 3] - S.T_tracker_probe[:, :3, 3], axis=1).mean())


def _kabsch(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ca, cb = a.mean(0), b.mean(0)
    U, _, Vt = np.linalg.svd((a - ca).T @ (b - cb))
    D = np.diag([1, 1, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return R, cb - R @ ca


def paired_beats(cand: list[float], ref: list[float]) -> tuple[bool, float, float]:
    d = np.asarray(cand) - np.asarray(ref)
    se = float(np.std(d, ddof=1) / np.sqrt(len(d)))
    return bool(d.mean() < -se), float(d.mean()), se


def main() -> None:
    global _POSE
    from fgcal import MeasurementType

    _POSE = MeasurementType.POSE
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "datasets" / "ipa-ur10-lasertracker")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "studies" / "study-load-terms.json")
    ap.add_argument("--only", default="", help="';' list of candidate labels to run (default all)")
    ap.add_argument("--rendered", type=int, default=5, help="rendered seeds of the clean-render check (0: skip)")
    ap.add_argument("--nested", choices=("blocked", "kfold", "no"), default="blocked",
                    help="the forward rule's folds: the scan inside each blocked / random fold, or no nesting")
    ap.add_argument("--diagnostics", action="store_true", help="only the pair / joint-1 residual diagnostics")
    ap.add_argument("--pipeline", default="", help="a series (B, D, A): only the default solve path with cv_harmonics")
    ap.add_argument("--graph", default="", help="'NAME80;NAMEB': only the graph check of these two models")
    ap.add_argument("--only-own", action="store_true", help="skip the harmonics section on B (own splits only)")
    args = ap.parse_args()
    t_start = time.time()
    global NESTED
    NESTED = {"blocked": True, "kfold": "kfold", "no": False}[args.nested]
    robot = load_robot(ROOT / "configs" / "robots" / "ur10.yaml")
    B, D = load_ipa_series(args.data / "Series_B"), load_ipa_series(args.data / "Series_D")
    A = load_ipa_series(args.data / "Series_A", max_rows=1500, seed=0)
    cal = split_by_pose(B.pose_id, 0.8, 0)[0]
    Qc, Mc, pid = B.Q[cal], B.T_tracker_probe[cal], B.pose_id[cal]
    splits = grouped_kfold(pid, 5, 0) + blocked_splits(Qc, pid, (0, 1, 2), 0.2, robot.joint_names)
    out: dict = {"nested": args.nested, "machine": machine_line(),
                 "date_utc": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                 "sigmas": SIG, "base": BASE, "priors": PRIORS, "knee_share": KNEE, "candidates": []}

    def log(msg: str) -> None:
        print(f"[{time.time() - t_start:6.0f} s, load {os.getloadavg()[0]:.1f}] {msg}", flush=True)

    if args.diagnostics:
        out["pair_diagnostics"] = pair_diagnostics(robot, B, A, cal, log)
        atomic_write_text(args.out, json.dumps(out, indent=1) + "\n")
        return
    if args.pipeline:
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            out["pipeline"] = pipeline_section(args.data, args.pipeline, Path(tmp), log)
        atomic_write_text(args.out, json.dumps(out, indent=1) + "\n")
        return
    if args.graph:
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            out["graph"] = graph_section(args.data, dict(zip(("80", "B"), args.graph.split(";"), strict=True)),
                                         Path(tmp), log)
        atomic_write_text(args.out, json.dumps(out, indent=1) + "\n")
        return
    # starts: the default's dense fit on the part and on all of B (fit_tracker, the CV's own)
    m0 = ErrorModel.from_name(BASE, robot)
    starts = {}
    for which, (Q, M) in (("80", (Qc, Mc)), ("B", (B.Q, B.T_tracker_probe))):
        f = fit_tracker(m0, robot, Q, M, "pose", *SIG, 1.0, T_tool_probe0=B.T_tool_probe_init)
        starts[which] = {"delta": f.delta, "Xb": f.T_tracker_base, "Xt": f.T_tool_probe}
    # residual diagnostics of the default (scale 0.01) on the held-out 20 %
    base = Aug(robot, BASE, [])
    x80, _, _ = base.fit(Qc, Mc, 0.01, starts["80"])
    v = ~cal
    E = 1e3 * (base.predict(x80, B.Q[v])[:, :3, 3] - B.T_tracker_probe[v][:, :3, 3])
    Ec = 1e3 * (base.predict(x80, Qc)[:, :3, 3] - Mc[:, :3, 3])
    tau_v, tau_c = gravity_torque(robot.mass_model, B.Q[v]), gravity_torque(robot.mass_model, Qc)
    diag = {"held_out_mean_mm": float(np.linalg.norm(E, axis=1).mean()), "sign_split": {}}
    for j in range(6):
        sc, sv = np.sign(tau_c[:, j]), np.sign(tau_v[:, j])
        frac = float(np.mean(sc > 0))
        # mean residual vector per torque sign on the calibration part, subtracted on the held-out part
        mu = {s: Ec[sc == s].mean(axis=0) if np.any(sc == s) else np.zeros(3) for s in (-1.0, 1.0, 0.0)}
        Ev = E - np.stack([mu[s] for s in sv])
        diag["sign_split"][robot.joint_names[j]] = {
            "share_positive_cal": frac, "tau_range_nm": [float(tau_c[:, j].min()), float(tau_c[:, j].max())],
            "mean_shift_mm": {str(s): np.round(mu[s], 4).tolist() for s in (-1.0, 1.0)},
            "held_out_after_mm": float(np.linalg.norm(Ev, axis=1).mean())}
    out["residual_diagnostics"] = diag
    log(f"diagnostics: {json.dumps(diag)}")

    cands = [("default", [])]
    cands += [(f"tilt[{j + 1}]", [("tilt", (j,))]) for j in range(5)]
    cands += [("tilt[1-5]", [("tilt", (0, 1, 2, 3, 4))]), ("tilt[1,3,4]", [("tilt", (0, 2, 3))])]
    cands += [("bend[2,3]", [("bend", (1, 2))])]
    cands += [(f"sign[{j + 1}]", [("sign", (j,))]) for j in range(1, 5)]
    cands += [("sign[2-5]", [("sign", (1, 2, 3, 4))]), ("knee[2-5]", [("knee", (1, 2, 3, 4))])]
    if args.only:
        keep = set(args.only.split(";")) | {"default"}
        cands = [c for c in cands if c[0] in keep]
    ref = None
    for label, terms in cands:
        aug = Aug(robot, BASE, terms)
        x, e, J = aug.fit(Qc, Mc, 1.0, starts["80"])
        sc = aug.fold_scores(x, e, J, Qc, Mc, splits, 1.0)
        if ref is None:
            ref = sc
        beats, dmean, dse = paired_beats(sc["blocked"], ref["blocked"])
        # ridge scale by the paired one-SE rule (strongest within reach of the best), from the scale-1 solution
        rows = {s: aug.fold_scores(x, e, J, Qc, Mc, splits, s)["blocked"] for s in DEFAULT_PRIOR_SCALES}
        best = min(rows, key=lambda s: np.mean(rows[s]))
        ok = [s for s in DEFAULT_PRIOR_SCALES
              if np.mean(rows[s]) - np.mean(rows[best]) <= paired_beats(rows[s], rows[best])[2]]
        strongest = min((s for s in ok if s is not None), default=None)
        scale = strongest
        xs, _, _ = aug.fit(Qc, Mc, scale, x)
        ho = held_out(aug, xs, B.Q[v], B.T_tracker_probe[v])
        xB, _, _ = aug.fit(B.Q, B.T_tracker_probe, scale, starts["B"])
        row = {"candidate": label, "terms": [[t, [j + 1 for j in js]] for t, js in terms],
               "blocked_mean_mm": float(np.mean(sc["blocked"])), "kfold_mean_mm": float(np.mean(sc["kfold"])),
               "blocked_folds_mm": sc["blocked"], "paired_diff_mm": dmean, "paired_se_mm": dse,
               "beats_default": beats, "prior_scale": scale, "held_out_mean_mm": ho,
               "theta_80": xs["theta"].tolist(), "theta_B": xB["theta"].tolist(),
               "B_to_D_mean_mm": transfer(aug, xB, D), "B_to_A_mean_mm": transfer(aug, xB, A)}
        out["candidates"].append(row)
        log(f"{label}: blocked {row['blocked_mean_mm']:.4f} (Δ {dmean:+.4f} ± {dse:.4f}{' BEATS' if beats else ''}) "
            f"kfold {row['kfold_mean_mm']:.4f}; scale {scale}: held-out {ho:.4f}, B->D {row['B_to_D_mean_mm']:.4f}, "
            f"B->A {row['B_to_A_mean_mm']:.4f}; theta {np.round(np.array(row['theta_B']) * 1e6, 2).tolist()}")
        atomic_write_text(args.out, json.dumps(out, indent=1) + "\n")
    if not args.only_own:
        out["harmonics"] = harmonics_section(robot, B, D, A, cal, log)
    out["own_split"] = own_split_section(robot, {"D": D, "A": A}, B.T_tool_probe_init, log)
    if args.rendered:
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            out["rendered"] = rendered_section(args.rendered, Path(tmp), log)
    out["wall_s"] = time.time() - t_start
    atomic_write_text(args.out, json.dumps(out, indent=1) + "\n")
    log(f"written {args.out}")


def harmonic_scan(aug: Aug, x: dict, e: np.ndarray, J: np.ndarray, Q: np.ndarray, joints: tuple[int, ...],
                  kmax: int, kmin: int = 1, rows: np.ndarray | None = None) -> list[tuple[float, int, int]]:
    """Predicted cost decrease (one Gauss-Newton step, Schur complement) of adding sin / cos(k q_j) of joint j to
    ``aug``'s model at its fit ``x`` (e, J its linearisation): [(decrease, j, k)], best first. ``rows``: only these
    measurements (a fold's calibration rows)."""
    if rows is not None:
        r6 = np.repeat(rows, 6)
        e, J, Q = e[r6], J[r6], Q[rows]
    pw = aug.prior_w(1.0)
    q = len(pw)
    H = J.T @ J
    H[:q, :q] += np.diag(pw**2)
    g = J.T @ e
    g[:q] += pw**2 * np.concatenate([x["delta"], x["theta"]])
    Hp = np.linalg.pinv(H, rcond=1e-12)
    p = aug.model.n_params + aug.k
    m = len(Q)
    Jb = J[:, p:p + 6].reshape(m, 6, 6)
    mm = aug.robot.mass_model
    Js = np.swapaxes(space_jacobian(mm.twists, prefix_products(mm.twists, Q)), 1, 2)   # (m, n, 6)
    out = []
    pt = 1.0 / PRIORS["harm"] ** 2
    for j in joints:
        col = np.einsum("mri,mi->mr", Jb, Js[:, j])          # (m, 6): the residual's response to δq_j
        for k in range(kmin, kmax + 1):
            Jt = np.stack([(col * np.sin(k * Q[:, j])[:, None]).ravel(), (col * np.cos(k * Q[:, j])[:, None]).ravel()],
                          axis=1)
            C = J.T @ Jt
            S = Jt.T @ Jt + pt * np.eye(2) - C.T @ Hp @ C
            b = Jt.T @ e - C.T @ Hp @ g
            out.append((float(b @ np.linalg.solve(S, b)), j, k))
    return sorted(out, reverse=True)


def nested_scores(aug: Aug, x: dict, e: np.ndarray, J: np.ndarray, Q, M, splits, joints, kmax: int, kmin: int,  # noqa: ANN001
                  kind: str = "blocked") -> tuple[list[float], list[tuple[int, int]]]:
    """Blocked-fold scores of "the current model + the harmonic the scan picks on the fold's own calibration rows"
    (one GN step from ``x`` without the fold's rows, the new pair at zero): the CV of the scan itself, without the
    selection bias of a harmonic chosen on all rows."""
    p0 = aug.model.n_params + aug.k
    m = len(Q)
    Jb = J[:, p0:p0 + 6].reshape(m, 6, 6)
    scores, picks = [], []
    for sp in splits:
        if sp.kind != kind:
            continue
        _, j, k = harmonic_scan(aug, x, e, J, Q, joints, kmax, kmin, rows=sp.calibration)[0]
        trial = Aug(aug.robot, BASE, aug.terms + [(f"harm{k}", (j,))])
        A = trial.columns(Q)[:, :, -2:]
        Jn = (Jb @ A).reshape(m * 6, 2)
        J2 = np.concatenate([J[:, :p0], Jn, J[:, p0:]], axis=1)
        x2 = {**x, "theta": np.concatenate([x["theta"], np.zeros(2)])}
        sc = trial.fold_scores(x2, e, J2, Q, M, [sp], 1.0)[kind][0]
        scores.append(sc)
        picks.append((j + 1, k))
    return scores, picks


def forward_harmonics(robot, Q, M, pid, start: dict, joints: tuple[int, ...], kmax: int, log, steps: int = 8,  # noqa: ANN001
                      kmin: int = 1, nested: bool = False) -> tuple[list, list]:
    """Greedy: the harmonic (j, k) of the largest predicted decrease on these rows, kept while the CV's paired
    one-SE rule (blocked folds, one GN step each, prior scale 1) prefers the larger model."""
    splits = grouped_kfold(pid, 5, 0) + blocked_splits(Q, pid, (0, 1, 2), 0.2, robot.joint_names)
    terms: list = []
    aug = Aug(robot, BASE, terms)
    x, e, J = aug.fit(Q, M, 1.0, start)
    cur = aug.fold_scores(x, e, J, Q, M, splits, 1.0)
    history = []
    for _ in range(steps):
        dec, j, k = harmonic_scan(aug, x, e, J, Q, joints, kmax, kmin)[0]
        trial = terms + [(f"harm{k}", (j,))]
        a2 = Aug(robot, BASE, trial)
        x2, e2, J2 = a2.fit(Q, M, 1.0, {**x, "theta": np.concatenate([x["theta"], np.zeros(2)])})
        sc = a2.fold_scores(x2, e2, J2, Q, M, splits, 1.0)
        beats, dm, dse = paired_beats(sc["blocked"], cur["blocked"])
        picks = None
        if nested:   # the rule scores the scan chosen inside each fold, not the pair chosen on all rows
            kind = "kfold" if nested == "kfold" else "blocked"
            ns, picks = nested_scores(aug, x, e, J, Q, M, splits, joints, kmax, kmin, kind)
            beats, dm, dse = paired_beats(ns, cur[kind])
        history.append({"joint": j + 1, "k": k, "predicted_decrease": dec,
                        "blocked_mean_mm": float(np.mean(sc["blocked"])), "kfold_mean_mm": float(np.mean(sc["kfold"])),
                        "paired_diff_mm": dm, "paired_se_mm": dse, "fold_picks": picks,
                        "kept": beats})
        log(f"   forward: + joint {j + 1} k {k} (decrease {dec:.1f}): blocked {np.mean(sc['blocked']):.4f} "
            f"(Δ {dm:+.4f} ± {dse:.4f}{', nested' if nested else ''}) kfold {np.mean(sc['kfold']):.4f} "
            f"{picks or ''} -> {'kept' if beats else 'stop'}")
        if not beats:
            break
        terms, aug, x, e, J, cur = trial, a2, x2, e2, J2, sc
    return terms, history


def _ridge(aug: Aug, x: dict, e, J, Q, M, splits) -> float | None:  # noqa: ANN001
    """The CV's prior-scale step: the strongest scale within one paired SE of the best (one GN step per fold)."""
    rows = {s: aug.fold_scores(x, e, J, Q, M, splits, s)["blocked"] for s in DEFAULT_PRIOR_SCALES}
    best = min(rows, key=lambda s: np.mean(rows[s]))
    ok = [s for s in DEFAULT_PRIOR_SCALES
          if np.mean(rows[s]) - np.mean(rows[best]) <= paired_beats(rows[s], rows[best])[2]]
    return min((s for s in ok if s is not None), default=None)


def harmonics_section(robot, B, D, A, cal: np.ndarray, log) -> dict:  # noqa: ANN001
    """Joint-angle harmonics beyond the second (``kmin`` 3; 1..2 are ``+periodic x2``'s), k <= 400, every joint:
    forward selection on a part of B (:func:`forward_harmonics`), the ridge by the CV's rule, then the scores; and the
    stability of the first choice inside each blocked fold (the scan on the fold's calibration rows only)."""
    m0 = ErrorModel.from_name(BASE, robot)
    out: dict = {"kmax": 400, "runs": []}
    for kmin in (3, 1):
        for which, sel in (("80", cal), ("B", np.ones(len(cal), bool))):
            Q, M, pid = B.Q[sel], B.T_tracker_probe[sel], B.pose_id[sel]
            f = fit_tracker(m0, robot, Q, M, "pose", *SIG, 1.0, T_tool_probe0=B.T_tool_probe_init)
            st = {"delta": f.delta, "Xb": f.T_tracker_base, "Xt": f.T_tool_probe}
            terms, hist = forward_harmonics(robot, Q, M, pid, st, tuple(range(6)), 400, log, kmin=kmin, nested=NESTED)
            aug = Aug(robot, BASE, terms)
            splits = grouped_kfold(pid, 5, 0) + blocked_splits(Q, pid, (0, 1, 2), 0.2, robot.joint_names)
            x, e, J = aug.fit(Q, M, 1.0, st)
            scale = _ridge(aug, x, e, J, Q, M, splits)
            xs, _, _ = aug.fit(Q, M, scale, x)
            row = {"kmin": kmin, "part": which, "steps": hist, "chosen": [[j[0] + 1, int(t[4:])] for t, j in terms],
                   "prior_scale": scale, "amplitudes_urad": (1e6 * np.hypot(xs["theta"][0::2], xs["theta"][1::2])
                                                             ).tolist()}
            if which == "80":
                row["held_out_mean_mm"] = held_out(aug, xs, B.Q[~cal], B.T_tracker_probe[~cal])
            else:
                row["B_to_D_mean_mm"], row["B_to_A_mean_mm"] = transfer(aug, xs, D), transfer(aug, xs, A)
            out["runs"].append(row)
            log(f" harmonics kmin {kmin} on {which}: {row}")
    # stability: the scan's first choice (kmin 3) inside each blocked fold of B's 80 %
    Q, M, pid = B.Q[cal], B.T_tracker_probe[cal], B.pose_id[cal]
    firsts = []
    for sp in blocked_splits(Q, pid, (0, 1, 2), 0.2, robot.joint_names):
        c = sp.calibration
        f = fit_tracker(m0, robot, Q[c], M[c], "pose", *SIG, 1.0, T_tool_probe0=B.T_tool_probe_init)
        aug = Aug(robot, BASE, [])
        x, e, J = aug.fit(Q[c], M[c], 1.0, {"delta": f.delta, "Xb": f.T_tracker_base, "Xt": f.T_tool_probe})
        top = harmonic_scan(aug, x, e, J, Q[c], tuple(range(6)), 400, 3)[:3]
        firsts.append({"fold": sp.name, "top3": [[j + 1, k, round(d, 1)] for d, j, k in top]})
        log(f"  fold {sp.name}: top {firsts[-1]['top3']}")
    out["fold_first_choice"] = firsts
    return out


def own_split_section(robot, series: dict, probe0: np.ndarray, log) -> dict:  # noqa: ANN001
    """The harmonic procedure (kmin 3) on another series as the dataset at hand: its own 80/20 split by
    configuration (seed 0), the procedure on the 80 %, against the default (dh+compliance[2,3], the ridge by the same
    rule) on its held-out 20 % — does the procedure hurt where it was not developed? (Whitening as on B.)"""
    m0 = ErrorModel.from_name(BASE, robot)
    out = {}
    for name, S in series.items():
        c = split_by_pose(S.pose_id, 0.8, 0)[0]
        Q, M, pid = S.Q[c], S.T_tracker_probe[c], S.pose_id[c]
        f = fit_tracker(m0, robot, Q, M, "pose", *SIG, 1.0, T_tool_probe0=probe0)
        st = {"delta": f.delta, "Xb": f.T_tracker_base, "Xt": f.T_tool_probe}
        splits = grouped_kfold(pid, 5, 0) + blocked_splits(Q, pid, (0, 1, 2), 0.2, robot.joint_names)
        row = {}
        for label, terms in (("default", []), ("harmonics", None)):
            hist = []
            if terms is None:
                terms, hist = forward_harmonics(robot, Q, M, pid, st, tuple(range(6)), 400, log, kmin=3, nested=NESTED)
            aug = Aug(robot, BASE, terms)
            x, e, J = aug.fit(Q, M, 1.0, st)
            scale = _ridge(aug, x, e, J, Q, M, splits)
            xs, _, _ = aug.fit(Q, M, scale, x)
            row[label] = {"chosen": [[j[0] + 1, int(t[4:])] for t, j in terms], "prior_scale": scale, "steps": hist,
                          "held_out_mean_mm": held_out(aug, xs, S.Q[~c], S.T_tracker_probe[~c])}
            log(f" own split {name} {label}: {row[label]['chosen']} scale {scale}: held-out "
                f"{row[label]['held_out_mean_mm']:.4f}")
        out[name] = row
    return out


def rendered_section(seeds: int, work: Path, log) -> dict:  # noqa: ANN001
    """The procedure on rendered tracker sets (tests/tracker_sets.py, 160 + 10 configurations, the render's declared
    whitening 1e-5 m / 5e-5 rad): exact-model truth (``perturbed``: nothing to find) and compliant truth (the
    default model is exact for it): how often does the forward scan keep a harmonic where there is none?"""
    global SIG
    from fgcal import load_dataset
    from tests.tracker_sets import tracker_set

    keep, SIG = SIG, (1e-5, 5e-5)
    rows = []
    try:
        for seed in range(seeds):
            for truth in ("perturbed", "compliant"):
                ds = load_dataset(tracker_set(work / f"{truth}{seed}", seed=seed, truth=truth).path)
                Q, M, pid = ds.samples.joints, ds.samples.measured, ds.samples.pose_id
                robot = ds.robot
                f = fit_tracker(ErrorModel.from_name(BASE, robot), robot, Q, M, "pose", *SIG, 1.0)
                st = {"delta": f.delta, "Xb": f.T_tracker_base, "Xt": f.T_tool_probe}
                terms, hist = forward_harmonics(robot, Q, M, pid, st, tuple(range(6)), 400, log, kmin=3, nested=NESTED)
                rows.append({"seed": seed, "truth": truth, "kept": [[j[0] + 1, int(t[4:])] for t, j in terms],
                             "first_step": hist[0] if hist else None})
                log(f"  rendered seed {seed} {truth}: kept {rows[-1]['kept']}")
    finally:
        SIG = keep
    return {"rows": rows}


def graph_section(data: Path, names: dict, work: Path, log) -> dict:  # noqa: ANN001
    """The models the forward selection chose, given by name to the library's default solve path
    (``solve_measurements``: GTSAM graph, the dataset's own split, whitening as the dense study, no CV): B's held-out
    20 % (``names["80"]``), and calibrated on all of B (``names["B"]``) B -> D / B -> A (base re-fitted)."""
    from dataclasses import replace as _replace

    from fgcal import import_ipa_series, load_dataset, solve_measurements
    from studies.study_tracker_defaults import _transfer

    ds = load_dataset(import_ipa_series(data / "Series_B", work / "B"))
    all_cal = _replace(ds, samples=_replace(ds.samples, split=np.full(len(ds.samples.split), "calibration")))
    D, A = load_ipa_series(data / "Series_D"), load_ipa_series(data / "Series_A", max_rows=1500, seed=0)
    kw = {"prior_scale": 0.01, "estimate_noise": False, "sigma_xyz": SIG[0], "sigma_rot": SIG[1]}
    out: dict = {}
    for label, name in (("default", BASE), ("harmonics", None)):
        n80, nB = (name, name) if name else (names["80"], names["B"])
        t = time.process_time()
        r = solve_measurements(ds, model=n80, **kw)
        cpu80 = time.process_time() - t
        rb = solve_measurements(all_cal, model=nB, **kw)
        out[label] = {"model_80": r.options.get("model"),
                      "held_out_mean_mm": r.validation.position_mean_mm,
                      "verdict": r.verdict.status if r.verdict else None, "cpu_80_s": cpu80,
                      "model_B": rb.options.get("model"), "B_to_D_mean_mm": _transfer(rb, D),
                      "B_to_A_mean_mm": _transfer(rb, A)}
        log(f" graph {label}: {out[label]}")
    return out


def pipeline_section(data: Path, which: str, work: Path, log) -> dict:  # noqa: ANN001
    """``fgcal solve``'s default path with the harmonic step (``solve_measurements(ds, cv_harmonics=True)``: every
    choice by the CV on the calibration rows, the graph, the verdict) on a series as the dataset at hand (its own
    split); for B also calibrated on all of B, B -> D / B -> A with the base re-fitted."""
    from dataclasses import replace as _replace

    from fgcal import import_ipa_series, load_dataset, solve_measurements
    from studies.study_tracker_defaults import _transfer

    ds = load_dataset(import_ipa_series(data / f"Series_{which}", work / which))
    t, w = time.process_time(), time.time()
    r = solve_measurements(ds, cv_harmonics=True)
    out = {"series": which, "model": r.options.get("model"), "prior_scale": r.options.get("prior_scale"),
           "sigma_xyz": r.options.get("sigma_xyz"), "held_out_mean_mm": r.validation.position_mean_mm,
           "verdict": r.verdict.status if r.verdict else None, "cpu_s": time.process_time() - t,
           "wall_s": time.time() - w, "load": os.getloadavg()[0]}
    if which == "B":
        all_cal = _replace(ds, samples=_replace(ds.samples, split=np.full(len(ds.samples.split), "calibration")))
        rb = solve_measurements(all_cal, cv_harmonics=True)
        D, A = load_ipa_series(data / "Series_D"), load_ipa_series(data / "Series_A", max_rows=1500, seed=0)
        out.update({"model_all_of_B": rb.options.get("model"), "prior_scale_all_of_B": rb.options.get("prior_scale"),
                    "B_to_D_mean_mm": _transfer(rb, D), "B_to_A_mean_mm": _transfer(rb, A)})
    log(f" pipeline {which}: {out}")
    return out


def pair_diagnostics(robot, B, A, cal: np.ndarray, log) -> dict:  # noqa: ANN001
    """What the default (dense, prior 0.01, on B's 80 %; diagnostics only, nothing is chosen by them) leaves: the
    rows of B in pairs (the same goal pose in both elbow branches), the residual's common / differing part, its base-
    frame components, the implied joint-1 angle error (tangential / radius) predicted from the nearest calibration rows
    in q1, B's kernel-smoothed table of it against Series A's, and harmonic fits of it on B and on A."""
    base = Aug(robot, BASE, [])
    f = fit_tracker(base.model, robot, B.Q[cal], B.T_tracker_probe[cal], "pose", *SIG, 0.01,
                    T_tool_probe0=B.T_tool_probe_init)

    def implied(S, Xb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # noqa: ANN001
        F = base.model.fk(robot, f.delta, S.Q) @ f.T_tool_probe
        E = 1e3 * ((Xb @ F)[:, :3, 3] - S.T_tracker_probe[:, :3, 3])
        Eb, pb = E @ Xb[:3, :3], F[:, :3, 3]
        rho = np.linalg.norm(pb[:, :2], axis=1)
        th = np.c_[-pb[:, 1], pb[:, 0], np.zeros(len(pb))] / rho[:, None]
        return E, Eb, np.einsum("mi,mi->m", Eb, th) / (1e3 * rho)

    E, Eb, dq = implied(B, f.T_tracker_base)
    Q, P = B.Q, B.T_tracker_probe[:, :3, 3]
    pa = np.array([i for i in range(len(Q) - 1) if np.allclose(Q[i, [0, 4, 5]], Q[i + 1, [0, 4, 5]], atol=1e-3)
                   and np.sign(Q[i, 2]) != np.sign(Q[i + 1, 2]) and np.linalg.norm(P[i] - P[i + 1]) < 5e-3])
    c, d = (E[pa] + E[pa + 1]) / 2, (E[pa] - E[pa + 1]) / 2
    pb = (base.model.fk(robot, f.delta, Q) @ f.T_tool_probe)[:, :3, 3]
    rho = np.linalg.norm(pb[:, :2], axis=1)
    rh = np.c_[pb[:, :2] / rho[:, None], np.zeros(len(pb))]
    th = np.c_[-rh[:, 1], rh[:, 0], np.zeros(len(pb))]
    vi, ci = np.flatnonzero(~cal), np.flatnonzero(cal)
    nn = np.argsort(np.abs(Q[vi, 0][:, None] - Q[ci, 0][None]), axis=1, kind="stable")[:, :5]
    left = Eb[vi] - (dq[ci][nn].mean(1) * 1e3 * rho[vi])[:, None] * th[vi]
    out = {"pairs": len(pa), "common_rms_mm": float(np.sqrt((c**2).sum(1).mean())),
           "differing_rms_mm": float(np.sqrt((d**2).sum(1).mean())),
           "base_frame_rms_mm": {"radial": float(np.sqrt(np.mean(np.einsum("mi,mi->m", Eb, rh) ** 2))),
                                 "tangential": float(np.sqrt(np.mean(np.einsum("mi,mi->m", Eb, th) ** 2))),
                                 "vertical": float(np.sqrt(np.mean(Eb[:, 2] ** 2)))},
           "held_out_mean_mm": float(np.linalg.norm(E[vi], axis=1).mean()),
           "held_out_after_q1_knn5_mm": float(np.linalg.norm(left, axis=1).mean())}
    ffA = fit_frames(f.robot, A.Q, A.T_tracker_probe, "pose", *TRANSFER_SIG, None, f.T_tool_probe, estimate_probe=False)
    _, _, dqA = implied(A, ffA.T_tracker_base)
    out["smoothed_table_vs_A"] = {}
    for h_deg in (0.25, 0.5, 1.0, 2.0, 4.0, 8.0):
        W = np.exp(-0.5 * ((A.Q[:, 0][:, None] - Q[:, 0][None]) / np.deg2rad(h_deg)) ** 2)
        cov = W.sum(1) > 2.0
        tab = (W @ dq) / np.maximum(W.sum(1), 1e-12)
        out["smoothed_table_vs_A"][h_deg] = {"rows": int(cov.sum()),
                                            "correlation": float(np.corrcoef(dqA[cov], tab[cov])[0, 1])}
    harm = []
    for k in range(1, 41):
        cB = np.linalg.lstsq(np.c_[np.sin(k * Q[:, 0]), np.cos(k * Q[:, 0]), np.ones(len(Q))], dq, rcond=None)[0][:2]
        qa = A.Q[:, 0]
        cA = np.linalg.lstsq(np.c_[np.sin(k * qa), np.cos(k * qa), np.ones(len(qa))], dqA, rcond=None)[0][:2]
        harm.append({"k": k, "amplitude_B_urad": float(1e6 * np.hypot(*cB)),
                     "amplitude_A_urad": float(1e6 * np.hypot(*cA)),
                     "cos_phase_difference": float(cB @ cA / np.linalg.norm(cB) / np.linalg.norm(cA))})
    out["joint1_harmonics_B_vs_A"] = harm
    log(f" pair diagnostics: { {k: v for k, v in out.items() if k != 'joint1_harmonics_B_vs_A'} }")
    return out


if __name__ == "__main__":
    main()
