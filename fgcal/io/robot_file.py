"""Robot files (``format: fgcal-robot/1``): POE joints + home, or a DH / MDH table, or a URDF chain.

See docs/conventions.md ("Robot file"). Every problem raises :class:`fgcal.errors.RobotFileError` naming
the file and the field, e.g. ``ur5.yaml: joints[2].twist: expected 6 numbers, got shape (5,)``.
"""

from __future__ import annotations

import logging
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from fgcal import validate
from fgcal.errors import InputError, RobotFileError
from fgcal.io.atomic import atomic_write_text
from fgcal.io.yamlio import as_float_array, dump_yaml, pose_from_yaml, pose_to_yaml, read_yaml
from fgcal.kinematics.dh import DHRow, link_transform, robot_from_dh
from fgcal.kinematics.gravity import STANDARD_GRAVITY, MassModel
from fgcal.kinematics.robot import JOINT_TYPES, Joint, Robot, register_robot_writer

FORMAT = "fgcal-robot/1"
_DEFAULT_LIMITS = (-2 * np.pi, 2 * np.pi)


def load_robot(source: str | Path | dict, base_dir: str | Path | None = None) -> Robot:
    """Load a robot file (path) or an inline robot mapping (dict) into a :class:`Robot`.

    Args:
        source: path of a YAML robot file, or an already parsed mapping.
        base_dir: folder against which relative paths inside an inline mapping (``urdf:``) resolve.
    """
    if isinstance(source, dict):
        where, data = "robot", source
        base = Path(base_dir) if base_dir is not None else Path.cwd()
    else:
        path = Path(source)
        data = read_yaml(path, RobotFileError)
        where, base = str(path), path.parent
    try:
        robot = robot_from_mapping(data, where, base)
    except InputError as exc:  # a value rejected by the model itself: name the file
        raise RobotFileError(f"{where}: {exc}") from None
    names = [j.name for j in robot.joints]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise RobotFileError(f"{where}: joint name(s) {dup} used more than once; each joint needs its own name")
    for n in names:
        validate.text(n, f"{where}: joint name", RobotFileError, max_len=256)
    return robot


def robot_from_mapping(data: Any, where: str, base_dir: Path) -> Robot:
    """Build a :class:`Robot` from a parsed robot mapping; ``where`` names it in errors.

    Optional keys on top of the kinematics: ``mass_model`` (link masses / COMs, payload, gravity) and
    ``compliance`` (rad/Nm per joint), see :func:`_attach_gravity`; ``joint_periodic`` (periodic joint errors),
    see :func:`_attach_periodic`.
    """
    robot, frames = _kinematics_from_mapping(data, where, base_dir)
    robot = _attach_periodic(_attach_gravity(robot, data, where, frames), data, where)
    robot = _attach_calibration(robot, data, where)
    return _attach_tolerance(robot, data, where)


#: values of ``calibration.status`` (written by fgcal solve, see :mod:`fgcal.records.verdict`)
CALIBRATION_STATUSES = ("calibrated", "not converged", "not identifiable", "not trusted")
#: the keys of the ``calibration:`` block
CALIBRATION_KEYS = ("status", "method", "reasons", "predicted_position_error_mm", "solver_status")
#: the top-level keys of a robot file (any other is an error, :func:`fgcal.validate.allowed_keys`)
ROBOT_KEYS = ("format", "name", "source", "joints", "home", "dh", "mdh", "base", "tool", "urdf", "base_link",
              "tool_link", "mass_model", "compliance", "joint_periodic", "calibration", "calibration_tolerance")
#: the keys of the ``joint_periodic:`` block: n rows of K sine / cosine amplitudes [rad] (harmonics 1..K)
PERIODIC_KEYS = ("sin_rad", "cos_rad")
#: the keys of one ``joints:`` entry (``velocity`` [rad/s or m/s] and ``effort`` [Nm or N]: optional rated maxima)
JOINT_KEYS = ("name", "type", "twist", "limits", "velocity", "effort")
#: the keys of one ``dh:`` / ``mdh:`` row
DH_ROW_KEYS = ("name", "d", "theta", "a", "alpha", "type", "limits", "velocity", "effort")
#: largest magnitude of a twist number in a file (‖ω‖ is ~1 for a revolute joint, v = −ω × p is metres)
MAX_TWIST = 1e6


