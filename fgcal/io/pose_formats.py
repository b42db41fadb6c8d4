"""Tool poses in the formats robot controllers print, converted to T_base_tool [m] on load.

Declared in dataset.yaml (docs/hand-eye.md)::

    tool_poses:
      format: ur_rotvec        # quat_wxyz (default) | quat_xyzw | ur_rotvec | kuka_abc | abb_quat | fanuc_wpr
      units: mm                # m (default) | mm: of the x, y, z columns
      frame: T_base_tool       # T_base_tool (default: the tool's pose in the base frame) | T_tool_base
      angles: deg              # kuka_abc / fanuc_wpr only: deg (their default) | rad

========== ======================== ===================================================================
format     samples.csv columns      orientation
========== ======================== ===================================================================
quat_wxyz  x y z qw qx qy qz        unit quaternion, w first (fgcal's own)
quat_xyzw  x y z qx qy qz qw        unit quaternion, w last: ROS (geometry_msgs, tf2_echo), Eigen's coeffs(),
                                    scipy's as_quat, the TUM trajectory format
ur_rotvec  x y z rx ry rz           Universal Robots: rotation vector (axis · angle) [rad]
kuka_abc   x y z a b c              KUKA: A about z, B about y', C about x'' (R = Rz(A) Ry(B) Rx(C)) [deg]
abb_quat   x y z q1 q2 q3 q4        ABB RAPID orient: q1 = w, q2 = x, q3 = y, q4 = z
fanuc_wpr  x y z w p r              Fanuc: W about x, P about y, R about z, fixed axes
                                    (R = Rz(R) Ry(P) Rx(W)) [deg]
========== ======================== ===================================================================

Columns are read by name wherever they stand, so ``quat_xyzw`` and ``quat_wxyz`` read the same numbers from the
same header; the declared order is what :func:`columns_from_tool_poses` writes and what the frame check takes as
intended: the quaternion values pasted in the *other* order (x y z w under w-first names, or w x y z under
x-first names) are tried as alternative readings either way (:func:`alternative_readings`).

``frame: T_tool_base`` inverts every pose after the conversion. Everything inside fgcal is T_base_tool in
metres (T_a_b maps b-points into a).

Angles in the wrong unit are the commonest silent mistake with these columns, so the reader checks them
(:func:`check_angle_units`): a UR rotation vector longer than 2π is refused (degrees?); Euler angles in
degrees (the default of kuka_abc / fanuc_wpr) that all lie within ±π yet vary by more than
:data:`RADIAN_LIKE_SPREAD` look like radians and are refused unless ``angles:`` is declared; declared radians
beyond ±2π are refused (degrees?).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from fgcal import validate
from fgcal.errors import DatasetError
from fgcal.kinematics.lie import exp_so3, inv_se3, matrix_from_quat_wxyz

#: format -> its orientation columns (after x, y, z)
FORMATS: dict[str, tuple[str, ...]] = {
    "quat_wxyz": ("qw", "qx", "qy", "qz"),
    "quat_xyzw": ("qx", "qy", "qz", "qw"),
    "ur_rotvec": ("rx", "ry", "rz"),
    "kuka_abc": ("a", "b", "c"),
    "abb_quat": ("q1", "q2", "q3", "q4"),
    "fanuc_wpr": ("w", "p", "r"),
}
UNITS = {"m": 1.0, "mm": 1e-3}
FRAMES = ("T_base_tool", "T_tool_base")
#: the Euler-angle formats and the unit their controllers print
EULER_FORMATS = {"kuka_abc": "deg", "fanuc_wpr": "deg"}
ANGLE_UNITS = ("deg", "rad")
#: Euler "degrees" all within ±π that vary this much (in the unit as read) look like radians
RADIAN_LIKE_SPREAD = 0.3
#: how far past π a radian value printed with few decimals may be (3.142 for 180°)
RADIAN_ROUNDING = 5e-3


@dataclass(frozen=True)
class ToolPoseFormat:
    """How samples.csv spells the tool poses (``tool_poses:`` of dataset.yaml)."""

    format: str = "quat_wxyz"
    units: str = "m"
    frame: str = "T_base_tool"
    angles: str | None = None       # Euler formats: "deg" | "rad"; None: the format's own (deg), checked

    @property
    def angle_unit(self) -> str | None:
        """The unit the Euler-angle columns are read in (None for the other formats)."""
        return self.angles or EULER_FORMATS.get(self.format)

    @property
    def columns(self) -> tuple[str, ...]:
        return ("x", "y", "z", *FORMATS[self.format])

    @property
    def declared(self) -> bool:
        return self != ToolPoseFormat()


def parse_tool_pose_format(value: object, where: str) -> ToolPoseFormat:
    """The ``tool_poses:`` mapping of dataset.yaml; unknown keys or values raise :class:`DatasetError`."""
    if value is None:
        return ToolPoseFormat()
    if not isinstance(value, dict):
        raise DatasetError(f"{where}: expected a mapping with format, units, frame; got {value!r}")
    validate.allowed_keys(value, ("format", "units", "frame", "angles"), where, DatasetError)
    f = ToolPoseFormat(str(value.get("format", "quat_wxyz")), str(value.get("units", "m")),
                       str(value.get("frame", "T_base_tool")),
                       None if value.get("angles") is None else str(value["angles"]))
    for key, allowed in (("format", FORMATS), ("units", UNITS), ("frame", FRAMES)):
        if getattr(f, key) not in allowed:
            raise DatasetError(f"{where}.{key}: expected one of {list(allowed)}, got {getattr(f, key)!r}")
    if f.angles is not None:
        if f.format not in EULER_FORMATS:
            raise DatasetError(f"{where}.angles: only the Euler-angle formats {list(EULER_FORMATS)} take an angle "
                               f"unit; {f.format!r} has none")
        if f.angles not in ANGLE_UNITS:
            raise DatasetError(f"{where}.angles: expected one of {list(ANGLE_UNITS)}, got {f.angles!r}")
    return f


def check_angle_units(f: ToolPoseFormat, angles: np.ndarray, rows: np.ndarray | None = None,
                      where: str = "samples.csv") -> None:
    """Refuse orientation columns whose values do not fit their unit (see the module docstring)."""
    v = np.asarray(angles, float)
    if not len(v):
        return
    cols = " ".join(FORMATS[f.format])

    def line(k: int) -> str:
        return f"line {rows[k] if rows is not None else k}"

    if f.format == "ur_rotvec":
        norm = np.linalg.norm(v, axis=1)
        k = int(np.argmax(norm))
        if norm[k] > 2 * np.pi + 1e-9:
            raise DatasetError(f"{where} {line(k)}: rotation vector ({cols}) of length {norm[k]:.4g}, beyond 2π: "
                               "degrees? ur_rotvec is in radians, as UR controllers print it")
        return
    if f.format not in EULER_FORMATS:
        return
    k = np.unravel_index(int(np.argmax(np.abs(v))), v.shape)[0]
    if f.angle_unit == "rad" and np.abs(v).max() > 2 * np.pi + 1e-9:
        raise DatasetError(f"{where} {line(k)}: {cols} value {v.flat[np.argmax(np.abs(v))]:.4g} beyond ±2π with "
                           "tool_poses.angles: rad declared: degrees?")
    spread = float((v.max(axis=0) - v.min(axis=0)).max())
    if f.angles is None and np.abs(v).max() <= np.pi + RADIAN_ROUNDING and spread > RADIAN_LIKE_SPREAD:
        raise DatasetError(f"{where}: every {cols} value lies within ±π (largest |value| {np.abs(v).max():.4g}) "
                           f"yet they vary by up to {spread:.3g}: these look like radians, but {f.format} angles "
                           "are degrees; declare tool_poses: {angles: rad} in dataset.yaml (or {angles: deg} if "
                           "they really are degrees)")


def _rx(a: np.ndarray) -> np.ndarray:
    return exp_so3(np.stack([a, 0 * a, 0 * a], axis=-1))


def _ry(a: np.ndarray) -> np.ndarray:
    return exp_so3(np.stack([0 * a, a, 0 * a], axis=-1))


def _rz(a: np.ndarray) -> np.ndarray:
    return exp_so3(np.stack([0 * a, 0 * a, a], axis=-1))


def rotations(fmt: str, values: np.ndarray, rows: np.ndarray | None = None, where: str = "samples.csv",
              angle_unit: str = "deg") -> np.ndarray:
    """(m, 3, 3) rotations from the orientation columns (m, k) of ``fmt`` (Euler angles in ``angle_unit``);
    bad quaternions raise DatasetError naming the line (``rows``: line numbers)."""
    v = np.asarray(values, float)
    if fmt == "quat_xyzw":                        # scalar last -> first, then as quat_wxyz
        fmt, v = "quat_wxyz", v[:, [3, 0, 1, 2]]
    if fmt in ("quat_wxyz", "abb_quat"):
        norm = np.linalg.norm(v, axis=1)
        bad = np.flatnonzero(np.abs(norm - 1) > 1e-3)
        if len(bad):
            line = rows[bad[0]] if rows is not None else bad[0]
            cols = ", ".join(FORMATS[fmt])
            raise DatasetError(f"{where} line {line}: quaternion ({cols}) has norm {norm[bad[0]]:.6g}, expected 1")
        return np.stack([matrix_from_quat_wxyz(q) for q in v])
    if fmt == "ur_rotvec":
        return exp_so3(v)
    a = np.radians(v) if angle_unit == "deg" else v
    if fmt == "kuka_abc":
        return _rz(a[:, 0]) @ _ry(a[:, 1]) @ _rx(a[:, 2])
    if fmt == "fanuc_wpr":
        return _rz(a[:, 2]) @ _ry(a[:, 1]) @ _rx(a[:, 0])
    raise DatasetError(f"{where}: unknown tool pose format {fmt!r}; expected one of {list(FORMATS)}")


def tool_poses_from_columns(f: ToolPoseFormat, values: np.ndarray, rows: np.ndarray | None = None,
                            where: str = "samples.csv") -> np.ndarray:
    """(m, 4, 4) T_base_tool [m] from the (m, 3 + k) columns ``f.columns`` of samples.csv."""
    v = np.asarray(values, float)
    check_angle_units(f, v[:, 3:], rows, where)
    return _poses(f, v, rows, where)


@dataclass(frozen=True)
class AlternativeReading:
    """The tool poses as they would be under a common column mistake (for the hand-eye frame check).

    Attributes:
        what: the mistake in words; fix: what to declare or change; T_base_tool: (m, 4, 4) [m].
    """

    what: str
    fix: str
    T_base_tool: np.ndarray


#: quaternion-order mistakes: (the values as pasted, the order the names say, the fix)
_QUAT_MISTAKES = (("x y z w", "w x y z", "the values are in x y z w order (as ROS prints them): rename those columns "
                   "qx, qy, qz, qw, in the order they stand"),
                  ("w x y z", "x y z w", "the values are in w x y z order: rename those columns qw, qx, qy, qz, in "
                   "the order they stand"))


def _quaternion_mistakes(f: ToolPoseFormat, v: np.ndarray) -> list[AlternativeReading]:
    """quat_wxyz / quat_xyzw: the four values pasted in one order under column names in the other, both ways.
    Column k of the declared order holds component ``pasted[k]``: e.g. ROS's x y z w under qw qx qy qz."""
    declared = FORMATS[f.format]                                        # the names in v[:, 3:], in order
    out = []
    for pasted, named, fix in _QUAT_MISTAKES:
        names = [f"q{c}" for c in named.split()]                        # the names in the order they stand
        holds = dict(zip(pasted.split(), names, strict=True))          # component -> the column it was pasted in
        w = v.copy()
        w[:, 3:] = v[:, [3 + declared.index(holds[n[1]]) for n in declared]]
        out.append(AlternativeReading(f"the quaternion values pasted {pasted} under the names {' '.join(names)}",
                                      fix, _poses(f, w)))
    return out


