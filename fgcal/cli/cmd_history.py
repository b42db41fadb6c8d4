"""``fgcal history``: a robot's calibrations and checks over time (add, list, show, report)."""

from __future__ import annotations

import argparse
import math

HELP = ("The calibration history of each robot (cell/robot id) in one SQLite file: add a result folder, list the "
        "robots or one robot's calibrations and checks, show the calibration in force, write an HTML report of "
        "parameters and held-out errors over time (docs/history.md).")


def add_db_argument(p: argparse.ArgumentParser) -> None:
    """``--db FILE`` (shared with ``fgcal check``, ``fgcal solve --history``, ``fgcal plan --check``)."""
    p.add_argument("--db", help="history file (default: $FGCAL_HISTORY, else $XDG_DATA_HOME/fgcal/history.sqlite, "
                                "i.e. ~/.local/share/fgcal/history.sqlite)")


def _sub(sub, name: str, help_text: str) -> argparse.ArgumentParser:  # noqa: ANN001 - argparse's private type
    p = sub.add_parser(name, help=help_text, description=help_text,
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("-q", "--quiet", action="store_true", default=argparse.SUPPRESS, help="print only errors")
    p.add_argument("-v", "--verbose", action="store_true", default=argparse.SUPPRESS, help="print more detail")
    add_db_argument(p)
    return p


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="history_command", metavar="ACTION")
    sub.required = True
    a = _sub(sub, "add", "add a result folder (fgcal solve --out) to a robot's history")
    a.add_argument("result", help="result folder")
    a.add_argument("--robot", required=True, help="CELL/ROBOT (or ROBOT: cell 'default')")
    a.add_argument("--dataset", help="the calibration dataset to fingerprint (default: the one the result names)")
    a.add_argument("--date", help="when the calibration was made, ISO 8601 (default: calibration.yaml's time)")
    a.set_defaults(history_run=_add)
    lst = _sub(sub, "list", "list the robots, or one robot's calibrations and checks")
    lst.add_argument("robot", nargs="?", help="CELL/ROBOT")
    lst.set_defaults(history_run=_list)
    s = _sub(sub, "show", "show the calibration in force of a robot (or one entry) in detail")
    s.add_argument("robot", help="CELL/ROBOT")
    s.add_argument("--entry", type=int, help="this entry instead of the one in force")
    s.set_defaults(history_run=_show)
    r = _sub(sub, "report", "HTML report: parameters and held-out errors over time with 1σ bands, checks")
    r.add_argument("robot", help="CELL/ROBOT")
    r.add_argument("--out", required=True, help="report folder to write")
    r.add_argument("--force", action="store_true", help="replace --out if it is an fgcal report folder")
    r.set_defaults(history_run=_report)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    return int(args.history_run(args))


def _add(args: argparse.Namespace) -> int:
    import fgcal

    e = fgcal.history.add(args.result, args.robot, args.db, dataset=args.dataset, date=args.date)
    fp = (e.dataset_fingerprint or "no dataset fingerprint")[:19]
    print(f"added entry {e.id} to {e.robot}: {e.method} ({e.error_model}), {e.status.upper()}, {e.date_utc}, {fp}")
    return 0


def _num(x: object, fmt: str = ".3f") -> str:
    return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def heldout_text(record: dict) -> str:
    """Held-out figures of a record in one short phrase."""
    h = record.get("heldout") or {}
    parts = []
    for key, label in (("validation", "val"), ("validation_vs_truth", "vs truth")):
        if key in h:
            parts.append(f"{label} {_num(h[key].get('position_mean_mm'))} mm")
    if h.get("validation_reprojection_rms_px") is not None:
        parts.append(f"val {_num(h['validation_reprojection_rms_px'])} px")
    return ", ".join(parts) or "—"


