"""Speed benchmark of the joint solve: GTSAM LM vs scipy.optimize.least_squares on the identical residual.

For 70, 300 and 1000 configurations of the paper-like cell (corner-level data, RAM target, ~5-7 markers per
image), both start from the same values (nominal twists and marker map, hand-eye off by ~5 mm / 0.3°) and
minimise the same whitened residual (reprojection, encoder priors, twist / marker priors, gauge; no robust
loss, because the factors hand GTSAM the reweighted robust Jacobian, which is not the exact derivative
scipy's trust region needs). scipy gets the analytic Jacobian of the linearised GTSAM graph (trf; exact
dense steps up to 1000 unknowns, lsmr above); its parametrisation is x ↦ Values.retract(x) around the start.
Each run is a separate process so that its peak memory (ru_maxrss) is its own.

    .venv/bin/python benchmarks/bench_solve.py [--sizes 70 300 1000] [--methods gtsam scipy] \
        [--out docs/benchmarks/bench-solve.json]

``--methods redundancy redundancy-dense`` times the noise estimate's redundancies at one graph solve's solution:
the block elimination of :mod:`fgcal.solvers.core.redundancy` and the dense hat matrix it replaced (peak RSS each).

``--demo`` times (wall and process CPU time) the default graph path on the bundled demo dataset
(datasets/ur5-ram-sim, made by
``make demo``) instead: the staged start once, then ``--repeat`` times the default solve (outlier gate and
refit, noise re-estimation rounds, covariance, validation) and the single graph solve (no outlier stages, no
noise rounds). ``--save FILE`` writes the default solve's parameters, sigmas and metrics; ``--against FILE``
prints their largest differences from such a file (e.g. one saved before a change):

    .venv/bin/python benchmarks/bench_solve.py --demo --repeat 3 --save /tmp/before.json
    .venv/bin/python benchmarks/bench_solve.py --demo --repeat 3 --against /tmp/before.json
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def make_problem(n: int, seed: int = 0):
    from tests.scenes import small_corner_problem

    return small_corner_problem(n, seed)


def run_gtsam(n: int) -> dict:
    from fgcal import GraphOptions, solve_graph

    problem = make_problem(n)
    t0, c0 = time.perf_counter(), time.process_time()
    res = solve_graph(problem, GraphOptions(compute_covariance=False, loss="none"))
    t_solve, c_solve = time.perf_counter() - t0, time.process_time() - c0
    rss_solve = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024   # before the covariance solve
    t1, c1 = time.perf_counter(), time.process_time()
    solve_graph(problem, GraphOptions(compute_covariance=True, loss="none"))
    t_cov, c_cov = time.perf_counter() - t1 - t_solve, time.process_time() - c1 - c_solve
    return {"method": "gtsam", "n": n, "seconds": t_solve, "cpu_seconds": c_solve, "peak_rss_solve_mb": rss_solve,
            "covariance_seconds": max(t_cov, 0.0), "covariance_cpu_seconds": max(c_cov, 0.0),
            "final_cost": res.history[-1].cost, "iterations": len(res.history) - 1, "status": res.status,
            "n_corners": int(sum(4 * len(o.marker_ids) for o in problem.observations))}


def run_scipy(n: int) -> dict:
    import gtsam
    import scipy.sparse as sp
    from scipy.optimize import least_squares

    from fgcal import GraphOptions, build_graph

    problem = make_problem(n)
    t0 = time.perf_counter()
    graph, _, values0, _, _ = build_graph(problem, GraphOptions(loss="none"))
    keys = sorted(values0.keys())   # GaussianFactorGraph.sparseJacobian_ orders columns by sorted key
    dims = [6 if chr(gtsam.Symbol(k).chr()) in "btm" else values0.atVector(k).size for k in keys]
    offsets = np.concatenate([[0], np.cumsum(dims)])

    def values_at(x):
        vv = gtsam.VectorValues()
        for k, a, b in zip(keys, offsets[:-1], offsets[1:], strict=True):
            vv.insert(k, x[a:b])
        return values0.retract(vv)

    def fun(x):
        v = values_at(x)
        return np.concatenate([graph.at(i).whitenedError(v) if hasattr(graph.at(i), "whitenedError") else
                               np.zeros(0) for i in range(graph.size())])

    def jac(x):
        lin = graph.linearize(values_at(x))
        ij = np.asarray(lin.sparseJacobian_())   # 3 x nnz: 1-based row, col, value; col n + 1 holds b
        rows, cols, vals = ij[0].astype(int) - 1, ij[1].astype(int) - 1, ij[2]
        keep = cols < offsets[-1]
        J = sp.csr_matrix((vals[keep], (rows[keep], cols[keep])), shape=(rows.max() + 1, offsets[-1]))
        return J.toarray() if offsets[-1] <= 1000 else J

    solver = "exact" if offsets[-1] <= 1000 else "lsmr"   # dense exact steps for small problems only
    sol = least_squares(fun, np.zeros(offsets[-1]), jac=jac, method="trf", tr_solver=solver, x_scale="jac",
                        ftol=1e-8, xtol=1e-10, gtol=1e-10, max_nfev=200)
    t = time.perf_counter() - t0
    return {"method": "scipy", "n": n, "seconds": t, "final_cost": float(0.5 * sol.fun @ sol.fun),
            "nfev": int(sol.nfev), "status": sol.message}


def run_ceres(n: int) -> dict:
    """Ceres (pyceres) on the identical residual: one residual block per GTSAM factor, parameter blocks = the
    tangent deltas of its variables at the start (x ↦ Values.retract(x), as for scipy), the factor's whitened error
    and its linearised Jacobian (the local one at the current point: the same approximation scipy gets), LM with
    Ceres's sparse normal Cholesky. Needs pyceres (not an fgcal dependency: ``pip install pyceres``)."""
    import gtsam
    import pyceres

    from fgcal import GraphOptions, build_graph

    problem = make_problem(n)
    t0 = time.perf_counter()
    graph, _, values0, _, _ = build_graph(problem, GraphOptions(loss="none"))
    zero = values0.zeroVectors()
    blocks = {k: np.zeros(zero.at(k).size) for k in values0.keys()}
    pose_keys = {k for k in values0.keys() if zero.at(k).size == 6 and chr(gtsam.Symbol(k).chr()) in "btmcw"}

    def values_at(keys) -> gtsam.Values:
        v = gtsam.Values()
        for k in keys:
            if k in pose_keys:
                v.insert(k, values0.atPose3(k).retract(blocks[k]))
            else:
                v.insert(k, values0.atVector(k) + blocks[k])
        return v

    class FactorCost(pyceres.CostFunction):
        def __init__(self, factor) -> None:
            pyceres.CostFunction.__init__(self)
            self.factor, self.keys = factor, list(factor.keys())
            self.dims = [blocks[k].size for k in self.keys]
            self.set_num_residuals(factor.dim())
            self.set_parameter_block_sizes(self.dims)

        def Evaluate(self, parameters, residuals, jacobians) -> bool:  # noqa: N802 - Ceres's name
            for k, x in zip(self.keys, parameters, strict=True):
                blocks[k][:] = x
            lin = self.factor.linearize(values_at(self.keys))
            A, b = lin.jacobian()
            residuals[:] = -b
            if jacobians is not None:
                offsets = np.concatenate([[0], np.cumsum(self.dims)])
                for j in range(len(self.keys)):
                    if jacobians[j] is not None:
                        jacobians[j][:] = A[:, offsets[j]: offsets[j + 1]].ravel()
            return True

    prob = pyceres.Problem()
    costs = [FactorCost(graph.at(i)) for i in range(graph.size())]
    params = {k: np.zeros(blocks[k].size) for k in blocks}
    for c in costs:
        prob.add_residual_block(c, None, [params[k] for k in c.keys])
    opts = pyceres.SolverOptions()
    opts.linear_solver_type = pyceres.LinearSolverType.SPARSE_NORMAL_CHOLESKY
    opts.max_num_iterations = 200
    opts.function_tolerance = 1e-8
    summary = pyceres.SolverSummary()
    pyceres.solve(opts, prob, summary)
    return {"method": "ceres", "n": n, "seconds": time.perf_counter() - t0, "final_cost": float(summary.final_cost),
            "iterations": int(summary.num_successful_steps + summary.num_unsuccessful_steps),
            "status": str(summary.termination_type)}


