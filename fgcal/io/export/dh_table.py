"""The calibrated robot as a DH / modified DH table: an fgcal robot file with ``dh:`` or ``mdh:`` rows.

The table comes from :func:`fgcal.kinematics.dh_fit.fit_dh` (exact for DH-expressible models, otherwise
fitted); the file also holds the table's ``base`` and ``tool`` poses (exact matrices) and, in its header, what
the table could not hold and the measured FK residual. fgcal reads it back with :func:`fgcal.load_robot`.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from fgcal.io.export.common import ExportError, ExportReport, workspace_sample, write_checked
from fgcal.io.robot_file import FORMAT, joint_rates_mapping, load_robot
from fgcal.io.yamlio import dump_yaml, pose_to_yaml
from fgcal.kinematics.dh_fit import DHFit, fit_dh
from fgcal.kinematics.robot import Robot


def dh_mapping(robot: Robot, fit: DHFit) -> dict:
    """A ``fgcal-robot/1`` mapping with the fitted table (``dh:`` or ``mdh:``), ``base`` and ``tool``."""
    rows = [{"name": r.name, "type": r.type, "d": float(r.d), "theta": float(r.theta), "a": float(r.a),
             "alpha": float(r.alpha), "limits": [float(x) for x in r.limits], **joint_rates_mapping(j)}
            for r, j in zip(fit.rows, robot.joints, strict=True)]
    return {"format": FORMAT, "name": robot.name,
            "source": f"fgcal export: {fit.convention.upper()} table fitted to {robot.name} ({robot.source})",
            fit.convention: rows, "base": pose_to_yaml(fit.T_base_link0, exact=True),
            "tool": pose_to_yaml(fit.T_flange_tool, exact=True)}


def write_dh_table(robot: Robot, path: str | Path, *, convention: str = "dh", approximate: bool = False,
                   sample: np.ndarray | None = None, parallel_tol_rad: float = 0.0) -> tuple[ExportReport, DHFit]:
    """Fit and write the DH (``"dh"``) or modified DH (``"mdh"``) table of ``robot``; returns (report, fit).

    Raises :class:`fgcal.io.export.ExportError` when the table is not exact, or exact only with offsets beyond
    twice the arm's reach (:attr:`DHFit.oversized`), and ``approximate`` is False; with ``approximate`` such a
    table is written and reported as not exact.
    """
    Q = workspace_sample(robot) if sample is None else np.asarray(sample, dtype=float)
    fit = fit_dh(robot, convention, sample=Q, parallel_tol_rad=parallel_tol_rad)
    if fit.oversized and not approximate:
        raise ExportError(f"{path}: the {convention.upper()} table of {robot.name!r} is not a usable description of "
                          f"the arm: {'; '.join(fit.oversized)} (more than {fit.max_offset_m:.3g} m, twice its "
                          "reach: near-parallel calibrated axes put the common normals far away; its FK matches only "
                          "while every digit is kept). Deploy the URDF, the UR file or the POE robot file, which are "
                          "exact, or pass --parallel-tol-deg 1 --approximate for a table with the arm's own lengths "
                          "(library: parallel_tol_rad, approximate=True)")
    body = dump_yaml(dh_mapping(robot, fit))
    conv = "standard DH: link = Rz(theta + q) Tz(d) Tx(a) Rx(alpha)" if convention == "dh" else \
        "modified DH (Craig): link = Rx(alpha) Tx(a) Rz(theta + q) Tz(d)"

    def render(header: list[str]) -> str:
        lines = [f"fgcal: {conv}; FK = base * links * tool; metres, radians", *header]
        return "".join(f"# {line}\n" for line in lines) + body

    report = write_checked(path, render, convention, lambda p, Q: load_robot(p).fk(Q), robot.fk(Q), Q,
                           list(fit.notes), approximate)
    if fit.oversized:                           # FK-exact, but not the arm's numbers: written only as asked
        report = replace(report, exact=False)
    return report, fit