#: the keys of the optional ``calibration_tolerance:`` block: how far a calibration of this robot may move its tool
#: from the nominal model [mm] and the uniform scale it may find [-] before fgcal calls it NOT TRUSTED
#: (fgcal.solvers.core.trust.plausibility / target_scale; defaults there)
TOLERANCE_KEYS = ("position_mm", "scale")


def _attach_tolerance(robot: Robot, data: dict, where: str) -> Robot:
    """The optional ``calibration_tolerance:`` block into ``robot.extra["calibration_tolerance"]``."""
    if "calibration_tolerance" not in data:
        return robot
    w = f"{where}: calibration_tolerance"
    block = validate.mapping(data["calibration_tolerance"], w, RobotFileError, known=TOLERANCE_KEYS)
    tol = {k: validate.number(v, f"{w}.{k}", RobotFileError, positive=True) for k, v in block.items()}
    from dataclasses import replace

    return replace(robot, extra={**robot.extra, "calibration_tolerance": tol})


def _attach_calibration(robot: Robot, data: dict, where: str) -> Robot:
    """The optional ``calibration:`` block (status, reasons, method, ...) into ``robot.extra["calibration"]``;
    a robot that is not ``calibrated`` loads with a logged warning (it should not be deployed as is)."""
    if "calibration" not in data:
        return robot
    block = data["calibration"]
    w = f"{where}: calibration"
    if not isinstance(block, dict) or block.get("status") not in CALIBRATION_STATUSES:
        raise RobotFileError(f"{w}: expected a mapping with status one of {list(CALIBRATION_STATUSES)}, got "
                             f"{block!r}"[:300])
    validate.allowed_keys(block, CALIBRATION_KEYS, w, RobotFileError)
    reasons = block.get("reasons", [])
    if not isinstance(reasons, list) or not all(isinstance(r, str) for r in reasons):
        raise RobotFileError(f"{w}.reasons: expected a list of sentences")
    if block["status"] != "calibrated":
        logging.getLogger(__name__).warning("%s: this robot is %s: %s", where, block["status"],
                                            "; ".join(reasons) or "see its result folder")
    return replace(robot, extra={**robot.extra, "calibration": dict(block)})


def _kinematics_from_mapping(data: Any, where: str, base_dir: Path) -> tuple[Robot, np.ndarray | None]:
    """The robot without gravity terms, and the (n, 4, 4) DH link frames at q = 0 of a dh / mdh table."""
    if not isinstance(data, dict):
        raise RobotFileError(f"{where}: a robot file must be a mapping with 'joints' + 'home', 'dh', 'mdh' or "
                             f"'urdf', got {type(data).__name__}")
    fmt = data.get("format", FORMAT)
    if fmt != FORMAT:
        raise RobotFileError(f"{where}: format: expected {FORMAT!r}, got {fmt!r}")
    validate.allowed_keys(data, ROBOT_KEYS, where, RobotFileError)
    name = str(data.get("name", Path(where).stem))
    source = str(data.get("source", ""))
    kinds = [k for k in ("joints", "dh", "mdh", "urdf") if k in data]
    if len(kinds) != 1:
        raise RobotFileError(f"{where}: give exactly one of 'joints' (+ 'home'), 'dh', 'mdh' or 'urdf'; "
                             f"found {kinds or 'none'}")
    kind = kinds[0]
    if kind == "joints":
        if "home" not in data:
            raise RobotFileError(f"{where}: missing key 'home' (T_base_tool at q = 0, a pose mapping)")
        joints = _parse_joints(data["joints"], where)
        T_home = pose_from_yaml(data["home"], f"{where}: home", RobotFileError)
        return Robot(name=name, joints=joints, T_home=T_home, source=source), None
    if kind in ("dh", "mdh"):
        rows = _parse_dh_rows(data[kind], f"{where}: {kind}")
        T_base = _optional_pose(data, "base", where)
        T_tool = _optional_pose(data, "tool", where)
        frames, T = [], np.eye(4) if T_base is None else T_base
        for row in rows:
            T = T @ link_transform(row, 0.0, kind)
            frames.append(T)
        robot = robot_from_dh(rows, kind, name=name, source=source, T_base_link0=T_base, T_flange_tool=T_tool)
        rates = [_joint_rates(row, f"{where}: {kind}[{i}]") for i, row in enumerate(data[kind])]
        joints = tuple(replace(j, velocity=v, effort=e) for j, (v, e) in zip(robot.joints, rates, strict=True))
        return replace(robot, joints=joints), np.stack(frames)
    # urdf
    from fgcal.io.urdf import robot_from_urdf

    for key in ("base_link", "tool_link"):
        if key not in data:
            raise RobotFileError(f"{where}: 'urdf' needs '{key}' (the chain runs from base_link to tool_link)")
    urdf_path = Path(str(data["urdf"]))
    if not urdf_path.is_absolute():
        urdf_path = base_dir / urdf_path
    robot = robot_from_urdf(urdf_path, str(data["base_link"]), str(data["tool_link"]), name=name)
    return Robot(name=name, joints=robot.joints, T_home=robot.T_home, source=source or robot.source), None