def alternative_readings(f: ToolPoseFormat, values: np.ndarray) -> list[AlternativeReading]:
    """The same (m, 3 + k) columns read under the orientation mistakes users make with ``f.format``:
    quaternion values pasted x y z w under w-first column names and w x y z under x-first ones (quat_wxyz,
    quat_xyzw); ABB q1..q4 written x y z w; KUKA A B C given as Fanuc W P R and the reverse."""
    v = np.asarray(values, float)
    cols = " ".join(FORMATS[f.format])
    with np.errstate(all="ignore"):
        if f.format in ("quat_wxyz", "quat_xyzw"):
            return _quaternion_mistakes(f, v)
        if f.format == "abb_quat":
            xyzw = v.copy()
            xyzw[:, 3:] = v[:, [6, 3, 4, 5]]          # the values were x y z w under the w-first names
            return [AlternativeReading(f"the quaternion columns ({cols}) read as x y z w",
                                       "write the quaternion w first (w x y z; ROS and Eigen print x y z w)",
                                       _poses(f, xyzw))]
        if f.format in EULER_FORMATS:
            other = "fanuc_wpr" if f.format == "kuka_abc" else "kuka_abc"
            names = " ".join(FORMATS[other])
            return [AlternativeReading(f"the angles ({cols}) read as {other} ({names})",
                                       f"declare tool_poses: {{format: {other}}} and name the columns {names}",
                                       _poses(replace(f, format=other), v))]
    return []


