"""``fgcal demo``: the README's default job — the paper's Table 1 experiment, then staged vs graph on a
rendered dataset of the paper's setup (generated deterministically on first run), with a report."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = ("Run the bundled default: the paper's simulation experiment (Table 1), then render the paper-like "
        "dataset datasets/ur5-ram-sim (first run only, deterministic, from the bundled config sim/paper_ur5_ram.yaml), "
        "calibrate it with the staged pipeline and the joint graph, and write the comparison report (default "
        "out/demo-report). Both default paths are relative to the current folder.")
#: the demo dataset's recipe: a bundled simulation config (fgcal.io.bundled)
DEMO_CONFIG = ("sim", "paper_ur5_ram.yaml")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--dataset", default=str(Path("datasets") / "ur5-ram-sim"),
                   help="where the rendered demo dataset lives (made if missing)")
    p.add_argument("--out", default=str(Path("out") / "demo-report"), help="report folder (replaced)")
    p.add_argument("--workers", type=int, default=2,
                   help="render / detection threads, then the comparison's solve processes (1: all in this process)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import sys

    from fgcal.cli import cmd_compare, cmd_paper_sim
    from fgcal.cli.main import build_parser
    from fgcal.experiments.compare import DEMO_SIZES
    from fgcal.io.bundled import bundled_config
    from fgcal.sim.simulate import load_sim_config, simulate

    parser = build_parser()
    print("== 1. The paper's simulation experiment (Sec. 4.2.1, Table 1) ==")
    rc = cmd_paper_sim.run(parser.parse_args(["paper-sim", "-q"]))
    dataset = Path(args.dataset)
    if not (dataset / "dataset.yaml").is_file():
        print(f"\n== rendering the demo dataset into {dataset} (first run only) ==", flush=True)
        simulate(load_sim_config(bundled_config(*DEMO_CONFIG)), dataset, force=True,
                 workers=args.workers)
    print("\n== 2. Staged pipeline vs joint graph on rendered images of the paper's setup ==", flush=True)
    cargs = parser.parse_args(["compare", str(dataset), "--out", args.out, "--force", "--workers",
                               str(args.workers), "--sizes", ",".join(map(str, DEMO_SIZES))]
                              + (["-q"] if args.quiet else []))
    rc2 = cmd_compare.run(cargs)
    print("open the report in a browser (self-contained HTML); the numbers are in summary.json", file=sys.stderr)
    return max(rc, rc2)
