"""Serial robots in product-of-exponentials (POE) form: the model, forward kinematics and Jacobians.

A robot with n joints is n twists ``ξ_i = [ω_i, v_i]`` expressed in the base frame at q = 0 plus the
home pose ``T_st(0) = T_base_tool(q = 0) = exp(ξ_st)``; forward kinematics is the paper's eq. (6)::

    T_base_tool(q) = exp(ξ_1 q_1) ··· exp(ξ_n q_n) · T_st(0)

Twists have 6 free numbers each (‖ω‖ need not be 1, ω·v need not be 0), as in He et al.'s error
model; a revolute joint has ω ≠ 0, a prismatic joint ω = 0 and v its unit direction.
Gravity compliance (optional): with a mass model (:class:`fgcal.kinematics.gravity.MassModel`) and per-joint
compliances ``c`` [rad/Nm], every kinematic function uses the effective joint angles
``q_eff = q + c ⊙ τ(q)`` (τ the gravity torque of the mass model), so a loaded calibrated robot predicts the
real pose from the joint readings alone. Periodic joint errors (optional, :mod:`fgcal.kinematics.periodic`):
``joint_periodic`` (n, K, 2) sine / cosine amplitudes [rad] add ``Σ_k a_jk sin(k q_j) + b_jk cos(k q_j)``.
This module is pure math: loading and saving robot files lives in :mod:`fgcal.io.robot_file`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from fgcal.errors import InputError
from fgcal.kinematics.chain import identification_jacobian, prefix_products, space_jacobian
from fgcal.kinematics.gravity import MassModel, gravity_torque
from fgcal.kinematics.lie import check_transform, exp_se3, inv_se3, log_se3
from fgcal.kinematics.periodic import check_coefficients, periodic_error

JOINT_TYPES = ("revolute", "prismatic")


@dataclass(frozen=True)
class Joint:
    """One joint: its twist ``[ω, v]`` in the base frame at q = 0, type and limits [rad] or [m].

    ``velocity`` [rad/s or m/s] and ``effort`` [Nm or N] are the joint's rated maxima when the robot file gives
    them (None: unknown); kinematics ignores them, URDF exports write them into ``<limit>``.
    """

    name: str
    type: str
    twist: np.ndarray
    limits: tuple[float, float] = (-np.pi, np.pi)
    velocity: float | None = None
    effort: float | None = None

    def __post_init__(self) -> None:
        twist = np.asarray(self.twist, dtype=float)
        if twist.shape != (6,):
            raise InputError(f"joint {self.name!r}: twist must have 6 numbers [ω, v], got shape {twist.shape}")
        if not np.all(np.isfinite(twist)):
            raise InputError(f"joint {self.name!r}: twist has NaN or inf: {twist.tolist()}")
        if self.type not in JOINT_TYPES:
            raise InputError(f"joint {self.name!r}: type must be one of {JOINT_TYPES}, got {self.type!r}")
        if self.type == "revolute" and np.linalg.norm(twist[:3]) < 1e-9:
            raise InputError(f"joint {self.name!r}: a revolute joint needs ω ≠ 0, got ω = {twist[:3].tolist()}")
        if self.type == "prismatic" and np.linalg.norm(twist) < 1e-9:
            raise InputError(f"joint {self.name!r}: a prismatic joint needs v ≠ 0, got a zero twist")
        lo, hi = (float(x) for x in self.limits)
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise InputError(f"joint {self.name!r}: limits must be finite with lower < upper, got {self.limits}")
        for key in ("velocity", "effort"):
            value = getattr(self, key)
            if value is not None and not (np.isfinite(value) and value > 0):
                raise InputError(f"joint {self.name!r}: {key} must be a finite number > 0 (or absent), got {value!r}")
            object.__setattr__(self, key, None if value is None else float(value))
        twist.setflags(write=False)
        object.__setattr__(self, "twist", twist)
        object.__setattr__(self, "limits", (lo, hi))


@dataclass(frozen=True)
class Robot:
    """A serial robot in POE form.

    Attributes:
        name: short name (e.g. ``"ur5"``).
        joints: base-to-tool joints.
        T_home: (4, 4) ``T_base_tool`` at q = 0, i.e. ``T_st(0)``; translation in metres.
        source: free text saying where the numbers come from.
        compliance: (n,) gravity compliance per joint [rad/Nm] or None (rigid); needs ``mass_model``.
        mass_model: link masses / COMs used for the gravity torques, or None.
        joint_periodic: (n, K, 2) periodic joint errors [rad] (:mod:`fgcal.kinematics.periodic`) or None.
    """

    name: str
    joints: tuple[Joint, ...]
    T_home: np.ndarray
    source: str = ""
    extra: dict = field(default_factory=dict, compare=False, repr=False)
    compliance: np.ndarray | None = field(default=None, compare=False)
    mass_model: MassModel | None = field(default=None, compare=False, repr=False)
    joint_periodic: np.ndarray | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        T = check_transform(self.T_home, f"robot {self.name!r}: home pose")
        if len(self.joints) == 0:
            raise InputError(f"robot {self.name!r}: needs at least one joint")
        T = T.copy()
        T.setflags(write=False)
        object.__setattr__(self, "T_home", T)
        object.__setattr__(self, "joints", tuple(self.joints))
        self._check_compliance()
        if self.joint_periodic is not None:
            object.__setattr__(self, "joint_periodic", check_coefficients(
                self.joint_periodic, len(self.joints), f"robot {self.name!r}: joint_periodic"))

    def _check_compliance(self) -> None:
        n = len(self.joints)
        if self.mass_model is not None and self.mass_model.n_joints != n:
            raise InputError(f"robot {self.name!r}: mass model has {self.mass_model.n_joints} links for {n} joints")
        if self.compliance is None:
            return
        c = np.asarray(self.compliance, dtype=float)
        if c.shape != (n,) or not np.all(np.isfinite(c)):
            raise InputError(f"robot {self.name!r}: compliance must be {n} finite numbers [rad/Nm], got {c.tolist()}")
        if np.any(c != 0) and self.mass_model is None:
            raise InputError(f"robot {self.name!r}: a non-zero compliance needs a mass model (gravity torques)")
        c = c.copy()
        c.setflags(write=False)
        object.__setattr__(self, "compliance", c)

    @property
    def has_compliance(self) -> bool:
        """True when a non-zero compliance (and so a mass model) is set."""
        return self.compliance is not None and bool(np.any(self.compliance != 0))

    @property
    def has_periodic(self) -> bool:
        """True when non-zero periodic joint errors are set."""
        return self.joint_periodic is not None and bool(np.any(self.joint_periodic != 0))

    def effective_joints(self, q: np.ndarray, torque: np.ndarray | None = None) -> np.ndarray:
        """Joint angles the kinematics see: ``q + c ⊙ τ(q) + Δq_periodic(q)`` (each term when set; same shape).
        ``torque``: τ(q) of this robot's mass model when the caller has it (read only with a compliance)."""
        Q, single = self._check_q(q)
        Q = self._effective(Q, None if torque is None else np.asarray(torque, float).reshape(Q.shape))
        return Q[0] if single else Q

    def _effective(self, Q: np.ndarray, torque: np.ndarray | None = None) -> np.ndarray:
        """:meth:`effective_joints` of joint values already checked by :meth:`_check_q` ((m, n))."""
        out = Q
        if self.has_compliance:
            tau = gravity_torque(self.mass_model, Q) if torque is None else torque
            out = out + self.compliance[None] * tau
        if self.has_periodic:
            out = out + periodic_error(self.joint_periodic, Q)
        return out

    # ---- views -------------------------------------------------------------------------------
    @property
    def n_joints(self) -> int:
        return len(self.joints)

    @property
    def twists(self) -> np.ndarray:
        """(n, 6) joint twists ``[ω, v]`` in the base frame."""
        return np.stack([j.twist for j in self.joints])

    @property
    def joint_names(self) -> list[str]:
        return [j.name for j in self.joints]

    @property
    def limits(self) -> np.ndarray:
        """(n, 2) lower / upper joint limits [rad] or [m]."""
        return np.array([j.limits for j in self.joints])

    @property
    def xi_st(self) -> np.ndarray:
        """(6,) twist of the home pose: ``T_home = exp(ξ_st)``."""
        return log_se3(self.T_home)

    @property
    def n_parameters(self) -> int:
        """Number of POE parameters 6n + 6 (twists, then ξ_st)."""
        return 6 * self.n_joints + 6

    def parameters(self) -> np.ndarray:
        """(6n + 6,) parameter vector ``[ξ_1, …, ξ_n, ξ_st]`` (the paper's eq. 28 ordering)."""
        return np.concatenate([self.twists.ravel(), self.xi_st])

    def parameter_names(self) -> list[str]:
        """Names of the entries of :meth:`parameters`, e.g. ``"shoulder_pan.wx"``, ``"home.vz"``."""
        comps = ("wx", "wy", "wz", "vx", "vy", "vz")
        return [f"{n}.{c}" for n in [*self.joint_names, "home"] for c in comps]

    def with_parameters(self, params: np.ndarray, name: str | None = None, source: str | None = None) -> Robot:
        """A copy with twists and home pose taken from a ``(6n + 6,)`` parameter vector."""
        params = np.asarray(params, dtype=float)
        if params.shape != (self.n_parameters,):
            raise InputError(f"expected {self.n_parameters} parameters, got shape {params.shape}")
        tw = params[: 6 * self.n_joints].reshape(-1, 6)
        joints = tuple(replace(j, twist=t) for j, t in zip(self.joints, tw, strict=True))
        return replace(self, joints=joints, T_home=exp_se3(params[-6:]),
                       name=self.name if name is None else name,
                       source=self.source if source is None else source)

    def with_twists(self, twists: np.ndarray, T_home: np.ndarray | None = None, *, checked: bool = True,
                    **fields: object) -> Robot:
        """A copy with new (n, 6) twists (optionally a new home pose and other ``fields``, e.g. ``compliance``).

        ``checked`` False (internal: ``ErrorModel.apply(..., checked=False)``, a solver's trial steps and fold
        scores) skips what a move of this already validated robot does not break in practice — the rigidity of a
        home pose that is a product of rigid transforms, the joints' names, types and limits, a revolute twist's
        non-zero ω (a chart can zero it: a gain of -1) — and still refuses NaN or inf twists or home pose, a
        compliance without a mass model and malformed periodic coefficients. Everything a user gives or gets (robot
        files, the constructor, :meth:`~fgcal.kinematics.error_model.ErrorModel.apply` by default, a result's
        robot) is checked in full.
        """
        twists = np.asarray(twists, dtype=float)
        if twists.shape != (self.n_joints, 6):
            raise InputError(f"expected twists of shape ({self.n_joints}, 6), got {twists.shape}")
        if checked:
            joints = tuple(replace(j, twist=t) for j, t in zip(self.joints, twists, strict=True))
            return replace(self, joints=joints, T_home=self.T_home if T_home is None else T_home, **fields)
        return self._moved(twists, T_home, fields)

    def _moved(self, twists: np.ndarray, T_home: np.ndarray | None, fields: dict) -> Robot:
        """:meth:`with_twists` with ``checked=False``: a copy of this robot's fields (no constructor), its arrays
        read-only as the constructor leaves them."""
        unknown = set(fields) - (set(self.__dataclass_fields__) - {"joints"})
        if unknown:     # (``joints``: the checked copy's replace() refuses it twice given, too)
            raise TypeError(f"Robot.with_twists: fields it cannot set: {sorted(unknown)}")
        T = self.T_home if T_home is None else np.array(T_home, dtype=float)
        if T.shape != (4, 4) or not (np.all(np.isfinite(twists)) and np.all(np.isfinite(T))):
            raise InputError(f"robot {self.name!r}: twists or home pose with NaN or inf (or a home pose not 4 x 4)")
        T.setflags(write=False)
        joints = []
        for j, t in zip(self.joints, twists, strict=True):
            joint = object.__new__(Joint)
            joint.__dict__.update(j.__dict__)
            t = t.copy()
            t.setflags(write=False)
            joint.__dict__["twist"] = t
            joints.append(joint)
        out = object.__new__(Robot)
        out.__dict__.update(self.__dict__)
        out.__dict__.update(fields, joints=tuple(joints), T_home=T)
        out._check_compliance()
        if out.joint_periodic is not None and "joint_periodic" in fields:
            out.__dict__["joint_periodic"] = check_coefficients(
                out.joint_periodic, len(joints), f"robot {self.name!r}: joint_periodic")
        return out

    # ---- kinematics --------------------------------------------------------------------------
    def _check_q(self, q: np.ndarray) -> tuple[np.ndarray, bool]:
        q = np.asarray(q, dtype=float)
        single = q.ndim == 1
        Q = q[None] if single else q
        if Q.ndim != 2 or Q.shape[1] != self.n_joints:
            raise InputError(f"robot {self.name!r} has {self.n_joints} joints: expected joint values of shape "
                             f"({self.n_joints},) or (m, {self.n_joints}), got {q.shape}")
        if not np.all(np.isfinite(Q)):
            bad = np.argwhere(~np.isfinite(Q))[0]
            raise InputError(f"joint values contain NaN or inf (row {bad[0]}, joint {bad[1] + 1})")
        return Q, single

    def fk(self, q: np.ndarray) -> np.ndarray:
        """Forward kinematics (eq. 6): q (n,) -> (4, 4) ``T_base_tool``; Q (m, n) -> (m, 4, 4)."""
        Q, single = self._check_q(q)
        Q = self._effective(Q)
        T = prefix_products(self.twists, Q)[:, -1] @ self.T_home
        return T[0] if single else T

    def space_jacobian(self, q: np.ndarray) -> np.ndarray:
        """Space Jacobian: q (n,) -> (6, n); Q (m, n) -> (m, 6, n), with ``[ω, v]`` rows.

        Column i is ``Ad(exp(ξ_1 q_1) ··· exp(ξ_{i-1} q_{i-1})) ξ_i``, so that
        ``(dT/dq_i) T⁻¹ = hat(J[:, i])`` (with compliance: evaluated at the effective joint angles, i.e. the
        Jacobian w.r.t. ``q_eff``).
        """
        Q, single = self._check_q(q)
        Q = self._effective(Q)
        J = space_jacobian(self.twists, prefix_products(self.twists, Q))
        return J[0] if single else J

    def identification_jacobian(self, q: np.ndarray, joint_offsets: bool = False) -> np.ndarray:
        """He et al.'s identification Jacobian (eqs. 12–28): q (n,) -> (6, 6n + 6); Q (m, n) -> (m, 6, 6n + 6).

        Maps a parameter error ``x = [δξ_1, …, δξ_n, δξ_st]`` (eq. 28; additive on the twists and on
        ξ_st) to the space-frame pose error ``y = log(T_a T_n⁻¹)^∨`` (eq. 22) to first order. Block i is
        ``Ad(∏_{k<i} exp(ξ_k q_k)) A_i`` with ``A_i = q_i · J_left(q_i ξ_i)`` (eq. 13, any ‖ω_i‖), and the
        last block ``Ad(∏_k exp(ξ_k q_k)) J_left(ξ_st)`` (eq. 19).

        With ``joint_offsets=True`` the 7n + 6 column form of eq. (24) is returned instead:
        ``[δξ_1, δq_1, …, δξ_n, δq_n, δξ_st]``, where the δq_i column is the space-Jacobian column.
        """
        Q, single = self._check_q(q)
        Q = self._effective(Q)
        J = identification_jacobian(self.twists, self.xi_st, Q, prefix_products(self.twists, Q), joint_offsets)
        return J[0] if single else J

    def within_limits(self, q: np.ndarray) -> np.ndarray:
        """Boolean per configuration: all joints inside their limits."""
        Q, single = self._check_q(q)
        lim = self.limits
        ok = np.all((Q >= lim[:, 0]) & (Q <= lim[:, 1]), axis=1)
        return ok[0] if single else ok

    # ---- I/O (delegated) ---------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write this robot as a robot file (``format: fgcal-robot/1``), atomically.

        The writer is :func:`fgcal.io.save_robot`, registered by :mod:`fgcal.io.robot_file` when it is
        imported (``import fgcal`` does): kinematics does not import the io layer.
        """
        if _ROBOT_WRITER is None:
            raise RuntimeError("no robot-file writer registered: import fgcal (or fgcal.io.robot_file) first")
        return _ROBOT_WRITER(self, path)


#: the robot-file writer (:func:`fgcal.io.robot_file.save_robot`), set by :func:`register_robot_writer`
_ROBOT_WRITER = None


def register_robot_writer(writer) -> None:  # noqa: ANN001 - Callable[[Robot, str | Path], Path]
    """Let :meth:`Robot.save` call ``writer(robot, path)`` (the io layer registers its writer here)."""
    global _ROBOT_WRITER
    _ROBOT_WRITER = writer


def pose_error_space(T_measured: np.ndarray, T_model: np.ndarray) -> np.ndarray:
    """Space-frame pose error ``log(T_a T_n⁻¹)^∨`` (the paper's eq. 10): (..., 4, 4) pairs -> (..., 6)."""
    return log_se3(np.asarray(T_measured) @ inv_se3(np.asarray(T_model)))


#: rounding of one evaluation of Σ‖pose_error_space‖², in units of eps: the summation of the squares plus the
#: forward kinematics' own rounding (about eps x the pose size per residual component), with a margin of 16
_COST_ROUNDING_EPS = 16.0


def pose_cost_rounding(cost: float, T_measured: np.ndarray) -> float:
    """How much two evaluations of ``cost = Σ‖pose_error_space(T_measured, ·)‖²`` may differ by rounding alone
    (absolute, rad² + m²).

    A step whose cost is lower by less than this did not lower the cost: comparing costs exactly lets the last
    bits of floating point (which differ between CPUs and BLAS builds) decide whether a step counts.
    """
    if not np.isfinite(cost) or cost < 0:
        return 0.0
    T = np.asarray(T_measured)
    n = T.shape[0] * 6
    scale = max(1.0, float(np.max(np.abs(T[:, :3, 3]))) if len(T) else 1.0)
    return float(_COST_ROUNDING_EPS * np.finfo(float).eps * (cost + np.sqrt(cost * n) * scale))


def revolute_twist(axis: Sequence[float], point: Sequence[float]) -> np.ndarray:
    """Twist ``[ω, -ω × p]`` of a revolute joint with direction ``axis`` through ``point`` [m]."""
    w = np.asarray(axis, dtype=float)
    return np.concatenate([w, -np.cross(w, np.asarray(point, dtype=float))])


def prismatic_twist(direction: Sequence[float]) -> np.ndarray:
    """Twist ``[0, d]`` of a prismatic joint moving along ``direction``."""
    return np.concatenate([np.zeros(3), np.asarray(direction, dtype=float)])
