"""Tutorial: the library calls behind ``fgcal compare``, on a small simulated dataset.

    python examples/compare.py [--out DIR]

1. simulate a corner-level dataset of the paper's setup (UR5, RAM target, fixed camera; known truth);
2. load it and solve it with one method;
3. compare both methods on the same prepared problem and write the report folder;
4. load a saved result back and plot from it.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import fgcal
from fgcal import CalibrationRun, SolveOptions, compare, load_sim_config, simulate, write_report

REPO = Path(__file__).resolve().parents[1]


def main(out: Path) -> Path:
    # 1. a dataset folder (corners.csv instead of images: 0.5 s instead of rendering)
    cfg = load_sim_config(REPO / "configs/sim/paper_ur5_ram.yaml",
                          {"mode": "corners", "n_calibration": 10, "n_validation": 4})
    simulate(cfg, out / "dataset", force=True)

    # 2. load and solve with either method ("staged": the paper's pipeline, "graph": the joint solve);
    #    results are scored on the validation configurations
    ds = fgcal.load_dataset(out / "dataset")
    staged = fgcal.solve(ds, method="staged")
    print(f"staged: {staged.status}, validation ΔP {staged.accuracy('truth').position_mean_mm:.3f} mm")

    # 3. compare both on one prepared problem (same detections, same split). learning_curve_sizes=None skips
    #    the learning curve; the default is the paper's S = 6, 10, ..., 70 capped at the calibration poses
    #    options: every solve option, typed (SolveOptions.from_keywords takes fgcal.solve's keywords)
    run = CalibrationRun(ds)                   # load -> detect -> problem, once; the solves share it
    comp = compare(run.problem, learning_curve_sizes=None, title="example comparison",
                   options=SolveOptions.from_keywords(loss="huber"))
    for m, run in comp.runs.items():
        print(f"{m}: ΔP {run.accuracy['truth']['position_mean_mm']:.3f} mm, "
              f"ΔR {run.accuracy['truth']['orientation_mean_deg']:.3f} deg, {run.wall_s:.1f} s")
    report = write_report(comp, out / "report", force=True)       # also saves results/<method>/
    print(f"report: {report / 'report.html'}")
    comp.runs["graph"].result.save(out / "graph-result", force=True)

    # 4. load a result back and plot its convergence (matplotlib's object API, no display needed)
    loaded = fgcal.load_result(out / "graph-result")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5, 3), layout="constrained")
    ax = fig.subplots()
    ax.semilogy([h.iteration for h in loaded.history], [h.cost for h in loaded.history], "s-")
    ax.set_xlabel("iteration")
    ax.set_ylabel("graph cost [-]")
    fig.savefig(out / "graph-convergence.png")
    return report


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default=None, help="output folder (default: a temporary folder)")
    a = p.parse_args()
    main(Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="fgcal-example-")))