_MASS_KEYS = ("source", "com_frame", "links", "payload", "gravity", "twists", "home")


def _attach_gravity(robot: Robot, data: dict, where: str, dh_frames: np.ndarray | None) -> Robot:
    """Parse the optional ``mass_model`` and ``compliance`` keys onto ``robot``.

    ``mass_model``: ``links`` (one ``{mass [kg], com [m]}`` per joint, base to tool; link i moves with joints
    1..i), ``com_frame`` (``dh``: each COM in its link's DH frame, only for ``dh`` / ``mdh`` robots; ``base``:
    in the base frame at q = 0, the default), ``payload`` (``{mass, com}``, COM in the tool frame),
    ``gravity`` (base frame [m/s²], default ``[0, 0, -9.80665]``), ``source``; ``twists`` + ``home``: the
    reference kinematics that move the links (fgcal writes them; default: this robot's own).
    ``compliance``: n numbers [rad/Nm].
    """
    n = robot.n_joints
    mm = None
    if "mass_model" in data:
        w = f"{where}: mass_model"
        spec = data["mass_model"]
        if not isinstance(spec, dict):
            raise RobotFileError(f"{w}: expected a mapping with links (+ com_frame, payload, gravity, source)")
        validate.allowed_keys(spec, _MASS_KEYS, w, RobotFileError)
        links = spec.get("links")
        if not isinstance(links, list) or len(links) != n:
            raise RobotFileError(f"{w}.links: expected a list of {n} links {{mass, com}} (one per joint), "
                                 f"got {links!r}"[:300])
        frame = spec.get("com_frame", "base")
        if frame not in ("base", "dh") or (frame == "dh" and dh_frames is None):
            raise RobotFileError(f"{w}.com_frame: expected 'base' or (for a dh / mdh table) 'dh', got {frame!r}")
        masses, coms = np.zeros(n), np.zeros((n, 3))
        for i, link in enumerate(links):
            masses[i], coms[i] = _mass_and_com(link, f"{w}.links[{i}]")
            if frame == "dh":
                coms[i] = dh_frames[i, :3, :3] @ coms[i] + dh_frames[i, :3, 3]
        pm, pc = _mass_and_com(spec["payload"], f"{w}.payload") if "payload" in spec else (0.0, np.zeros(3))
        g = (as_float_array(spec["gravity"], (3,), f"{w}.gravity", RobotFileError) if "gravity" in spec
             else np.array([0.0, 0.0, -STANDARD_GRAVITY]))
        tw = (as_float_array(spec["twists"], (n, 6), f"{w}.twists", RobotFileError) if "twists" in spec
              else robot.twists)
        Th = pose_from_yaml(spec["home"], f"{w}.home", RobotFileError) if "home" in spec else robot.T_home
        try:
            mm = MassModel(masses, coms, tw, Th, pm, pc, g, str(spec.get("source", "")))
        except InputError as exc:
            raise RobotFileError(f"{w}: {exc}") from None
    comp = None
    if "compliance" in data:
        comp = as_float_array(data["compliance"], (n,), f"{where}: compliance", RobotFileError)
        if np.any(comp != 0) and mm is None:
            raise RobotFileError(f"{where}: compliance: non-zero compliances need a 'mass_model' (gravity torques)")
    if mm is None and comp is None:
        return robot
    return replace(robot, mass_model=mm, compliance=comp)


