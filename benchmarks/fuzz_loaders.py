"""Fuzz benchmark of fgcal's loaders and command surfaces (issues 12, 24): 20,000+ seeded mutations, counts into
docs/reliability.md.

Usage: .venv/bin/python benchmarks/fuzz_loaders.py [--cases 20000] [--workers 2] [--seed 0] [--time-limit 10]
                                              [--memory-gib 4] [--no-images] [--no-write]

Seeds (tests/fuzzing.py): a simulated corner-level dataset (configs/sim/paper_ur5_ram.yaml, 12 + 4
configurations), ChArUco and chessboard eye-in-hand corner-level datasets, a tiny rendered image dataset
(3 + 1 images, detection path), the staged result folder of the corner dataset, every robot file in
configs/robots/, the two test URDFs behind a robot file, small copies of the shared IPA UR10 series and
ROS-I ChArUco set (the importers; skipped when /work/shared is absent), an OpenCV (YAML and XML) / ROS camera
file, every simulation config in configs/sim/, and the command surfaces of issue 24 over the staged result:
``fgcal export --format urdf --source-urdf`` (the URDF mutated as XML), ``fgcal compensate --joints / --poses``
(tables and argument lists) and ``fgcal plan``'s arguments and cell.
Each case mutates one file of one seed (bytes, YAML values incl. alias bombs,
deep nesting and 5000-digit integers, CSV cells, deleted files, folders in place of files, decompression-bomb
and wrong-size PNG headers) and runs the seed's loader (datasets: ``load_dataset`` + ``prepare``, i.e. the
problem is built) with a per-case time limit, in worker processes whose address space is capped (an
allocation bomb becomes a MemoryError, counted as a failure). Outcomes: loaded / fgcal error (one line) /
multi-line fgcal error / other exception / over the time limit.
"""

from __future__ import annotations