def _list(args: argparse.Namespace) -> int:
    import fgcal

    with fgcal.history.open(args.db, create=False) as db:
        if args.robot is None:
            robots = db.robots()
            if not robots:
                print(f"{db.path}: no robots yet")
            for r in robots:
                force = db.in_force(r)
                now = f"in force: entry {force.id} ({force.date_utc})" if force else "no calibration in force"
                print(f"{r}: {len(db.calibrations(r))} calibration(s), {len(db.checks(r))} check(s); {now}")
            return 0
        force = db.in_force(args.robot)
        rows = [(e.date_utc, 0, e.id, e) for e in db.calibrations(args.robot)]
        rows += [(c.date_utc, 1, c.id, c) for c in db.checks(args.robot)]
        print(f"{args.robot} ({db.path}):")
        for _, kind, _, x in sorted(rows, key=lambda r: r[:3]):
            if kind == 0:
                mark = "*" if force is not None and x.id == force.id else " "
                print(f"{mark} #{x.id:<3} {x.date_utc}  {x.kind:<14} {x.method:<6} {str(x.error_model):<18} "
                      f"{x.status.upper():<16} {heldout_text(x.record)}  {(x.dataset_fingerprint or '')[:19]}")
            else:
                refit = f" -> refit #{x.refit_id}" if x.refit_id else ""
                print(f"  check {x.id:<3} {x.date_utc}  of #{x.calibration_id}: {x.verdict}"
                      f"{' (' + x.hypothesis + ')' if x.hypothesis else ''}{refit}")
        print("(* = in force)")
    return 0


def _pose_line(name: str, p: dict) -> str:
    xyz = [1e3 * float(v) for v in p["xyz_m"]]
    sig = [float("nan") if s is None else s for s in p["sigma"]]
    ang = math.degrees(math.sqrt(sum(float(v) ** 2 for v in p["rotvec_rad"])))
    t_sig = ", ".join(_num(1e3 * s, ".3f") for s in sig[3:])
    return (f"  {name}: xyz [{', '.join(f'{v:.3f}' for v in xyz)}] mm (1σ {t_sig} mm), rotation {ang:.4f}° "
            f"(1σ {', '.join(_num(math.degrees(s), '.4f') for s in sig[:3])}°)")


def _show(args: argparse.Namespace) -> int:
    import fgcal

    with fgcal.history.open(args.db, create=False) as db:
        from fgcal.io.history_db import HistoryError, parse_robot_id

        db.calibrations(args.robot)                      # a clear error for an unknown robot
        e = db.calibration(args.entry) if args.entry is not None else db.in_force(args.robot)
        if e is not None and e.robot != "/".join(parse_robot_id(args.robot)):
            raise HistoryError(f"entry {e.id} belongs to {e.robot}, not to {args.robot}")
        if e is None:
            print(f"{args.robot}: no calibration in force (no entry with verdict 'calibrated')")
            return 2
        force = db.in_force(args.robot)
        rec = e.record
        print(f"{e.robot} entry {e.id} ({e.kind}{', in force' if force and force.id == e.id else ''}): {e.date_utc}")
        print(f"  method {e.method}, setup {e.setup}, error model {e.error_model}, verdict {e.status.upper()}"
              f" (solver {rec.get('solver_status')})")
        print(f"  source {e.source}; dataset {e.dataset or '—'} ({e.dataset_fingerprint or 'no fingerprint'})")
        for name, p in (rec.get("transforms") or {}).items():
            print(_pose_line(name, p))
        intr = rec.get("intrinsics")
        if intr:
            sig = intr.get("sigma") or {}
            print("  intrinsics: " + ", ".join(f"{k} {intr[k]:.2f}" + (f" ± {sig[k]:.2g}" if sig.get(k) else "")
                                               for k in ("fx", "fy", "cx", "cy")) + " px")
        print(f"  held-out: {heldout_text(rec)}; predicted validation ΔP "
              f"{_num(rec.get('predicted_position_error_mm'))} mm")
        noise = rec.get("noise") or {}
        if noise:
            print("  estimated noise: " + ", ".join(f"{g} {_num(d.get('estimated'), '.3g')} {d.get('unit') or ''}"
                                                     for g, d in noise.items()))
        n_par = len(rec.get("parameters") or [])
        print(f"  {n_par} parameters with 1σ (fgcal history report for their history)")
        for c in [c for c in db.checks(args.robot) if c.calibration_id == e.id][-5:]:
            print(f"  check {c.id} {c.date_utc}: {c.verdict}" + (f" — {c.summary['reasons'][0]}"
                                                                 if c.summary.get("reasons") else ""))
    return 0


def _report(args: argparse.Namespace) -> int:
    import fgcal
    from fgcal.io.atomic import check_output_folder
    from fgcal.report import ReportError
    from fgcal.report.history import write_history_report

    out = check_output_folder(args.out, args.force, "report", ReportError)
    with fgcal.history.open(args.db, create=False) as db:
        path = write_history_report(db, args.robot, out, force=args.force)
    print(f"history report of {args.robot} -> {path / 'report.html'}")
    return 0