def run_redundancy(n: int, dense: bool) -> dict:
    """The noise estimate's redundancies at the solution of one graph solve: the block elimination
    (solvers.redundancy, as noise.group_statistics) or the dense hat matrix it replaced (``dense``)."""
    import gtsam

    from fgcal import GraphOptions, solution_graph, solve_graph
    from fgcal.experiments import hat_diagonal, whitened_system

    res = solve_graph(make_problem(n), GraphOptions(compute_covariance=False, loss="none"))
    graph, values = solution_graph(res)   # the graph the noise estimate linearises
    t0 = time.perf_counter()
    if dense:
        ordering = gtsam.Ordering()
        for key in values.keys():
            ordering.push_back(key)
        A, _ = graph.linearize(values).jacobian(ordering)
        w, V = np.linalg.eigh(A.T @ A)
        keep = w > w.max() * 1e-12
        h = np.einsum("ij,ij->i", A @ ((V[:, keep] / w[keep]) @ V[:, keep].T), A)
        shape = A.shape
    else:
        system = whitened_system(graph, values)
        h, shape = hat_diagonal(system), system.A.shape
    return {"method": "redundancy-dense" if dense else "redundancy", "n": n, "seconds": time.perf_counter() - t0,
            "jacobian_shape": list(shape), "trace_h": float(h.sum())}