import argparse
import datetime
import json
import multiprocessing as mp
import os
import re
import resource
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
for p in (REPO, REPO / "tools"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

from tests.fuzzing import fuzz, make_seeds  # noqa: E402
from tools._machine import cpu_model  # noqa: E402

DOC = REPO / "docs" / "reliability.md"
BEGIN, END = "<!-- fuzz-loaders:begin -->", "<!-- fuzz-loaders:end -->"


def _worker(args: tuple[int, int, int, float, float, bool]) -> dict:
    index, n_cases, seed, time_limit_s, memory_gib, images = args
    limit = int(memory_gib * 2**30)
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    os.environ["OPENCV_LOG_LEVEL"] = "ERROR"
    with tempfile.TemporaryDirectory(prefix=f"fgcal-fuzz-{index}-") as tmp:
        work = Path(tmp)
        seeds = make_seeds(work, images=images)
        per_seed: dict[str, dict[str, int]] = {}

        def count(k: int, o) -> None:  # noqa: ANN001
            per_seed.setdefault(o.seed, {}).setdefault(o.kind, 0)
            per_seed[o.seed][o.kind] += 1

        t0 = time.perf_counter()
        tally = fuzz(seeds, n_cases, seed + 7919 * index, work, time_limit_s, on_case=count)
        return {"counts": tally.counts, "signatures": tally.signatures, "per_seed": per_seed,
                "unnamed": tally.unnamed, "unnamed_examples": tally.unnamed_examples,
                "warned": tally.warned, "warnings": tally.warning_examples,
                "slowest_s": tally.slowest_s, "seconds": time.perf_counter() - t0,
                "failures": [f"{o.kind} [{o.seed}] {o.mutation}: {o.detail[:200]}" for o in tally.failures[:50]]}


def _merge(parts: list[dict]) -> dict:
    out: dict = {"counts": {}, "signatures": {}, "per_seed": {}, "unnamed": 0, "unnamed_examples": [],
                 "slowest_s": 0.0, "failures": [], "warned": 0, "warnings": {}}
    for p in parts:
        for k, v in p["counts"].items():
            out["counts"][k] = out["counts"].get(k, 0) + v
        for k, v in p["signatures"].items():
            out["signatures"][k] = out["signatures"].get(k, 0) + v
        for s, c in p["per_seed"].items():
            for k, v in c.items():
                out["per_seed"].setdefault(s, {}).setdefault(k, 0)
                out["per_seed"][s][k] += v
        out["unnamed"] += p["unnamed"]
        out["warned"] += p.get("warned", 0)
        for k, v in p.get("warnings", {}).items():
            out["warnings"].setdefault(k, v)
        out["unnamed_examples"] += p["unnamed_examples"]
        out["slowest_s"] = max(out["slowest_s"], p["slowest_s"])
        out["failures"] += p["failures"]
    return out


def _markdown(r: dict, args: argparse.Namespace, wall_s: float) -> str:
    c = r["counts"]
    total = sum(c.values())
    bad = c.get("crash", 0) + c.get("hang", 0) + c.get("multiline", 0)
    lines = [BEGIN, "",
             f"Measured {datetime.date.today().isoformat()} on {cpu_model()} ({os.cpu_count()} cores, shared with "
             f"other jobs), `benchmarks/fuzz_loaders.py --cases {args.cases} --workers {args.workers} "
             f"--seed {args.seed} "
             f"--time-limit {args.time_limit:g}{'' if args.images else ' --no-images'}`: {wall_s:.0f} s wall.",
             "",
             "| outcome | cases |", "|---|---:|",
             f"| loaded (still valid, or accepted) | {c.get('ok', 0)} |",
             f"| fgcal error, one line | {c.get('fgcal', 0)} |",
             f"| fgcal error spanning several lines | {c.get('multiline', 0)} |",
             f"| other exception (not an fgcal error) | {c.get('crash', 0)} |",
             f"| over the {args.time_limit:g} s time limit (hang) | {c.get('hang', 0)} |",
             f"| **total** | **{total}** |", "",
             f"fgcal errors whose message names no file, folder or line: {r['unnamed']}. Slowest case: "
             f"{r['slowest_s']:.2f} s. Failures (last three rows): {bad}. Cases that raised a Python / numpy "
             f"warning (the CLI logs it as one debug line, never prints it): {r.get('warned', 0)}.", "",
             "Per seed (loaded / fgcal error / failures):", "",
             "| seed | loaded | fgcal error | failures |", "|---|---:|---:|---:|"]
    for s, k in sorted(r["per_seed"].items()):
        lines.append(f"| {s} | {k.get('ok', 0)} | {k.get('fgcal', 0)} | "
                     f"{k.get('crash', 0) + k.get('hang', 0) + k.get('multiline', 0)} |")
    if r.get("warnings"):
        lines += ["", "Warnings raised (first case of each):", ""]
        lines += [f"- `{k}`: {v}" for k, v in sorted(r["warnings"].items())[:20]]
    if r["signatures"]:
        lines += ["", "Failure signatures:", ""]
        lines += [f"- {v} x `{k}`" for k, v in sorted(r["signatures"].items(), key=lambda kv: -kv[1])[:30]]
    return "\n".join(lines + ["", END])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=20000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--time-limit", type=float, default=10.0, help="per case [s]; over it counts as a hang")
    ap.add_argument("--memory-gib", type=float, default=4.0, help="address-space cap per worker [GiB]")
    ap.add_argument("--no-images", dest="images", action="store_false", help="skip the rendered image dataset")
    ap.add_argument("--no-write", dest="write", action="store_false", help="do not update docs/reliability.md")
    args = ap.parse_args()
    shares = [args.cases // args.workers + (k < args.cases % args.workers) for k in range(args.workers)]
    t0 = time.perf_counter()
    jobs = [(k, n, args.seed, args.time_limit, args.memory_gib, args.images) for k, n in enumerate(shares)]
    if args.workers == 1:
        parts = [_worker(jobs[0])]
    else:
        with mp.get_context("spawn").Pool(args.workers) as pool:
            parts = pool.map(_worker, jobs)
    wall = time.perf_counter() - t0
    r = _merge(parts)
    md = _markdown(r, args, wall)
    print(md)
    for f in r["failures"][:30] + r["unnamed_examples"][:10]:
        print(f)
    if args.write:
        (REPO / "docs" / "reliability-fuzz.json").write_text(json.dumps({**r, "wall_s": wall, "cases": args.cases,
                                                                        "seed": args.seed}, indent=1) + "\n")
    if args.write and DOC.is_file():
        text = DOC.read_text()
        if BEGIN in text and END in text:
            DOC.write_text(re.sub(re.escape(BEGIN) + ".*?" + re.escape(END), lambda _: md, text, flags=re.S))
    c = r["counts"]
    return 0 if not (c.get("crash", 0) or c.get("hang", 0) or c.get("multiline", 0)) else 1


if __name__ == "__main__":
    sys.exit(main())
