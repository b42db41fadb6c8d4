"""The tracker default's harmonic step on renders whose truth has effects the solve's candidates lack (issue 18).

Usage: ``python studies/study_harmonics_unmodelled.py [--seeds 5] [--first-seed 0] [--amp "1;3"]
[--effects clean;sign;bend;quad;k17;jitter] [--out docs/studies/study-harmonics-unmodelled.json]``. Numbers:
docs/tracker.md "Harmonics on renders with unmodelled effects".

Each render is tests/tracker_sets.py's UR10 set (160 configurations + 10 repeats, joints uniform in ±3 rad, the
tracker frames and the declared tracker noise 0.01 mm / 0.05 mrad of that file; the solve whitens at its
model-error floor, 0.25 mm / 0.5 mrad) with the ``compliant`` truth (line errors plus gravity compliance on shoulder
and elbow: the default model dh+compliance[2,3] is exact for it) and one effect added that no candidate of the solve
has (except ``k17``, the positive control; ``clean``: none, the reference):

* ``sign`` — torque-sign lost motion on shoulder_lift and elbow: ``Δq_j = 0.2 mrad · tanh(τ_j / τ0_j)``, τ0 = 5 % of
  the joint's peak gravity torque (τ from the robot's mass model);
* ``bend`` — in-plane bending of the links beyond shoulder_lift and elbow ∝ the joint's gravity torque: a base-frame
  translation ``b τ_j (ω_j × u_j)`` (u_j the unit common normal from joint line j to j+1; b = 3 µm/Nm, ~0.2 mm at
  the peak torque), on top of the compliance rotation;
* ``quad`` — a smooth non-periodic joint error ``Δq_2 = 0.4 mrad · (q_2 / 3 rad)²`` (and ``0.3 mrad (q_3 / 3)³``);
* ``k17`` — a true harmonic, shoulder_pan at 17 cycles per revolution, 0.2 mrad (the positive control);
* ``jitter`` — the tracker noise 4× the declared one (0.04 mm, 0.2 mrad) with Student-t (3 dof) tails.

For each render, ``solve_measurements(ds)`` (the default: ``cv_harmonics=True``) and ``solve_measurements(ds,
cv_harmonics=False)``, the render's seeded 80/20 split by configuration: the pairs kept, the held-out mean position
error on the validation rows (``metrics.validation``), the mean position error against the truth on a dense grid of
2000 configurations (uniform in the same ±3 rad box, another seed; noise-free truth, the calibration's own frames,
nothing re-fitted) and the CPU time of each solve (one BLAS thread).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import itertools  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import yaml  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fgcal import (  # noqa: E402
    atomic_write_text,
    compliant_robot,
    exp_se3,
    gravity_torque,
    load_dataset,
    load_robot,
    random_configurations,
    solve_measurements,
    write_dataset_files,
)
from fgcal.experiments import JointPeriodic, prefix_products, space_jacobian  # noqa: E402
from tests.tracker_sets import T_TOOL_PROBE, T_TRACKER_BASE, UR10, tracker_set  # noqa: E402
from tools._machine import machine_line  # noqa: E402

EFFECTS = ("clean", "sign", "bend", "quad", "k17", "jitter")
LIM = np.tile([-3.0, 3.0], (6, 1))
SIGN_H, SIGN_T0 = 2e-4, 0.05
BEND_B = 3e-6
QUAD = (4e-4, 3e-4)
NOISE = (5e-5, 1e-5)            # tests/tracker_sets.py: rotation [rad], translation [m]


def _peak_torque(robot) -> np.ndarray:  # noqa: ANN001
    Qs = np.random.default_rng(0).uniform(-np.pi, np.pi, size=(400, robot.n_joints))
    return np.abs(gravity_torque(robot.mass_model, Qs)).max(axis=0)


class Truth:
    """The actual robot plus one unmodelled effect; :meth:`pose` is the noise-free ``T_tracker_probe``."""

    def __init__(self, robot, effect: str, rng: np.random.Generator, amp: float = 1.0) -> None:  # noqa: ANN001
        actual = compliant_robot(robot, rng)
        if effect == "k17":
            a = np.zeros((6, 17))
            a[0, 16] = 2e-4 * amp
            actual = replace(actual, joint_periodic=JointPeriodic(a, np.full((6, 17), 0.7)).coefficients)
        self.actual, self.effect, self.amp, self.t0 = actual, effect, amp, SIGN_T0 * _peak_torque(robot)

    def joints(self, Q: np.ndarray) -> np.ndarray:
        Qe = self.actual.effective_joints(Q)
        if self.effect == "sign":
            tau = gravity_torque(self.actual.mass_model, Q)
            Qe = Qe.copy()
            Qe[:, 1:3] += self.amp * SIGN_H * np.tanh(tau[:, 1:3] / self.t0[1:3])
        elif self.effect == "quad":
            Qe = Qe.copy()
            Qe[:, 1] += self.amp * QUAD[0] * (Q[:, 1] / 3.0) ** 2
            Qe[:, 2] += self.amp * QUAD[1] * (Q[:, 2] / 3.0) ** 3
        return Qe

    def pose(self, Q: np.ndarray) -> np.ndarray:
        a = self.actual
        Qe = self.joints(Q)
        P = prefix_products(a.twists, Qe)
        F = P[:, -1] @ a.T_home
        if self.effect == "bend":
            Js = np.swapaxes(space_jacobian(a.twists, P), 1, 2)            # (m, n, 6): [ω, v]
            tau = gravity_torque(a.mass_model, Q)
            xi = np.zeros((len(Q), 6))
            for j in (1, 2):
                w, v, w2, v2 = Js[:, j, :3], Js[:, j, 3:], Js[:, j + 1, :3], Js[:, j + 1, 3:]
                d = np.cross(w2, v2) - np.cross(w, v)                     # between points of lines j+1 and j
                d = d - np.einsum("mi,mi->m", d, w)[:, None] * w
                u = d / np.linalg.norm(d, axis=1, keepdims=True)
                xi[:, 3:] += self.amp * BEND_B * tau[:, j, None] * np.cross(w, u)
            F = exp_se3(xi) @ F
        return T_TRACKER_BASE @ F @ T_TOOL_PROBE


def render(folder: Path, effect: str, seed: int, template: Path, amp: float = 1.0) -> Truth:
    """Write the render and return its truth (``amp``: the effect's size factor). ``template``: a
    tests/tracker_sets.py folder (160 + 10 repeats) whose dataset.yaml and samples layout (pose ids, repeats) are
    reused: only the joints and the measured poses are new."""
    robot = load_robot(UR10)
    rng = np.random.default_rng(seed)
    truth = Truth(robot, effect, rng, amp)
    base = load_dataset(template).samples
    pose_id = base.pose_id
    m = int(pose_id.max()) + 1
    Q = random_configurations(robot, m, rng, limits=LIM)[pose_id]
    n = len(Q)
    if effect == "jitter":
        noise = 4.0 * amp * rng.standard_t(3, (n, 6)) / np.sqrt(3.0) * np.repeat(NOISE, 3)[None]
    else:
        noise = rng.normal(0, 1, (n, 6)) * np.repeat(NOISE, 3)[None]
    T = truth.pose(Q) @ exp_se3(noise)
    meta = yaml.safe_load((template / "dataset.yaml").read_text())
    folder.mkdir(parents=True, exist_ok=True)
    meta.update(name=f"unmodelled-{effect}", robot=os.path.relpath(UR10, folder.resolve()))
    write_dataset_files(folder, meta, replace(base, joints=Q, measured=T))
    return truth


def truth_error_mm(res, truth: Truth, Q: np.ndarray) -> float:  # noqa: ANN001 - CalibrationResult
    """Mean distance [mm] between the calibrated and the true probe positions over ``Q`` (tracker frame)."""
    r = res.robot
    est = (res.transforms["T_tracker_base"] @ prefix_products(r.twists, r.effective_joints(Q))[:, -1] @ r.T_home
           @ res.transforms["T_tool_probe"])
    return float(1e3 * np.linalg.norm(est[:, :3, 3] - truth.pose(Q)[:, :3, 3], axis=1).mean())


def _solve(ds, truth: Truth, grid: np.ndarray, **kw) -> dict:  # noqa: ANN001
    c0, w0 = time.process_time(), time.perf_counter()
    res = solve_measurements(ds, **kw)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    ch = {c.what: c for c in res.choices}
    h, ps = ch.get("harmonics"), ch.get("prior scale")
    return {"model": res.options.get("model"), "prior_scale": None if ps is None else ps.chosen,
            "sigma_xyz": res.options.get("sigma_xyz"), "verdict": res.verdict.status if res.verdict else None,
            "held_out_mean_mm": res.validation.position_mean_mm,
            "truth_grid_mean_mm": truth_error_mm(res, truth, grid), "cpu_s": cpu, "wall_s": wall,
            "harmonics_steps": [{k: r[k] for k in ("candidate", "mean_mm", "se_mm", "chosen")} for r in h.rows]
            if h else None}


def effect_sizes(effects: list[str], amps: list[float], grid: np.ndarray) -> dict:
    """Mean displacement [mm] of the true probe position by the effect alone over ``grid`` (seed 0's robot)."""
    robot = load_robot(UR10)
    out = {"peak_gravity_torque_nm": _peak_torque(robot).tolist()}
    clean = Truth(robot, "clean", np.random.default_rng(0)).pose(grid)[:, :3, 3]
    for effect, amp in itertools.product(effects, amps):
        p = Truth(robot, effect, np.random.default_rng(0), amp).pose(grid)[:, :3, 3]
        out[f"{effect} x{amp:g}"] = float(1e3 * np.linalg.norm(p - clean, axis=1).mean())
    return out


def summary(rows: list[dict]) -> list[dict]:
    """Per effect and size: renders keeping pairs, mean held-out / truth error on and off, the worst truth ratio."""
    out = []
    for key in dict.fromkeys((r["effect"], r["amp"]) for r in rows):
        rs = [r for r in rows if (r["effect"], r["amp"]) == key]
        ratio = [r["on"]["truth_grid_mean_mm"] / r["off"]["truth_grid_mean_mm"] for r in rs]
        out.append({"effect": key[0], "amp": key[1], "n": len(rs),
                    "kept_pairs": sum(r["on"]["model"] != r["off"]["model"] for r in rs),
                    "models_on": [r["on"]["model"] for r in rs],
                    **{f"{k}_{side}": float(np.mean([r[side][k] for r in rs]))
                       for k in ("held_out_mean_mm", "truth_grid_mean_mm", "cpu_s") for side in ("on", "off")},
                    "truth_ratio_max": float(max(ratio)), "held_out_ratio_max": float(max(
                        r["on"]["held_out_mean_mm"] / r["off"]["held_out_mean_mm"] for r in rs))})
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--effects", default=";".join(EFFECTS), help="';'-separated subset of " + ", ".join(EFFECTS))
    ap.add_argument("--amp", default="1;3", help="';'-separated size factors of every effect (1: the sizes above)")
    ap.add_argument("--grid", type=int, default=2000, help="configurations of the dense truth grid")
    ap.add_argument("--sizes-only", action="store_true",
                    help="only add the effects' sizes (effect_sizes) to the existing --out JSON")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "studies" / "study-harmonics-unmodelled.json")
    args = ap.parse_args(argv)
    effects = args.effects.split(";")
    amps = [float(a) for a in args.amp.split(";")]
    if not set(effects) <= set(EFFECTS):
        ap.error(f"--effects: unknown {sorted(set(effects) - set(EFFECTS))}")
    t0 = time.perf_counter()

    def log(msg: str) -> None:
        print(f"[{time.perf_counter() - t0:6.0f} s] {msg}", flush=True)

    grid = random_configurations(load_robot(UR10), args.grid, np.random.default_rng(12345), limits=LIM)
    if args.sizes_only:
        out = json.loads(args.out.read_text())
        out["effect_sizes_mm"] = effect_sizes(effects, amps, grid)
        atomic_write_text(args.out, json.dumps(out, indent=1) + "\n")
        log(f"sizes {out['effect_sizes_mm']}")
        return
    out = {"machine": machine_line(), "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
           "load_start": os.getloadavg(), "rows": []}
    with tempfile.TemporaryDirectory() as tmp:
        template = tracker_set(Path(tmp) / "template", truth="compliant").path
        for effect, amp, seed in itertools.product(effects, amps, range(args.first_seed, args.first_seed + args.seeds)):
            if effect == "clean" and amp != amps[0]:
                continue
            folder = Path(tmp) / f"{effect}{amp:g}_{seed}"
            truth = render(folder, effect, seed, template, amp)
            ds = load_dataset(folder)
            row = {"effect": effect, "amp": amp, "seed": seed, "load": os.getloadavg()[0],
                   "on": _solve(ds, truth, grid), "off": _solve(ds, truth, grid, cv_harmonics=False)}
            out["rows"].append(row)
            on, off = row["on"], row["off"]
            log(f"{effect} ×{amp:g} seed {seed}: on {on['model']} ({on['prior_scale']}) held-out "
                f"{on['held_out_mean_mm']:.4f} truth {on['truth_grid_mean_mm']:.4f} mm {on['cpu_s']:.1f} s | off "
                f"{off['model']} held-out {off['held_out_mean_mm']:.4f} truth {off['truth_grid_mean_mm']:.4f} mm "
                f"{off['cpu_s']:.1f} s")
    out["summary"] = summary(out["rows"])
    out["effect_sizes_mm"] = effect_sizes(effects, amps, grid)
    out["load_end"] = os.getloadavg()
    out["wall_s"] = time.perf_counter() - t0
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(out, indent=1) + "\n")
    log(f"wrote {args.out}")


if __name__ == "__main__":
    main()
