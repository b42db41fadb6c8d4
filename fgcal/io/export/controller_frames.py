"""Tool and base frames for robot controllers: KUKA KRL ``FRAME`` (X Y Z A B C) and ABB RAPID ``tooldata`` /
``wobjdata``, each with a reader for the round trip.

KUKA (a ``.dat`` data list)::

    DEFDAT FGCAL_FRAMES PUBLIC
    DECL GLOBAL FRAME FGCAL_TOOL_CAM={X 1.5,Y 60.0,Z 40.0,A 0.1,B -0.2,C 179.9}
    ENDDAT

X Y Z [mm], A B C [deg] with KUKA's convention ``R = Rz(A) · Ry(B) · Rx(C)`` (A about z, then B about the new y,
then C about the new x; A, C in (-180, 180], B in [-90, 90]). A tool frame goes into ``$TOOL_DATA[n]``
(relative to the flange), a base frame into ``$BASE_DATA[n]`` (relative to ``$WORLD``).

ABB (a RAPID module)::

    MODULE fgcal_frames
      PERS tooldata fgcal_tool_cam:=[TRUE,[[x,y,z],[q1,q2,q3,q4]],[0.001,[0,0,0.001],[1,0,0,0],0,0,0]];
      PERS wobjdata fgcal_base_cam:=[FALSE,TRUE,"",[[x,y,z],[q1,q2,q3,q4]],[[0,0,0],[1,0,0,0]]];
    ENDMODULE

Positions [mm], orientations as unit quaternions ``q1 q2 q3 q4 = w x y z`` (q1 >= 0). A tooldata's ``tframe`` is
relative to the flange (tool0), robot-held; a wobjdata's ``uframe`` relative to the world frame, fixed in the
cell (``oframe`` identity). The tooldata's load is ABB's tool0 placeholder (0.001 kg): fgcal does not know the
tool's mass, so identify it (LoadIdentify) before moving with that tool.

Both controllers store these numbers as 32-bit floats (KRL ``REAL``, RAPID ``num``): about 7 significant digits,
so a 1 m offset keeps ~0.1 µm. The files carry enough decimals for the double-precision round trip (≤ 1e-9 m /
1e-9 rad), which the writers check by reading the file back.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fgcal.io.atomic import atomic_write_text
from fgcal.io.export.common import ExportError, ExportReport
from fgcal.kinematics.lie import log_so3, make_transform, matrix_from_quat_wxyz, quat_wxyz_from_matrix


@dataclass(frozen=True)
class ControllerFrame:
    """One frame for a controller: ``kind`` ``"tool"`` (relative to the flange) or ``"base"`` (relative to the
    world / robot base), its fgcal name (``T_tool_cam``) and ``T`` (4, 4) [m]."""

    name: str
    kind: str
    T: np.ndarray


def controller_frames(transforms: dict[str, np.ndarray]) -> list[ControllerFrame]:
    """The tool-mounted (``T_tool_X``) and cell-fixed (``T_base_X``) transforms of a result, tools first."""
    out = []
    for kind in ("tool", "base"):
        for name, T in transforms.items():
            x = name.removeprefix(f"T_{kind}_")
            if name.startswith(f"T_{kind}_") and x and "_" not in x and x not in ("tool", "base"):
                out.append(ControllerFrame(name, kind, np.asarray(T, float)))
    return out


# ---- KUKA ----------------------------------------------------------------------------------------------

def kuka_abc_from_matrix(R: np.ndarray) -> np.ndarray:
    """(3, 3) rotation -> KUKA ``[A, B, C]`` [deg] with ``R = Rz(A) Ry(B) Rx(C)``; at B = ±90 deg, C = 0."""
    R = np.asarray(R, float)
    cb = np.hypot(R[0, 0], R[1, 0])
    B = np.arctan2(-R[2, 0], cb)
    if cb > 1e-12:
        A, C = np.arctan2(R[1, 0], R[0, 0]), np.arctan2(R[2, 1], R[2, 2])
    else:                                              # gimbal lock: only A - C (B = +90) or A + C (B = -90) is known
        A, C = np.arctan2(-R[0, 1], R[1, 1]), 0.0
    return np.degrees([A, B, C])


def matrix_from_kuka_abc(abc_deg: np.ndarray) -> np.ndarray:
    """KUKA ``[A, B, C]`` [deg] -> (3, 3) ``Rz(A) Ry(B) Rx(C)``."""
    a, b, c = np.radians(np.asarray(abc_deg, float))
    ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    Rz = np.array([[ca, -sa, 0], [sa, ca, 0], [0, 0, 1]])
    Ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    Rx = np.array([[1, 0, 0], [0, cc, -sc], [0, sc, cc]])
    return Rz @ Ry @ Rx


def _krl_name(name: str) -> str:
    return ("FGCAL_" + name.removeprefix("T_")).upper()[:24]      # KRL names: at most 24 characters


def kuka_text(frames: list[ControllerFrame], title: str) -> str:
    """The KRL data list of ``frames`` (see the module docstring)."""
    lines = ["&ACCESS RVP", "&REL 1", "DEFDAT FGCAL_FRAMES PUBLIC", f"; fgcal: {title}",
             "; X Y Z [mm], A B C [deg], R = Rz(A) Ry(B) Rx(C). TOOL: relative to the flange, enter as $TOOL_DATA[n] "
             "(or Start-up > Calibrate > Tool > Numeric input);",
             "; BASE: relative to $WORLD, enter as $BASE_DATA[n] (or Start-up > Calibrate > Base > Numeric input)."]
    for f in frames:
        xyz = f.T[:3, 3] * 1e3
        abc = kuka_abc_from_matrix(f.T[:3, :3])
        body = ",".join(f"{k} {v:.9f}" for k, v in zip("XYZABC", [*xyz, *abc], strict=True))
        lines += [f"; {f.kind.upper()} {f.name}", f"DECL GLOBAL FRAME {_krl_name(f.name)}={{{body}}}"]
    return "\n".join([*lines, "ENDDAT", ""])


_KRL_FRAME = re.compile(r"^\s*DECL\s+(?:GLOBAL\s+)?FRAME\s+(\w+)\s*=\s*\{(.*)\}\s*$", re.IGNORECASE)


def read_kuka_frames(path: str | Path) -> dict[str, np.ndarray]:
    """Read the ``DECL FRAME NAME={X …,Y …,Z …,A …,B …,C …}`` lines of a KRL file -> {NAME: (4, 4) [m]}."""
    out = {}
    for i, line in enumerate(_read_lines(path), 1):
        m = _KRL_FRAME.match(line)
        if m is None:
            continue
        where = f"{path} line {i}"
        values = {}
        for item in m.group(2).split(","):
            parts = item.split()
            if len(parts) != 2 or parts[0].upper() not in "XYZABC" or parts[0].upper() in values:
                raise ExportError(f"{where}: {item.strip()!r}: expected one of X Y Z A B C and a number")
            values[parts[0].upper()] = _number(parts[1], where)
        missing = [k for k in "XYZABC" if k not in values]
        if missing:
            raise ExportError(f"{where}: FRAME {m.group(1)}: missing {', '.join(missing)}")
        R = matrix_from_kuka_abc([values[k] for k in "ABC"])
        out[m.group(1).upper()] = make_transform(R, np.array([values[k] for k in "XYZ"]) / 1e3)
    if not out:
        raise ExportError(f"{path}: no 'DECL FRAME NAME={{X …,Y …,Z …,A …,B …,C …}}' line")
    return out


def write_kuka_frames(frames: list[ControllerFrame], path: str | Path, title: str = "") -> ExportReport:
    """Write ``frames`` as a KRL data list and check that it reads back (see the module docstring)."""
    text = kuka_text(frames, title or "calibrated frames")
    return _write_checked(path, text, frames, "kuka-frames", lambda p: read_kuka_frames(p),
                          {f.name: _krl_name(f.name) for f in frames})


# ---- ABB -----------------------------------------------------------------------------------------------

#: ABB's tool0 load (mass [kg], centre of gravity [mm], axes of moment, inertia): a placeholder, see the docstring
ABB_PLACEHOLDER_LOAD = "[0.001,[0,0,0.001],[1,0,0,0],0,0,0]"


def _rapid_name(f: ControllerFrame) -> str:
    return ("fgcal_" + f.name.removeprefix("T_"))[:32]            # RAPID names: at most 32 characters


def _rapid_pose(T: np.ndarray) -> str:
    q = quat_wxyz_from_matrix(T[:3, :3])
    q = -q if q[0] < 0 else q
    xyz = ",".join(f"{v:.9f}" for v in T[:3, 3] * 1e3)
    return f"[[{xyz}],[{','.join(f'{v:.12f}' for v in q)}]]"


def abb_text(frames: list[ControllerFrame], title: str) -> str:
    """The RAPID module of ``frames``: tools as ``tooldata``, bases as ``wobjdata`` (see the module docstring)."""
    lines = ["MODULE fgcal_frames", f"  ! fgcal: {title}",
             "  ! positions [mm], quaternions q1 q2 q3 q4 = w x y z. tooldata: tframe relative to tool0 (the flange);",
             "  ! its load is a placeholder (0.001 kg): run LoadIdentify or enter the tool's mass before using it.",
             "  ! wobjdata: uframe relative to the world frame (= the robot base unless the cell moves it)."]
    for f in frames:
        if f.kind == "tool":
            lines.append(f"  PERS tooldata {_rapid_name(f)}:=[TRUE,{_rapid_pose(f.T)},{ABB_PLACEHOLDER_LOAD}];")
        else:
            lines.append(f'  PERS wobjdata {_rapid_name(f)}:=[FALSE,TRUE,"",{_rapid_pose(f.T)},[[0,0,0],[1,0,0,0]]];')
    return "\n".join([*lines, "ENDMODULE", ""])


_NUM = r"\s*([-+0-9.eE]+)\s*"
_POSE = rf"\[\s*\[{_NUM},{_NUM},{_NUM}\]\s*,\s*\[{_NUM},{_NUM},{_NUM},{_NUM}\]\s*\]"
_RAPID = re.compile(r"^\s*(?:PERS|VAR|CONST)\s+(tooldata|wobjdata)\s+(\w+)\s*:=\s*\[(.*)\]\s*;", re.IGNORECASE)


def read_abb_frames(path: str | Path) -> dict[str, tuple[str, np.ndarray]]:
    """Read the ``tooldata`` / ``wobjdata`` declarations of a RAPID file -> {name: (type, (4, 4) [m])}: a
    tooldata's ``tframe``, a wobjdata's ``uframe · oframe``."""
    out = {}
    for i, line in enumerate(_read_lines(path), 1):
        m = _RAPID.match(line)
        if m is None:
            continue
        where = f"{path} line {i}"
        poses = [_rapid_transform(p, where) for p in re.finditer(_POSE, m.group(3))]
        kind = m.group(1).lower()
        if (kind == "tooldata" and len(poses) != 1) or (kind == "wobjdata" and len(poses) != 2):
            raise ExportError(f"{where}: {kind} {m.group(2)}: expected {1 if kind == 'tooldata' else 2} pose(s) "
                              "[[x,y,z],[q1,q2,q3,q4]]")
        out[m.group(2)] = (kind, poses[0] if kind == "tooldata" else poses[0] @ poses[1])
    if not out:
        raise ExportError(f"{path}: no 'PERS tooldata NAME:=[…];' or 'PERS wobjdata NAME:=[…];' declaration")
    return out


def _rapid_transform(match: re.Match, where: str) -> np.ndarray:
    v = np.array([_number(s, where) for s in match.groups()])
    q = v[3:]
    if abs(np.linalg.norm(q) - 1) > 1e-6:
        raise ExportError(f"{where}: quaternion {q.tolist()}: norm {np.linalg.norm(q):.6g}, expected 1 "
                          "(q1..q4 = w x y z)")
    return make_transform(matrix_from_quat_wxyz(q / np.linalg.norm(q)), v[:3] / 1e3)


def write_abb_frames(frames: list[ControllerFrame], path: str | Path, title: str = "") -> ExportReport:
    """Write ``frames`` as a RAPID module and check that it reads back (see the module docstring)."""
    text = abb_text(frames, title or "calibrated frames")
    return _write_checked(path, text, frames, "abb-rapid", lambda p: {k: T for k, (_, T) in read_abb_frames(p).items()},
                          {f.name: _rapid_name(f) for f in frames})


# ---- shared --------------------------------------------------------------------------------------------

def _read_lines(path: str | Path) -> list[str]:
    try:
        return Path(path).read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise ExportError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ExportError(f"{path}: cannot read ({exc})") from None


def _number(text: str, where: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ExportError(f"{where}: {text!r} is not a number") from None
    if not np.isfinite(value):
        raise ExportError(f"{where}: {text!r} must be finite")
    return value


def _write_checked(path: str | Path, text: str, frames: list[ControllerFrame], fmt: str, read,  # noqa: ANN001
                   names: dict[str, str]) -> ExportReport:
    if not frames:
        raise ExportError(f"{path}: no tool (T_tool_X) or base (T_base_X) frame to write")
    if len(set(names.values())) != len(names):
        raise ExportError(f"{path}: frame names collide after shortening: {names}")
    atomic_write_text(path, text)
    back = read(path)
    dp = max(float(np.linalg.norm(back[names[f.name]][:3, 3] - f.T[:3, 3])) for f in frames)
    dr = max(float(np.linalg.norm(log_so3(back[names[f.name]][:3, :3] @ f.T[:3, :3].T))) for f in frames)
    if dp > 1e-9 or dr > 1e-9:
        raise ExportError(f"{path}: the written frames read back {dp:.3g} m / {dr:.3g} rad off (a bug: please "
                          "report it)")
    note = (f"read back to {dp * 1e3:.2g} mm / {np.degrees(dr):.2g} deg; the controller stores 32-bit floats "
            "(about 7 significant digits)")
    return ExportReport(path=Path(path), format=fmt, exact=True, notes=(note,))