def one(method: str, n: int) -> None:
    if method.startswith("redundancy"):
        out = run_redundancy(n, dense=method == "redundancy-dense")
    elif method == "ceres":
        out = run_ceres(n)
    else:
        out = run_gtsam(n) if method == "gtsam" else run_scipy(n)
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps(out))


def _numbers(d, prefix: str = "") -> dict[str, float]:
    """Every numeric leaf of a nested dict / list, by its path."""
    out: dict[str, float] = {}
    items = d.items() if isinstance(d, dict) else enumerate(d) if isinstance(d, list | tuple) else []
    for k, v in items:
        path = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, bool):
            continue
        if isinstance(v, int | float):
            out[path] = float(v)
        else:
            out.update(_numbers(v, path))
    return out


#: metrics that describe how a solve went (iterations, times, costs along the way), not what it computed
_PROCESS_KEYS = ("iterations", "staged_initialisation_s", "noise_estimation.rounds")


def demo_snapshot(res) -> dict:  # noqa: ANN001 - CalibrationResult
    """What the default solve computed: parameters, sigmas, validation / truth metrics, estimated sigmas."""
    metrics = {k: v for k, v in _numbers(res.metrics).items() if not k.startswith(_PROCESS_KEYS)}
    return {"names": list(res.parameter_names), "values": np.asarray(res.parameter_values).tolist(),
            "sigmas": np.asarray(res.parameter_sigmas).tolist(), "metrics": metrics, "status": res.status,
            "n_skipped": len(res.skipped)}


def compare_snapshots(new: dict, old: dict) -> list[str]:
    """Lines with the largest differences of two :func:`demo_snapshot` s."""
    if new["names"] != old["names"]:
        return ["parameter names differ"]
    lines = [f"status {old['status']} -> {new['status']}, skipped {old['n_skipped']} -> {new['n_skipped']}"]
    for key in ("values", "sigmas"):
        a, b = np.asarray(new[key]), np.asarray(old[key])
        i = int(np.nanargmax(np.abs(a - b)))
        rel = np.abs(a - b) / np.maximum(np.abs(b), 1e-300)
        j = int(np.nanargmax(rel))
        lines.append(f"{key}: max |diff| {abs(a[i] - b[i]):.3g} ({new['names'][i]}), max rel diff {rel[j]:.3g} "
                     f"({new['names'][j]})")
    sig = np.asarray(old["sigmas"])
    z = np.abs(np.asarray(new["values"]) - np.asarray(old["values"])) / np.where(sig > 0, sig, np.inf)
    k = int(np.nanargmax(z))
    lines.append(f"values: max |diff| / sigma {z[k]:.3g} ({new['names'][k]})")
    common = sorted(set(new["metrics"]) & set(old["metrics"]))
    lines.append(f"metrics only before / after: {sorted(set(old['metrics']) - set(new['metrics']))} / "
                 f"{sorted(set(new['metrics']) - set(old['metrics']))}")
    # relative to the old value, with a floor of 1e-6 (model metrics hold exact zeros that come out as 1e-19)
    rel = {k: abs(new["metrics"][k] - old["metrics"][k]) / max(abs(old["metrics"][k]), 1e-6) for k in common}
    for k in sorted(rel, key=rel.get, reverse=True)[:8]:
        lines.append(f"metric {k}: {old['metrics'][k]:.10g} -> {new['metrics'][k]:.10g} (rel {rel[k]:.2g})")
    return lines