def _poses(f: ToolPoseFormat, v: np.ndarray, rows: np.ndarray | None = None, where: str = "samples.csv"
           ) -> np.ndarray:
    """(m, 4, 4) T_base_tool [m] of the (m, 3 + k) columns under ``f`` (bad quaternions named by line)."""
    T = np.tile(np.eye(4), (len(v), 1, 1))
    T[:, :3, :3] = rotations(f.format, v[:, 3:], rows, where, f.angle_unit or "deg")
    T[:, :3, 3] = v[:, :3] * UNITS[f.units]
    return inv_se3(T) if f.frame == "T_tool_base" else T


def columns_from_tool_poses(f: ToolPoseFormat, T_base_tool: np.ndarray) -> np.ndarray:
    """The inverse of :func:`tool_poses_from_columns` (for writing test data and exporters): (m, 3 + k)."""
    from fgcal.kinematics.lie import log_so3, quat_wxyz_from_matrix

    T = np.asarray(T_base_tool, float)
    T = inv_se3(T) if f.frame == "T_tool_base" else T
    R, p = T[:, :3, :3], T[:, :3, 3] / UNITS[f.units]
    if f.format in ("quat_wxyz", "abb_quat", "quat_xyzw"):
        o = np.stack([quat_wxyz_from_matrix(r) for r in R])
        o = o[:, [1, 2, 3, 0]] if f.format == "quat_xyzw" else o
    elif f.format == "ur_rotvec":
        o = log_so3(R)
    else:
        # ZYX Euler angles of R = Rz(a) Ry(b) Rx(c)
        a = np.arctan2(R[:, 1, 0], R[:, 0, 0])
        b = np.arcsin(np.clip(-R[:, 2, 0], -1, 1))
        c = np.arctan2(R[:, 2, 1], R[:, 2, 2])
        abc = np.stack([a, b, c], axis=1)
        abc = np.degrees(abc) if f.angle_unit == "deg" else abc
        o = abc if f.format == "kuka_abc" else abc[:, ::-1]   # Fanuc: W (x), P (y), R (z)
    return np.concatenate([p, o], axis=1)