def _attach_periodic(robot: Robot, data: dict, where: str) -> Robot:
    """Parse the optional ``joint_periodic: {sin_rad: [n][K], cos_rad: [n][K]}`` onto ``robot``: the true angle of
    joint j is ``q_j + Σ_k sin_rad[j][k-1] sin(k q_j) + cos_rad[j][k-1] cos(k q_j)`` (fgcal writes it for a model
    with ``+periodic``, :mod:`fgcal.kinematics.periodic`)."""
    if "joint_periodic" not in data:
        return robot
    w = f"{where}: joint_periodic"
    spec = data["joint_periodic"]
    if not isinstance(spec, dict):
        raise RobotFileError(f"{w}: expected a mapping {{sin_rad: [n][K], cos_rad: [n][K]}} [rad], got {spec!r}"[:300])
    validate.allowed_keys(spec, PERIODIC_KEYS, w, RobotFileError)
    missing = [k for k in PERIODIC_KEYS if k not in spec]
    if missing:
        raise RobotFileError(f"{w}: missing key(s) {missing} (one list of K amplitudes [rad] per joint each)")
    n = robot.n_joints
    sin = validate.float_array(spec["sin_rad"], (n, None), f"{w}.sin_rad", RobotFileError)
    cos = validate.float_array(spec["cos_rad"], sin.shape, f"{w}.cos_rad", RobotFileError)
    if sin.shape[1] < 1:
        raise RobotFileError(f"{w}.sin_rad: expected {n} rows of K >= 1 amplitudes [rad], got {sin.tolist()}")
    return replace(robot, joint_periodic=np.stack([sin, cos], axis=-1))


def _mass_and_com(value: Any, where: str) -> tuple[float, np.ndarray]:
    if isinstance(value, dict):
        validate.allowed_keys(value, ("mass", "com"), where, RobotFileError)
    if not isinstance(value, dict) or "mass" not in value:
        raise RobotFileError(f"{where}: expected a mapping {{mass: kg, com: [x, y, z] m}}, got {value!r}"[:300])
    mass = float(as_float_array(value["mass"], (), f"{where}.mass", RobotFileError))
    if mass < 0:
        raise RobotFileError(f"{where}.mass: expected a mass >= 0 kg, got {mass!r}")
    com = as_float_array(value.get("com", [0.0, 0.0, 0.0]), (3,), f"{where}.com", RobotFileError)
    return mass, com


def _optional_pose(data: dict, key: str, where: str) -> np.ndarray | None:
    return pose_from_yaml(data[key], f"{where}: {key}", RobotFileError) if key in data else None


def _parse_limits(value: Any, where: str) -> tuple[float, float]:
    lim = as_float_array(value, (2,), where, RobotFileError)
    if not lim[0] < lim[1]:
        raise RobotFileError(f"{where}: expected [lower, upper] with lower < upper, got {value!r}")
    return float(lim[0]), float(lim[1])


def _joint_rates(row: dict, where: str) -> tuple[float | None, float | None]:
    """The optional ``velocity`` [rad/s or m/s] and ``effort`` [Nm or N] of a joint row (None when absent)."""
    out = []
    for key in ("velocity", "effort"):
        if key not in row:
            out.append(None)
            continue
        value = float(as_float_array(row[key], (), f"{where}.{key}", RobotFileError))
        if not value > 0:
            raise RobotFileError(f"{where}.{key}: expected a rated maximum > 0, got {row[key]!r} (leave the key out "
                                 "when it is not known)")
        out.append(value)
    return out[0], out[1]


def _parse_type(row: dict, where: str) -> str:
    return validate.kind(row.get("type", "revolute"), tuple(JOINT_TYPES), f"{where}.type", RobotFileError)


def _parse_joints(value: Any, where: str) -> tuple[Joint, ...]:
    if not isinstance(value, list) or not value:
        raise RobotFileError(f"{where}: joints: expected a non-empty list of joints, got {value!r}")
    joints = []
    for i, row in enumerate(value):
        w = f"{where}: joints[{i}]"
        if not isinstance(row, dict):
            raise RobotFileError(f"{w}: expected a mapping with name, type, twist, limits; got {row!r}")
        validate.allowed_keys(row, JOINT_KEYS, w, RobotFileError)
        if "twist" not in row:
            raise RobotFileError(f"{w}: missing key 'twist' (6 numbers [ω, v] in the base frame at q = 0)")
        twist = as_float_array(row["twist"], (6,), f"{w}.twist", RobotFileError)
        if np.abs(twist).max() > MAX_TWIST:   # before any arithmetic: 1e300 overflows the joint's norms
            raise RobotFileError(f"{w}.twist: numbers must be within ±{MAX_TWIST:g} (ω [rad per joint unit], v [m]), "
                                 f"got {validate.show(twist.tolist())}")
        jtype = _parse_type(row, w)
        limits = _parse_limits(row["limits"], f"{w}.limits") if "limits" in row else _DEFAULT_LIMITS
        velocity, effort = _joint_rates(row, w)
        try:
            joints.append(Joint(str(row.get("name", f"joint{i + 1}")), jtype, twist, limits, velocity, effort))
        except InputError as exc:
            raise RobotFileError(f"{w}: {exc}") from None
    return tuple(joints)


