"""The speed benchmark suite (issue 22): fgcal and its anchors back to back in one run, numbers into docs.

Parts (``--parts``, default all), each appended to the JSON file as soon as it is measured, with the date and the
1-minute load before and after (the machine is shared: compare runs only at similar load); a part measured again
replaces its entry under ``parts`` and the replaced run is kept under ``previous``:

* ``solve``: one graph solve (GTSAM LM, no robust loss) and, up to ``--scipy-max`` configurations, scipy
  ``least_squares`` (trf, the analytic sparse Jacobian) on the identical residual, at ``--sizes`` configurations;
  each in its own process (wall and CPU time of the solve, peak RSS after the solve and after the covariance
  solve that follows it), via ``benchmarks/bench_solve.py --one``;
* ``redundancy``: the noise estimate's redundancies (block elimination vs the dense hat matrix it replaced);
* ``ceres``: Ceres (pyceres, ``--ceres-python``: a venv with ``pip install pyceres``) on the identical residual,
  up to ``--scipy-max`` configurations (``benchmarks/bench_solve.py --one ceres``);
* ``pyceres``: whether pyceres imports in this Python;
* ``compensate``: ``fgcal compensate --joints`` on ``--compensate-rows`` rows under ``/usr/bin/time -v``;
* ``select-model``: ``fgcal select-model`` on the IPA UR10 tracker Series B, ``--workers 1`` then ``2``;
* ``default-solve``: the default ``fgcal solve`` vs one plain graph solve (``--no-estimate-noise
  --no-outlier-rejection``) of the same corner-level set (``fgcal simulate --mode corners``, the paper's UR5 / RAM
  config, ``--default-solve-size`` calibration + validation configurations, 400 + 100: no detection), each in its
  own process under ``/usr/bin/time -v`` (CPU time, peak RSS), ``--repeat`` times each, alternating;
* ``compare``: ``fgcal compare`` on the demo dataset (``datasets/ur5-ram-sim``, the demo's sizes), ``--workers 1``
  and ``2``, ``--compare-repeat`` times each in ABBA order (speed-up: the ratio of the medians); every report must
  agree (summary.json without times).

    .venv/bin/python benchmarks/bench_suite.py [--parts solve compare] [--out docs/benchmarks/bench-suite.json]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BENCH_SOLVE = REPO / "benchmarks" / "bench_solve.py"
FGCAL = [sys.executable, "-m", "fgcal.cli.main"]
TRACKER_B = Path("/work/shared/datasets/ipa-ur10-lasertracker/Series_B")
PARTS = ("solve", "ceres", "redundancy", "pyceres", "compensate", "default-solve", "select-model", "compare")
PAPER_SIM = REPO / "configs" / "sim" / "paper_ur5_ram.yaml"


def machine() -> dict:
    model = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
    name = next((ln.split(":", 1)[1].strip() for ln in model.splitlines() if ln.startswith("Model name")), "unknown")
    return {"cpu": name, "cores": os.cpu_count()}


def _tree_cpu(pid: int, seen: dict[int, float]) -> None:
    """Add to ``seen`` (pid -> user + system CPU [s]) every process below ``pid`` as it is now (/proc).

    The tree is walked through each thread's ``children`` file (0.3 ms a poll), not by reading every process's
    ``stat`` (3.8 ms a poll of ~80 processes here, every 50 ms: 7 % of a core, taken from the run when it keeps
    both cores busy, e.g. ``compare --workers 2`` and not ``--workers 1``); where the kernel has no ``children``
    files, every process is read. Processes seen before stay in the tree (a worker whose parent has gone)."""
    if not os.path.exists(f"/proc/{pid}/task/{pid}/children"):
        return _tree_cpu_by_parents(pid, seen)
    tree: set[int] = set()
    todo = [pid, *seen]
    while todo:
        q = todo.pop()
        if q in tree:
            continue
        tree.add(q)
        try:
            for task in os.listdir(f"/proc/{q}/task"):
                with open(f"/proc/{q}/task/{task}/children") as fh:
                    todo.extend(int(c) for c in fh.read().split())
        except OSError:
            continue
    for q in tree:
        stat = _stat(q)
        if stat is not None:
            seen[q] = stat[1]


def _stat(pid: int) -> tuple[int, float] | None:
    """A process's parent and user + system CPU [s] (None: gone)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            r = fh.read().rsplit(")", 1)[1].split()
        return int(r[1]), (int(r[11]) + int(r[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def _tree_cpu_by_parents(pid: int, seen: dict[int, float]) -> None:
    """:func:`_tree_cpu` from every process's parent (a kernel without ``children`` files)."""
    stats = {int(d): st for d in os.listdir("/proc") if d.isdigit() and (st := _stat(int(d))) is not None}
    tree, grew = {pid} | set(seen), True
    while grew:
        new = {q for q, (ppid, _) in stats.items() if ppid in tree and q not in tree}
        tree |= new
        grew = bool(new)
    seen.update((q, stats[q][1]) for q in tree if q in stats)


def compile_sources() -> None:
    """fgcal's bytecode, as an installed wheel has it (pip compiles at install; ``make demo`` / ``make test`` run
    compileall): with PYTHONDONTWRITEBYTECODE set, as in this machine's environment, a checkout without it compiles
    fgcal's sources again in every process of every run — in the command, the dask fork server and the workers'
    later imports (``compare --workers 2``: the command's CPU 2.93 s without it, 1.57-1.79 s with it, AMD EPYC 2
    cores, 2026-12-25, docs/speed.md section 27)."""
    subprocess.run([sys.executable, "-m", "compileall", "-q", "-j", "0", str(REPO / "fgcal")], check=True,
                   stdout=subprocess.DEVNULL)


def timed(cmd: list[str], cwd: Path | None = None) -> dict:
    """Run ``cmd`` under /usr/bin/time -v: wall [s], user + system CPU [s], peak RSS [MB], return code.

    ``cpu_s``: the CPU of every process of the run, polled from /proc every 50 ms (fgcal's dask workers are forked
    from a fork server: not waited children, so time(1) does not count them; ``cpu_waited_s`` is time(1)'s)."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(["/usr/bin/time", "-v", *cmd], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=cwd, env=env)
    seen: dict[int, float] = {}
    reader: dict[str, str] = {}
    threads = [threading.Thread(target=lambda k, f: reader.__setitem__(k, f.read()), args=(k, f), daemon=True)
               for k, f in (("out", proc.stdout), ("err", proc.stderr))]
    for t in threads:
        t.start()
    while proc.poll() is None:
        if os.path.isdir("/proc"):
            _tree_cpu(proc.pid, seen)
        time.sleep(0.05)
    for t in threads:
        t.join()
    out, err = reader.get("out", ""), reader.get("err", "")

    def field(name: str) -> str:
        m = re.search(rf"{re.escape(name)}: (.+)", err)
        return m.group(1).strip() if m else "nan"

    wall = field("Elapsed (wall clock) time (h:mm:ss or m:ss)")
    parts = [float(x) for x in wall.split(":")] if wall != "nan" else [float("nan")]
    seconds = sum(p * 60 ** i for i, p in enumerate(reversed(parts)))
    waited = float(field("User time (seconds)")) + float(field("System time (seconds)"))
    return {"wall_s": seconds, "cpu_s": max(waited, sum(seen.values())), "cpu_waited_s": waited,
            "peak_rss_mb": float(field("Maximum resident set size (kbytes)")) / 1024, "returncode": proc.returncode,
            "stdout_tail": out[-600:], "stderr_tail": err[-300:] if proc.returncode else ""}


def part_solve(args: argparse.Namespace) -> list[dict]:
    rows = []
    for n in args.sizes:
        for method in ("gtsam", "scipy") if n <= args.scipy_max else ("gtsam",):
            proc = subprocess.run([sys.executable, str(BENCH_SOLVE), "--one", method, str(n)],
                                  capture_output=True, text=True)
            row = json.loads(proc.stdout.strip().splitlines()[-1]) if proc.returncode == 0 else \
                {"method": method, "n": n, "error": proc.stderr[-400:]}
            rows.append(row)
            print(f"solve {method} {n}: {row.get('seconds', float('nan')):.2f} s wall, "
                  f"{row.get('cpu_seconds', float('nan')):.2f} s CPU, "
                  f"{row.get('peak_rss_solve_mb', float('nan')):.0f} MB after the solve, "
                  f"{row.get('peak_rss_mb', float('nan')):.0f} MB peak", flush=True)
    return rows


def part_ceres(args: argparse.Namespace) -> list[dict]:
    """Ceres (pyceres) on the identical residual, up to ``--scipy-max`` configurations, with ``--ceres-python``
    (a Python that imports pyceres; fgcal and its dependencies come from this one's path)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), *[p for p in sys.path if "site-packages" in p]])}
    rows = []
    for n in [n for n in args.sizes if n <= args.scipy_max]:
        proc = subprocess.run([args.ceres_python, str(BENCH_SOLVE), "--one", "ceres", str(n)],
                              capture_output=True, text=True, env=env)
        rows.append(json.loads(proc.stdout.strip().splitlines()[-1]) if proc.returncode == 0 else
                    {"method": "ceres", "n": n, "error": proc.stderr[-400:]})
        print(f"ceres {n}: {rows[-1].get('seconds', float('nan')):.2f} s", flush=True)
    return rows


def part_redundancy(args: argparse.Namespace) -> list[dict]:
    rows = []
    for n in args.redundancy_sizes:
        for method in ("redundancy", "redundancy-dense"):
            proc = subprocess.run([sys.executable, str(BENCH_SOLVE), "--one", method, str(n)],
                                  capture_output=True, text=True)
            rows.append(json.loads(proc.stdout.strip().splitlines()[-1]) if proc.returncode == 0 else
                        {"method": method, "n": n, "error": proc.stderr[-400:]})
            print(f"{method} {n}: {rows[-1].get('seconds', float('nan')):.2f} s", flush=True)
    return rows


def part_pyceres(args: argparse.Namespace) -> list[dict]:
    try:
        import pyceres  # noqa: F401
        return [{"pyceres": "imports"}]
    except ImportError as exc:
        return [{"pyceres": f"not available: {exc}; `pip install pyceres` in a fresh venv on this machine: "
                            f"{args.pyceres_note}"}]


def part_compensate(args: argparse.Namespace) -> list[dict]:
    import numpy as np

    sys.path.insert(0, str(REPO))
    from fgcal import CalibrationResult, load_robot, perturb_robot, random_configurations

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        ur10 = load_robot(REPO / "configs" / "robots" / "ur10.yaml")
        truth = perturb_robot(ur10, np.random.default_rng(1), sigma_home_rad=1e-3, sigma_home_m=1e-3)
        CalibrationResult("staged", "eye-to-hand", truth, ur10, True, "converged").save(tmp / "result")
        Q = random_configurations(ur10, args.compensate_rows, np.random.default_rng(0))
        with open(tmp / "joints.csv", "w") as fh:
            fh.write(",".join(f"q{i}" for i in range(1, 7)) + "\n")
            fh.writelines(",".join(map(repr, r)) + "\n" for r in Q.tolist())
        row = timed([*FGCAL, "compensate", str(tmp / "result"), "--joints", str(tmp / "joints.csv"), "--out",
                     str(tmp / "out.csv")])
    row.update(rows=args.compensate_rows, poses_per_s_wall=args.compensate_rows / row["wall_s"],
               poses_per_s_cpu=args.compensate_rows / row["cpu_s"])
    print(f"compensate {args.compensate_rows}: {row['wall_s']:.1f} s wall, {row['cpu_s']:.1f} s CPU, "
          f"{row['peak_rss_mb']:.0f} MB", flush=True)
    return [row]


def part_default_solve(args: argparse.Namespace) -> list[dict]:
    n_cal, n_val = args.default_solve_size
    variants = {"default": [], "plain": ["--no-estimate-noise", "--no-outlier-rejection"]}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        ds = Path(tmp) / "ds"
        subprocess.run([*FGCAL, "simulate", str(PAPER_SIM), "--mode", "corners", "--n-calibration", str(n_cal),
                        "--n-validation", str(n_val), "--out", str(ds), "-q"], check=True)
        for i in range(args.repeat):
            for name, flags in variants.items():
                row = timed([*FGCAL, "solve", str(ds), "--out", str(Path(tmp) / f"{name}{i}"), "--force", "-q",
                             *flags])
                row.update(variant=name, repeat=i, n_calibration=n_cal, n_validation=n_val, flags=flags)
                rows.append(row)
                print(f"solve {name} ({n_cal} + {n_val}) #{i}: {row['wall_s']:.1f} s wall, {row['cpu_s']:.1f} s "
                      f"CPU, {row['peak_rss_mb']:.0f} MB, rc {row['returncode']}", flush=True)
    cpu = {name: min(r["cpu_s"] for r in rows if r["variant"] == name) for name in variants}
    rows.append({"summary": True, "min_cpu_s": cpu, "cpu_ratio_default_over_plain": cpu["default"] / cpu["plain"],
                 "max_peak_rss_mb": {name: max(r["peak_rss_mb"] for r in rows if r.get("variant") == name)
                                     for name in variants}})
    print(f"default / plain CPU: {rows[-1]['cpu_ratio_default_over_plain']:.2f}", flush=True)
    return rows


def _without_times(d):  # noqa: ANN001, ANN202
    if isinstance(d, dict):
        return {k: _without_times(v) for k, v in d.items()
                if not (k.endswith("_s") or k in ("timings", "timings_s", "wall_total", "total", "total_s"))}
    if isinstance(d, list):
        return [_without_times(x) for x in d]
    return d


def part_select_model(args: argparse.Namespace) -> list[dict]:
    rows, tables = [], []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        subprocess.run([*FGCAL, "import", "ipa-ur10", str(TRACKER_B), "--out", str(tmp / "B"), "-q"], check=True)
        for w in (1, 2):
            row = timed([*FGCAL, "select-model", str(tmp / "B"), "--workers", str(w), "--out", str(tmp / f"{w}.json"),
                         "-q"])
            row["workers"] = w
            rows.append(row)
            tables.append(_without_times(json.loads((tmp / f"{w}.json").read_text())))
            print(f"select-model workers {w}: {row['wall_s']:.1f} s", flush=True)
    rows[-1]["identical_to_workers_1"] = tables[0] == tables[1]
    return rows


def part_compare(args: argparse.Namespace) -> list[dict]:
    from fgcal.experiments import DEMO_SIZES as SIZES

    DEMO_SIZES = ",".join(map(str, SIZES))   # fgcal demo's learning curve, as fgcal compare --sizes takes it

    demo = REPO / "datasets" / "ur5-ram-sim"
    if not (demo / "dataset.yaml").is_file():
        return [{"error": f"{demo} missing: run `make demo` once"}]
    rows, reports = [], []
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([*FGCAL, "detect", str(demo), "-q"], check=False)   # the detection cache: not timed
        for k in range(args.compare_repeat):
            for w in (1, 2) if k % 2 == 0 else (2, 1):     # ABBA: a drift of the machine's speed hits both
                out = Path(tmp) / f"r{w}-{k}"
                row = timed([*FGCAL, "compare", str(demo), "--out", str(out), "--sizes", DEMO_SIZES, "--workers",
                             str(w)])
                row.update(workers=w, repeat=k)
                rows.append(row)
                reports.append(_without_times(json.loads((out / "summary.json").read_text())))
                print(f"compare workers {w}: {row['wall_s']:.1f} s", flush=True)
    walls = {w: statistics.median(r["wall_s"] for r in rows if r["workers"] == w) for w in (1, 2)}
    rows[-1]["identical_to_workers_1"] = all(r == reports[0] for r in reports)
    rows[-1]["speedup"] = walls[1] / walls[2]      # the ratio of the medians over the repeats
    print(f"compare: median {walls[1]:.2f} s on 1 worker, {walls[2]:.2f} s on 2: {walls[1] / walls[2]:.2f}x over "
          f"{args.compare_repeat} runs each, reports identical: {rows[-1]['identical_to_workers_1']}", flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--parts", nargs="+", choices=PARTS, default=list(PARTS))
    ap.add_argument("--sizes", type=int, nargs="+", default=[70, 300, 1000, 3000, 10000])
    ap.add_argument("--scipy-max", type=int, default=1000, help="largest size scipy least_squares is run at")
    ap.add_argument("--redundancy-sizes", type=int, nargs="+", default=[70, 400, 1000])
    ap.add_argument("--compensate-rows", type=int, default=1_000_000)
    ap.add_argument("--default-solve-size", type=int, nargs=2, default=[400, 100], metavar=("N_CAL", "N_VAL"),
                    help="part default-solve: calibration and validation configurations")
    ap.add_argument("--repeat", type=int, default=2, help="part default-solve: runs of each variant")
    ap.add_argument("--compare-repeat", type=int, default=4,
                    help="part compare: runs of each worker count, in ABBA order; the speed-up is the ratio of the "
                         "medians (this machine's speed drifts by up to 2x within minutes, docs/speed.md 27)")
    ap.add_argument("--pyceres-note", default="see docs/speed.md")
    ap.add_argument("--ceres-python", default=sys.executable, help="a Python that imports pyceres (part ceres)")
    ap.add_argument("--out", default=str(REPO / "docs" / "benchmarks" / "bench-suite.json"))
    args = ap.parse_args()
    if args.compare_repeat < 1 or args.repeat < 1:
        ap.error("--compare-repeat and --repeat must be >= 1")
    compile_sources()
    path = Path(args.out)
    data = json.loads(path.read_text()) if path.is_file() else {"machine": machine(), "parts": {}}
    for name in args.parts:
        load0, t0 = os.getloadavg()[0], time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
        rows = globals()[f"part_{name.replace('-', '_')}"](args)
        if name in data["parts"]:   # a re-run keeps the run it replaces (other sizes, other load)
            data.setdefault("previous", {}).setdefault(name, []).append(data["parts"][name])
        data["parts"][name] = {"date": t0, "load_1min_before": load0, "load_1min_after": os.getloadavg()[0],
                               "rows": rows}
        data["machine"] = machine()
        path.write_text(json.dumps(data, indent=1) + "\n")


if __name__ == "__main__":
    main()
