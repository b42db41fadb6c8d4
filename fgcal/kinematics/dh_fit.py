"""The DH / modified DH table closest to a POE robot, with its forward-kinematics residual.

Construction (exact for a robot with unit, zero-pitch twists, i.e. every DH-expressible model): the joint
axes are lines; the common normal of consecutive axes i, i+1 gives Craig's frame M_i (z on axis i, x along the
normal, origin at its foot on axis i; parallel axes: the normal through the point of axis i closest to the
previous origin; x signs chosen to turn as little as possible from the previous x). The last frame sits on
the last axis at the foot of the tool origin, its x the tool's x made perpendicular. Standard DH frames are
the same normals seen from the other end (origin on axis i+1, z along axis i+1). A free base pose
(``T_base_link0``) and tool pose (``T_flange_tool``) take up what the first and last rows cannot hold, so a
DH model comes back with the same forward kinematics (not necessarily the same numbers: DH has sign
choices).

A free POE robot (joint gains ‖ω‖ ≠ 1, screw pitch, gravity compliance) has no exact table: the construction
starts from its closest unit-twist robot and, with ``refine=True``, a least-squares fit of all table
numbers over a workspace sample lowers the FK residual, which is always measured and returned.

Near-parallel axes make the common normal's foot run far along the axis (the classic DH ill-conditioning):
a table whose |d| or |a| exceeds ``max_offset_m`` (default: twice the arm's reach over the sample, the largest
distance of the tool from the base origin) is flagged in ``oversized``: its FK may be exact, but its numbers
are not the arm's (a calibration that tilts two parallel axes by 0.1 mrad turns d into tens of metres), so
the exporters refuse it unless asked for an approximation.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace

import numpy as np

from fgcal.kinematics.dh import DHConvention, DHRow, parse_dh_convention, robot_from_dh
from fgcal.kinematics.lie import exp_se3, inv_se3, log_so3, make_transform
from fgcal.kinematics.robot import Robot

log = logging.getLogger(__name__)
_PARALLEL = 1e-9      # |z_i × z_{i+1}| below this: axes treated as parallel


@dataclass(frozen=True)
class DHFit:
    """A DH / MDH table fitted to a POE robot.

    Attributes:
        convention: ``"dh"`` or ``"mdh"`` (see :mod:`fgcal.kinematics.dh`).
        rows: the table (lengths [m], angles [rad]; theta is the joint's zero offset).
        T_base_link0, T_flange_tool: (4, 4) base and tool poses of the table [m].
        position_max_m, position_rms_m, rotation_max_rad, rotation_rms_rad: FK residual of the table against
            the robot over ``n_configurations`` sample configurations.
        refined: a least-squares refinement was run (the construction alone was not exact).
        notes: what the table could not hold (gains, pitch, compliance, ill-conditioning).
        oversized: one ``"row: d = …, a = …"`` entry per row whose |d| or |a| exceeds ``max_offset_m`` [m].
        max_offset_m: the bound used for ``oversized`` [m].
    """

    convention: str
    rows: tuple[DHRow, ...]
    T_base_link0: np.ndarray
    T_flange_tool: np.ndarray
    position_max_m: float
    position_rms_m: float
    rotation_max_rad: float
    rotation_rms_rad: float
    n_configurations: int
    refined: bool = False
    notes: tuple[str, ...] = field(default_factory=tuple)
    oversized: tuple[str, ...] = ()
    max_offset_m: float = np.inf

    def robot(self, name: str = "robot", source: str = "") -> Robot:
        """The table as a POE :class:`Robot` (via :func:`fgcal.kinematics.dh.robot_from_dh`)."""
        return robot_from_dh(self.rows, self.convention, name=name, source=source, T_base_link0=self.T_base_link0,
                             T_flange_tool=self.T_flange_tool)


def _unit_lines(robot: Robot) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """(n, 3) unit axis directions, (n, 3) points on the axes, and notes on what was dropped."""
    z, p, notes = [], [], []
    for j in robot.joints:
        w, v = j.twist[:3], j.twist[3:]
        if j.type == "revolute":
            s = np.linalg.norm(w)
            wh, vs = w / s, v / s
            if abs(s - 1) > 1e-12:
                notes.append(f"joint {j.name!r}: gain ‖ω‖ = {s:.9g} (a DH table has unit joint angles)")
            if abs(wh @ vs) > 1e-12:
                notes.append(f"joint {j.name!r}: screw pitch {wh @ vs:.3g} m/rad (a DH joint is a pure rotation)")
            z.append(wh)
            p.append(np.cross(wh, vs))
        else:  # a prismatic joint's line may go anywhere: through the previous axis' point (or the origin)
            z.append(v / np.linalg.norm(v))
            p.append(p[-1] if p else np.zeros(3))
    if getattr(robot, "has_compliance", False):
        notes.append("gravity compliance (a DH table is rigid)")
    if getattr(robot, "has_periodic", False):
        notes.append("periodic joint errors (a DH table has plain joint angles)")
    return np.array(z), np.array(p), notes


def _perp(x: np.ndarray, z: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    u = x - z * (z @ x)
    if np.linalg.norm(u) < 0.1:
        u = fallback - z * (z @ fallback)
    return u / np.linalg.norm(u)


def normal_frames(robot: Robot, parallel_tol_rad: float = 0.0) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Craig frames M_0..M_n (n + 1, 4, 4) and the far-end origins (n, 3) of each common normal on axis i+1.

    M_0 is on axis 1 (the point closest to the base origin, x from the base x): the table's base pose.
    Consecutive axes less than ``parallel_tol_rad`` apart are treated as parallel (then the table is not exact).
    """
    sin_tol = max(_PARALLEL, float(np.sin(parallel_tol_rad)))
    z, p, notes = _unit_lines(robot)
    n = len(z)
    o_prev, x_prev, y_prev = np.zeros(3), np.eye(3)[0], np.eye(3)[1]
    M, far = [], []

    p0 = p[0]
    o = p0 + z[0] * (z[0] @ (o_prev - p0))
    M.append(make_transform(np.column_stack([x := _perp(x_prev, z[0], y_prev), np.cross(z[0], x), z[0]]), o))
    o_prev, x_prev, y_prev = o, x, np.cross(z[0], x)
    for i in range(n):
        pi = p[i]
        if i == n - 1:
            T = robot.T_home
            o = pi + z[i] * (z[i] @ (T[:3, 3] - pi))
            x = _perp(T[:3, 0], z[i], T[:3, 1])
            o_far = o
        else:
            pj = p[i + 1]
            c = np.cross(z[i], z[i + 1])
            if np.linalg.norm(c) > sin_tol:
                # feet of the common normal: o = pi + s z_i, o_far = pj + t z_j with (o_far - o) ∥ c
                A = np.column_stack([z[i], -z[i + 1], c])
                s, t, _ = np.linalg.solve(A, pj - pi)
                o, o_far = pi + s * z[i], pj + t * z[i + 1]
                x = c / np.linalg.norm(c)
                if x @ x_prev < 0:
                    x = -x
            else:
                o = pi + z[i] * (z[i] @ (o_prev - pi))
                o_far = pj + z[i + 1] * (z[i + 1] @ (o - pj))
                d = o_far - o - z[i] * (z[i] @ (o_far - o))
                x = d / np.linalg.norm(d) if np.linalg.norm(d) > 1e-12 else _perp(x_prev, z[i], y_prev)
                if x @ x_prev < 0:
                    x = -x
        M.append(make_transform(np.column_stack([x, np.cross(z[i], x), z[i]]), o))
        far.append(o_far)
        o_prev, x_prev, y_prev = o, x, np.cross(z[i], x)
    return np.stack(M), np.stack(far), notes


def _dh_params(T: np.ndarray, convention: DHConvention) -> tuple[float, float, float, float]:
    """(d, theta, a, alpha) of a link transform of DH (``Rz Tz Tx Rx``) or MDH (``Rx Tx Rz Tz``) form."""
    R, t = T[:3, :3], T[:3, 3]
    if convention is DHConvention.DH:
        theta, alpha = np.arctan2(R[1, 0], R[0, 0]), np.arctan2(R[2, 1], R[2, 2])
        return float(t[2]), float(theta), float(t[0] * np.cos(theta) + t[1] * np.sin(theta)), float(alpha)
    theta, alpha = np.arctan2(-R[0, 1], R[0, 0]), np.arctan2(-R[1, 2], R[2, 2])
    return float(-t[1] * np.sin(alpha) + t[2] * np.cos(alpha)), float(theta), float(t[0]), float(alpha)


def construct_dh(robot: Robot, convention: str | DHConvention,
                 parallel_tol_rad: float = 0.0) -> tuple[list[DHRow], np.ndarray, np.ndarray, list[str]]:
    """Rows, base pose, tool pose and notes of the geometric construction (see the module docstring)."""
    convention = parse_dh_convention(convention)
    M, far, notes = normal_frames(robot, parallel_tol_rad)
    n = robot.n_joints
    if convention is DHConvention.MDH:
        frames = M
    else:  # D_0 = M_0; D_i (i < n): on axis i+1 at the far foot, z of axis i+1, x of M_i; D_n = M_n
        frames = [M[0]]
        for i in range(1, n):
            R = np.column_stack([M[i][:3, 0], np.cross(M[i + 1][:3, 2], M[i][:3, 0]), M[i + 1][:3, 2]])
            frames.append(make_transform(R, far[i - 1]))
        frames.append(M[n])
        frames = np.stack(frames)
    rows = []
    for i, j in enumerate(robot.joints):
        d, theta, a, alpha = _dh_params(inv_se3(frames[i]) @ frames[i + 1], convention)
        rows.append(DHRow(name=j.name, d=d, theta=theta, a=a, alpha=alpha, type=j.type, limits=j.limits))
    return rows, frames[0], inv_se3(frames[n]) @ robot.T_home, notes


def _residual(robot_fit: Robot, T_ref: np.ndarray, Q: np.ndarray) -> tuple[float, float, float, float]:
    T = robot_fit.fk(Q)
    dp = np.linalg.norm(T[:, :3, 3] - T_ref[:, :3, 3], axis=1)
    dr = np.linalg.norm(log_so3(T[:, :3, :3] @ np.swapaxes(T_ref[:, :3, :3], -1, -2)), axis=1)
    return float(dp.max()), float(np.sqrt(np.mean(dp**2))), float(dr.max()), float(np.sqrt(np.mean(dr**2)))


def fit_dh(robot: Robot, convention: str | DHConvention = "dh", sample: np.ndarray | None = None, refine: bool = True,
           max_offset_m: float | None = None, parallel_tol_rad: float = 0.0, seed: int = 0) -> DHFit:
    """The DH (``"dh"``) or modified DH (``"mdh"``) table closest to ``robot`` and its FK residual.

    Args:
        robot: the (calibrated) POE robot.
        convention: ``"dh"`` or ``"mdh"``.
        sample: (m, n) joint values for the residual and the refinement (default: 500 uniform in the limits).
        refine: when the construction is not exact (residual > 1e-9 m), fit all table numbers plus base and
            tool poses by least squares over the sample (rotation weighted 1 m per rad).
        max_offset_m: rows whose |d| or |a| exceed this go into ``oversized`` with a note (near-parallel
            axes); default: twice the arm's reach (largest ‖p_tool‖ over the sample).
        parallel_tol_rad: treat consecutive axes closer than this as parallel, which keeps d and a at the size
            of the arm but makes the table approximate (no refinement then: it would undo it); 0: exact.
        seed: seed of the default sample.
    """
    convention = parse_dh_convention(convention)
    Q = (np.random.default_rng(seed).uniform(robot.limits[:, 0], robot.limits[:, 1], (500, robot.n_joints))
         if sample is None else np.asarray(sample, dtype=float))
    T_ref = robot.fk(Q)
    rows, T_base, T_tool, notes = construct_dh(robot, convention, parallel_tol_rad)
    res = _residual(robot_from_dh(rows, convention, T_base_link0=T_base, T_flange_tool=T_tool), T_ref, Q)
    refined = False
    if parallel_tol_rad > 0:
        notes.append(f"axes closer than {np.degrees(parallel_tol_rad):.3g} deg treated as parallel")
    elif refine and (res[0] > 1e-9 or res[2] > 1e-9):
        rows, T_base, T_tool = _refine(rows, T_base, T_tool, convention, T_ref, Q)
        res = _residual(robot_from_dh(rows, convention, T_base_link0=T_base, T_flange_tool=T_tool), T_ref, Q)
        refined = True
    if max_offset_m is None:
        max_offset_m = 2.0 * float(np.linalg.norm(T_ref[:, :3, 3], axis=1).max())
    big = [f"{r.name}: d = {r.d:.4g} m, a = {r.a:.4g} m" for r in rows if max(abs(r.d), abs(r.a)) > max_offset_m]
    if big:
        notes.append(f"near-parallel axes make the table ill-conditioned ({'; '.join(big)}; more than "
                     f"{max_offset_m:.3g} m, twice the arm's reach)")
    log.info("DH fit (%s) of %s: position residual max %.3g mm", convention, robot.name, res[0] * 1e3)
    return DHFit(convention.value, tuple(rows), T_base, T_tool, *res, n_configurations=len(Q), refined=refined,
                 notes=tuple(notes), oversized=tuple(big), max_offset_m=max_offset_m)


def _refine(rows: list[DHRow], T_base: np.ndarray, T_tool: np.ndarray, convention: DHConvention, T_ref: np.ndarray,
            Q: np.ndarray) -> tuple[list[DHRow], np.ndarray, np.ndarray]:
    from scipy.optimize import least_squares

    n = len(rows)
    x0 = np.concatenate([[v for r in rows for v in (r.d, r.theta, r.a, r.alpha)], np.zeros(12)])

    def unpack(x: np.ndarray) -> tuple[list[DHRow], np.ndarray, np.ndarray]:
        tab = x[: 4 * n].reshape(n, 4)
        new = [replace(r, d=t[0], theta=t[1], a=t[2], alpha=t[3]) for r, t in zip(rows, tab, strict=True)]
        return new, exp_se3(x[4 * n: 4 * n + 6]) @ T_base, T_tool @ exp_se3(x[4 * n + 6:])

    def f(x: np.ndarray) -> np.ndarray:
        r, b, t = unpack(x)
        T = robot_from_dh(r, convention, T_base_link0=b, T_flange_tool=t).fk(Q)
        rot = log_so3(T[:, :3, :3] @ np.swapaxes(T_ref[:, :3, :3], -1, -2))
        return np.concatenate([(T[:, :3, 3] - T_ref[:, :3, 3]).ravel(), rot.ravel()])

    sol = least_squares(f, x0, method="lm", xtol=1e-15, ftol=1e-15, max_nfev=200 * len(x0))
    return unpack(sol.x)