def _parse_dh_rows(value: Any, where: str) -> list[DHRow]:
    if not isinstance(value, list) or not value:
        raise RobotFileError(f"{where}: expected a non-empty list of rows {{d, theta, a, alpha}}, got {value!r}")
    rows = []
    for i, row in enumerate(value):
        w = f"{where}[{i}]"
        if not isinstance(row, dict):
            raise RobotFileError(f"{w}: expected a mapping {{name, d, theta, a, alpha, type, limits}}, got {row!r}")
        validate.allowed_keys(row, DH_ROW_KEYS, w, RobotFileError)
        nums = {k: float(as_float_array(row.get(k, 0.0), (), f"{w}.{k}", RobotFileError))
                for k in ("d", "theta", "a", "alpha")}
        limits = _parse_limits(row["limits"], f"{w}.limits") if "limits" in row else _DEFAULT_LIMITS
        rows.append(DHRow(name=str(row.get("name", f"joint{i + 1}")), type=_parse_type(row, w),
                          limits=limits, **nums))
    return rows


def robot_to_mapping(robot: Robot) -> dict:
    """A robot as a ``fgcal-robot/1`` mapping (POE form, home as an exact matrix; mass model and compliance
    when set, the mass model with its reference kinematics so the gravity torques round-trip exactly)."""
    out = {
        "format": FORMAT,
        "name": robot.name,
        "source": robot.source,
        "joints": [{"name": j.name, "type": j.type, "twist": [float(x) for x in j.twist],
                    "limits": [float(x) for x in j.limits], **joint_rates_mapping(j)} for j in robot.joints],
        # the matrix form round-trips bit-exactly; xyz + quaternion would not
        "home": pose_to_yaml(robot.T_home, exact=True),
    }
    mm = robot.mass_model
    if mm is not None:
        out["mass_model"] = {
            "source": mm.source, "com_frame": "base",
            "links": [{"mass": float(m), "com": [float(x) for x in c]} for m, c in zip(mm.masses_kg, mm.coms_home_m,
                                                                                      strict=True)],
            "payload": {"mass": mm.payload_mass_kg, "com": [float(x) for x in mm.payload_com_tool_m]},
            "gravity": [float(x) for x in mm.gravity_base],
            "twists": [[float(x) for x in t] for t in mm.twists],
            "home": pose_to_yaml(mm.T_home, exact=True)}
    if robot.compliance is not None:
        out["compliance"] = [float(x) for x in robot.compliance]
    if robot.joint_periodic is not None:
        out["joint_periodic"] = {"sin_rad": robot.joint_periodic[..., 0].tolist(),
                                 "cos_rad": robot.joint_periodic[..., 1].tolist()}
    if robot.extra.get("calibration"):
        out["calibration"] = dict(robot.extra["calibration"])
    if robot.extra.get("calibration_tolerance"):
        out["calibration_tolerance"] = {k: float(v) for k, v in robot.extra["calibration_tolerance"].items()}
    return out


def joint_rates_mapping(joint: Joint) -> dict:
    """``{velocity, effort}`` of a joint for a robot file row, only the keys that are known."""
    return {k: float(getattr(joint, k)) for k in ("velocity", "effort") if getattr(joint, k) is not None}


def robot_text(robot: Robot) -> str:
    """The text of ``robot``'s robot file (what :func:`save_robot` writes)."""
    header = "# fgcal robot file: POE twists [ω, v] in the base frame at q = 0; home = T_base_tool(q = 0)\n"
    return header + dump_yaml(robot_to_mapping(robot))


def save_robot(robot: Robot, path: str | Path) -> Path:
    """Write ``robot`` as a robot file at ``path`` (atomic); returns the path."""
    return atomic_write_text(path, robot_text(robot))


register_robot_writer(save_robot)  # Robot.save(path) writes through this module