def run_demo(repeat: int) -> tuple[dict, dict]:
    """Timings [s] of the default and the single graph solve on the demo dataset, and the default's snapshot."""
    import os

    import fgcal
    from fgcal import CalibrationRun, SolveOptions, solve_problem

    root = REPO / "datasets" / "ur5-ram-sim"
    if not (root / "dataset.yaml").is_file():
        raise SystemExit(f"{root} is missing: run `make demo` (or `fgcal demo`) once to render it")
    run = CalibrationRun(fgcal.load_dataset(root))
    problem = run.problem                                   # detections come from the dataset's cache
    staged = solve_problem(problem, "staged", options=SolveOptions())
    variants = {"default": SolveOptions(), "single": SolveOptions(outliers=None, estimate_noise=False)}
    times: dict[str, list[float]] = {k: [] for k in variants}
    cpu: dict[str, list[float]] = {k: [] for k in variants}
    results = {}
    for _ in range(repeat):
        for name, opts in variants.items():
            t0, c0 = time.perf_counter(), time.process_time()
            results[name] = solve_problem(problem, "graph", options=opts, staged=staged)
            times[name].append(time.perf_counter() - t0)
            cpu[name].append(time.process_time() - c0)
    res = results["default"]
    rounds = [] if res.noise_estimation is None else res.noise_estimation.rounds
    info = {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "load_1min": os.getloadavg()[0],
            "seconds": times, "cpu_seconds": cpu, "noise_rounds": len(rounds),
            "final_iterations": res.metrics.get("iterations"),
            "outliers": None if res.outliers is None else res.outliers.to_dict()}
    return info, demo_snapshot(res)


def demo_main(args: argparse.Namespace) -> None:
    info, snap = run_demo(args.repeat)
    for name, ts in info["seconds"].items():
        print(f"{name:8s} min {min(ts):6.2f} s  median {float(np.median(ts)):6.2f} s  ({len(ts)} runs: "
              + ", ".join(f"{t:.2f}" for t in ts) + f"); CPU min {min(info['cpu_seconds'][name]):.2f} s")
    print(f"{info['date']}, load {info['load_1min']:.2f}; {info['noise_rounds']} noise rounds; outliers "
          f"{info['outliers']}")
    if args.save:
        Path(args.save).write_text(json.dumps({"info": info, "snapshot": snap}, indent=1))
    if args.against:
        print("\n".join(compare_snapshots(snap, json.loads(Path(args.against).read_text())["snapshot"])))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[70, 300, 1000])
    ap.add_argument("--methods", nargs="+", choices=("gtsam", "scipy", "ceres", "redundancy", "redundancy-dense"),
                    default=["gtsam", "scipy"])
    ap.add_argument("--out", default=str(REPO / "docs" / "bench-solve.json"))
    ap.add_argument("--demo", action="store_true", help="time the default graph path on the demo dataset")
    ap.add_argument("--repeat", type=int, default=3, help="--demo: solves of each variant")
    ap.add_argument("--save", help="--demo: write the default solve's parameters / sigmas / metrics here")
    ap.add_argument("--against", help="--demo: print the largest differences from a --save file")
    ap.add_argument("--one", nargs=2, metavar=("METHOD", "N"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        one(args.one[0], int(args.one[1]))
        return
    if args.demo:
        demo_main(args)
        return
    rows = []
    for n in args.sizes:
        for method in args.methods:
            proc = subprocess.run([sys.executable, __file__, "--one", method, str(n)], capture_output=True, text=True)
            if proc.returncode != 0:
                print(proc.stderr[-2000:], file=sys.stderr)
                continue
            row = json.loads(proc.stdout.strip().splitlines()[-1])
            rows.append(row)
            cost = row.get("final_cost", float("nan"))
            print(f"{n:5d} configs  {method:5s}  {row['seconds']:8.2f} s  cost {cost:.6g}  "
                  f"peak {row['peak_rss_mb']:.0f} MB")
    Path(args.out).write_text(json.dumps({"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                                          "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
