"""Kinematic error models shared by every solver: one parameter vector, its Jacobian, gauge and priors.

Public API (stable; other modules build on it)::

    from fgcal.kinematics.error_model import ErrorModel, parse_model, MODEL_KINDS
    model = ErrorModel.from_name("dh+compliance", robot)     # or ErrorModel("dh", compliance=(1, 2), ...)
    model.name                      # "dh+compliance[2,3]" (canonical, recorded in results)
    model.free_twists               # True for plain "poe": the parameters are the twists themselves
    model.n_params                  # p; delta = np.zeros(p) is the reference robot
    model.parameter_names(robot)    # ["elbow.axis_a1", ..., "elbow.compliance"]; units: parameter_units()
    model.twists(robot, delta)      # (n, 6) twists of the chart point
    model.twist_jacobian(robot, delta)          # (6n, p) ∂ξ/∂δ
    model.effective_joints(robot, delta, Q)     # (m, n) q + θ + (c + δc) ⊙ τ(q)
    model.joint_parameter_jacobian(robot, delta, Q)   # (m, n, p) ∂q_eff/∂δ
    model.joint_jacobian(robot, delta, Q)       # (m, n, n) ∂q_eff/∂q = I + diag(c) ∂τ/∂q
    model.fk(robot, delta, Q)                   # (m, 4, 4) T_base_tool
    model.jacobian(robot, delta, Q)             # (m, 6, p) space frame: T(δ+dδ) T(δ)⁻¹ ≈ Exp(J dδ)
    model.apply(robot, delta)                   # -> Robot (offsets baked into twists, compliance set)
    model.gauge(robot, delta, base_free=True, tool_free=True)  # Gauge(delta (p,k), base (6,k), tool (6,k))
    model.prior_sigmas(robot, scale=1.0)        # (p,) std of a Gaussian prior on δ around the reference
    model.values(robot, delta)                  # dict of physical values (gains ppm, compliance µrad/Nm, ...)
    parse_model("dh+compliance[2,3]+payload")   # ModelSpec(kind, compliance, gains, payload, gravity, ...)
    parse_model("dh+periodic[1-6]x2")           # ModelSpec(..., periodic=(0, ..., 5), harmonics=2)
    parse_model("dh+periodic[1]k21")            # ModelSpec(..., periodic=(0,), harmonics=(21,)): harmonic 21 only
    parse_model("dh+periodic[1k17,5k3]")        # ModelSpec(..., pairs=((0, 17), (4, 3))): joint-harmonic pairs

Models (``kind``), each a chart (a minimal parametrisation) around a reference robot ``R`` (δ = 0 is ``R``):

* ``frames`` — no kinematic parameter: only the solver's base/tool-side transforms are estimated.
* ``offsets`` — one joint offset θ_i per joint: ``q_i -> q_i + θ_i``.
* ``dh`` — DH-equivalent minimal POE: each revolute joint stays a pure rotation axis (unit ``‖ω‖`` and zero
  pitch, i.e. its reference gain and pitch are kept) and its line moves with 4 numbers: the axis is tilted in
  its tangent plane, ``û = normalize(u + a1 b1 + a2 b2)``, and the line is moved perpendicular to itself,
  ``p = p0 + t1 b1 + t2 b2`` (b1, b2 ⊥ u, fixed per reference), ``ξ = s [û, −û × p + h û]`` with the reference
  gain s and pitch h. A joint offset is *not* a separate number: ``exp(ξ_i (q_i + θ))`` equals rotating all
  later lines and the tool by ``exp(ξ_i θ)`` about line i, which these line coordinates plus the solver's
  tool-side transform (or home pose) already represent exactly — 4 numbers per joint, as in full DH.
* ``poe`` — He et al.'s 6 free numbers per joint: ``ξ_i = ξ_i,0 + δξ_i`` (gains and pitches free).

Optional terms (``+compliance``, ``+compliance[2,3]`` 1-based joints, ``+payload``, ``+gravity``, ``+gains``,
``+periodic[1-6]x2``; joint lists take ranges, ``[1-3,5]``):

* ``compliance`` — gravity compliance ``c_j`` [rad/Nm], ``q_eff = q + θ + c ⊙ τ(q)`` with τ from the robot's
  mass model (:mod:`fgcal.kinematics.gravity`); δ holds ``c − c_ref``. Default joints: those whose largest
  gravity torque over the joint ranges is at least 25 % of the largest joint's (UR: shoulder and elbow).
* ``payload`` — (with ``compliance``) the payload mass deviation δm [kg] in the gravity torque:
  ``τ = τ_model + δm τ_unit`` with τ_unit the torque of 1 kg at the mass model's payload COM (tool frame); its
  torque shape differs from the links', so the data can separate it (bilinear with c).
* ``gains`` — joint scale factors ``q_i -> (1 + g_i) q_i`` (twist scaled by ``1 + g_i``); not with ``poe``
  (its free ‖ω‖ already is a gain).
* ``gravity`` — (with ``compliance``) the gravity direction in the base frame, two tilt angles [rad]:
  ``g = |g0| normalize(u + a1 b1 + a2 b2)`` (u = g0/|g0|, b1, b2 ⊥ u), i.e. a tilted robot base. It acts only
  through the compliance deflection ``c ⊙ τ(q; g)`` (τ is linear in g: ``∂τ/∂a_k = τ(q; ∂g/∂a_k)``), so it is
  identifiable only when the compliance is: a pure base tilt of the geometry is absorbed by the solver's
  base-side transform, and at c = 0 its Jacobian is zero (bilinear with c, like the payload).
* ``periodic`` — joint-angle-periodic errors (gear run-out, an eccentric or elliptic encoder):
  ``q_eff,j += Σ_k a_jk sin(k q_j) + b_jk cos(k q_j)`` [rad], harmonics k = 1..K of the joint's own reading, on
  the listed joints (``periodic[2,3]x1``; without joints every revolute joint, without ``xK`` K = 2), 2K linear
  parameters per joint (:mod:`fgcal.kinematics.periodic`; the robot carries them as ``joint_periodic``).
  ``kN`` / ``k[a-b,c]`` instead of ``xK`` lists the harmonic numbers themselves (``periodic[1]k21``: sin / cos(21 q_1)
  only; ``periodic[1]k[19-21]``), and ``periodic[1k17,3k17,5k3]`` names joint-harmonic pairs, for an error at a
  higher order than the low harmonics (a gear's or encoder's error at N cycles per revolution; docs/tracker.md
  "Higher joint harmonics"). Prior:
  zero mean, 0.2 mrad per coefficient, the physical size of a gear's or encoder's once / twice per revolution
  error (:data:`PRIOR_SIGMAS`); the ridge scale does not shrink it. Identifiability: no exact gauge (a constant base /
  tool transform cannot produce a function of q_j), but over a joint range much shorter than a revolution the
  harmonic is close to a constant — a joint offset, which ``dh``'s line coordinates represent exactly — plus a
  slope (a gain: collinear with ``+gains`` / ``poe``'s ‖ω‖); the first harmonic of the shoulder / elbow is also
  partly collinear with the compliance ``c ⊙ τ``, whose torque is a first harmonic of those joints' sums.
  Model selection keeps the joints whose harmonics the data determine beside the rest
  (:func:`fgcal.solvers.core.model_selection.periodic_joints`).
* ``home`` (constructor flag ``estimate_home=True``) — the home pose ``T_st(0) Exp(δ_h)`` for solvers that have
  no tool-side transform of their own (the staged least squares).

Jacobians are chained from the identification Jacobian of :mod:`fgcal.kinematics.robot`: ``J = J_id(ξ, q_eff)
∂ξ/∂δ + J_space(ξ, q_eff) ∂q_eff/∂δ (+ Ad(F) for the home block)``.

Gauge: a direction ``(dδ, a, b)`` with ``T(δ + ε dδ) = Exp(ε a) T(δ) Exp(ε b)`` for every q; a solver with a
free base-side transform absorbs ``a`` and one with a free tool-side transform absorbs ``b``. The base
redefinition (``ξ_i -> Ad_G ξ_i``, present in ``dh`` / ``poe``: ``a = η``, ``b = −Ad(T_st⁻¹) η``), the first
joint's offset (``a = ξ_1``) and the last joint's offset (``b = Ad(T_st⁻¹) ξ_n``) are listed when the solver
frees that side. Compliance of a joint whose gravity torque is identically zero (a vertical first axis) is
listed too (``a = b = 0``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from fgcal.errors import InputError
from fgcal.kinematics.chain import identification_jacobian, prefix_products, space_jacobian
from fgcal.kinematics.gravity import gravity_torque, gravity_torque_jacobian
from fgcal.kinematics.lie import ad, adjoint, exp_se3, inv_se3, left_jacobian_se3
from fgcal.kinematics.periodic import padded, periodic_basis, periodic_error, periodic_rate
from fgcal.kinematics.robot import Robot
from fgcal.validate import Spelling, parse_member


class ModelKind(Spelling):
    """The kind of an error model (the first part of its name, module docstring): what each joint's block holds."""

    FRAMES = "frames"     # nothing per joint: base and tool frames only
    OFFSETS = "offsets"   # a joint-zero offset
    DH = "dh"             # the joint line's direction and position (4 numbers)
    POE = "poe"           # the twist (6 numbers)


#: the spellings of :class:`ModelKind`
MODEL_KINDS = tuple(k.value for k in ModelKind)
TERMS = ("compliance", "payload", "gravity", "gains", "periodic")
#: harmonics of ``+periodic`` without ``xK``
DEFAULT_HARMONICS = 2

#: default prior std per parameter type (the ridge of a Gaussian prior on δ; model selection scales them)
PRIOR_SIGMAS = {"axis": 0.01, "line_m": 0.01, "offset": 0.01, "twist_w": 0.02, "twist_v_m": 0.02,
                "gain": 1e-3, "compliance": 1e-4, "home_rad": 0.02, "home_m": 0.02, "payload_kg": 5.0,
                "gravity_rad": 0.02, "periodic_rad": 2e-4}
#: prior types the ridge scale does not touch (physical quantities whose nominal value is known to be wrong, or whose
#: size is known: ``periodic_rad``, 0.2 mrad per sin / cos coefficient, the size of a harmonic drive's positioning
#: error — catalogue 1-1.5 arcmin = 0.29-0.44 mrad peak-to-peak per output revolution for ratios >= 50 — and of a ring
#: encoder's eccentricity; docs/error-models.md "Periodic joint errors")
_UNSCALED = ("compliance", "payload_kg", "gravity_rad", "periodic_rad")
#: prior types that are lengths of the joint lines [m] (what ``prior_sigmas(length_sigma_m=...)`` caps)
_LENGTH_KINDS = ("line_m", "twist_v_m")
_COMPLIANCE_SHARE = 0.25


@dataclass(frozen=True)
class Gauge:
    """Gauge directions (columns): model part (p, k), base-side twist ``a`` (6, k), tool-side twist ``b`` (6, k)."""

    delta: np.ndarray
    base: np.ndarray
    tool: np.ndarray

    @property
    def count(self) -> int:
        return self.delta.shape[1]


class ModelSpec(NamedTuple):
    """A parsed model name: kind, compliance (``False`` off, ``None`` auto, or 0-based joints), gains, payload,
    gravity (direction estimated), periodic joints (``False`` off, ``None`` every revolute joint, or 0-based
    joints) and their harmonic count."""

    kind: str
    compliance: tuple[int, ...] | None | bool
    gains: bool
    payload: bool
    gravity: bool = False
    periodic: tuple[int, ...] | None | bool = False
    harmonics: int | tuple[int, ...] = DEFAULT_HARMONICS
    #: (0-based joint, harmonic number) pairs of ``+periodic[1k17,3k17,5k3]`` (empty: joints x harmonics)
    pairs: tuple[tuple[int, int], ...] = ()


#: the highest harmonic number a ``+periodic...kN`` term takes (cycles per joint revolution)
MAX_HARMONIC = 1000


def _harmonic_orders(harmonics: int | tuple[int, ...]) -> tuple[int, ...]:
    """An int K -> (1, ..., K); a tuple of harmonic numbers -> sorted, deduplicated (each 1..MAX_HARMONIC)."""
    if np.ndim(harmonics) == 0:
        return tuple(range(1, int(harmonics) + 1))
    out = tuple(sorted({int(k) for k in harmonics}))
    if not out or out[0] < 1 or out[-1] > MAX_HARMONIC:
        raise InputError(f"error model: periodic harmonic numbers must be 1..{MAX_HARMONIC}, got {list(harmonics)}")
    return out


def _pair_list(text: str, model: str) -> tuple[tuple[int, int], ...]:
    """``"1k17,3k17,5k3"`` (1-based joint k harmonic number) -> ((0, 17), (2, 17), (4, 3)), sorted, or an InputError."""
    out = set()
    for item in (x.strip() for x in text.split(",")):
        mr = re.fullmatch(r"([0-9]+)\s*k\s*([0-9]+)", item)
        if not mr or int(mr.group(1)) < 1 or not 1 <= int(mr.group(2)) <= MAX_HARMONIC:
            raise InputError(f"error model {model!r}: +periodic[{text}]: {item!r} is not a pair JkN of a 1-based joint "
                             f"J and a harmonic number 1 <= N <= {MAX_HARMONIC} (e.g. [1k17,3k17,5k3])")
        out.add((int(mr.group(1)) - 1, int(mr.group(2))))
    return tuple(sorted(out))


def _joint_list(text: str, model: str, term: str) -> tuple[int, ...]:
    """``"2,3"`` / ``"1-3,5"`` (1-based) -> 0-based joints, or an InputError naming the model and the term."""
    out: list[int] = []
    for item in (x.strip() for x in text.split(",")):
        if not item:
            continue
        mr = re.fullmatch(r"([0-9]+)\s*(?:-\s*([0-9]+))?", item)
        if not mr or int(mr.group(1)) < 1 or (mr.group(2) and int(mr.group(2)) < int(mr.group(1))):
            raise InputError(f"error model {model!r}: +{term}[{text}]: {item!r} is not a 1-based joint or a range "
                             "a-b with 1 <= a <= b (e.g. [2,3] or [1-6])")
        out += range(int(mr.group(1)) - 1, int(mr.group(2) or mr.group(1)))
    if not out:
        raise InputError(f"error model {model!r}: +{term}[]: no joint listed (leave the brackets out for the default "
                         "joints)")
    return tuple(sorted(set(out)))


def _joint_text(joints: tuple[int, ...]) -> str:
    """0-based joints -> the 1-based list with runs of three or more as ranges: ``(0, 1, 2, 4)`` -> ``"1-3,5"``."""
    runs: list[list[int]] = []
    for j in joints:
        if runs and j == runs[-1][-1] + 1:
            runs[-1].append(j)
        else:
            runs.append([j])
    return ",".join(f"{r[0] + 1}-{r[-1] + 1}" if len(r) >= 3 else ",".join(str(j + 1) for j in r) for r in runs)


def parse_model(text: str) -> ModelSpec:
    """``"dh+compliance[2,3]+gains"`` -> ``ModelSpec("dh", (1, 2), True, False)``; ``"dh+periodic[1-6]x2"`` ->
    ``periodic=(0, ..., 5), harmonics=2``."""
    parts = [p.strip() for p in str(text).strip().lower().split("+") if p.strip()]
    if not parts or parts[0] not in MODEL_KINDS:
        raise InputError(f"error model {text!r}: must start with one of {MODEL_KINDS} "
                         "(optionally +compliance, +compliance[2,3], +gains, +periodic[1-6]x2)")
    compliance: tuple[int, ...] | None | bool = False
    periodic: tuple[int, ...] | None | bool = False
    harmonics: int | tuple[int, ...] = DEFAULT_HARMONICS
    spec_pairs: tuple[tuple[int, int], ...] = ()
    gains = payload = gravity = False
    seen: set[str] = set()
    for term in parts[1:]:
        head = re.match(r"[a-z]*", term).group(0)
        if head in seen and head in TERMS:
            raise InputError(f"error model {text!r}: term +{head} given twice")
        seen.add(head)
        mt = re.fullmatch(r"compliance(?:\[([^\]]*)\])?", term)
        mp = re.fullmatch(r"periodic(?:\[([^\]]*)\])?(?:\s*x\s*([0-9]+)|\s*k\s*(?:\[([^\]]*)\]|([0-9]+)))?", term)
        if mt:
            compliance = None if mt.group(1) is None else _joint_list(mt.group(1), text, "compliance")
        elif mp:
            if mp.group(1) is not None and "k" in mp.group(1):
                pairs = _pair_list(mp.group(1), text)
                if mp.group(2) is not None or mp.group(3) is not None or mp.group(4) is not None:
                    raise InputError(f"error model {text!r}: +periodic[{mp.group(1)}] lists joint-harmonic pairs; "
                                     "no xK / kN after it")
                periodic = tuple(sorted({j for j, _ in pairs}))
                harmonics = tuple(sorted({k for _, k in pairs}))
                spec_pairs = pairs
                continue
            periodic = None if mp.group(1) is None else _joint_list(mp.group(1), text, "periodic")
            if mp.group(2) is not None:
                harmonics = int(mp.group(2))
                if not 1 <= harmonics <= 8:
                    raise InputError(f"error model {text!r}: +periodic...x{harmonics}: the harmonic count must be "
                                     "1..8 (harmonics k = 1..K of the joint angle)")
            elif mp.group(3) is not None or mp.group(4) is not None:
                ks = (int(mp.group(4)),) if mp.group(4) is not None else tuple(
                    j + 1 for j in _joint_list(mp.group(3), text, "periodic...k"))
                if not all(1 <= k <= MAX_HARMONIC for k in ks):
                    raise InputError(f"error model {text!r}: +periodic...k: harmonic numbers must be "
                                     f"1..{MAX_HARMONIC}, got {list(ks)}")
                harmonics = ks
        elif term.startswith("periodic"):
            raise InputError(f"error model {text!r}: cannot read {term!r}; write +periodic, +periodic[2,3], "
                             "+periodic[1-6]x2 (1-based joints, x the number of harmonics) or +periodic[1]k21 "
                             "(k the harmonic numbers: k21, k[19-21])")
        elif term == "gains":
            gains = True
        elif term == "payload":
            payload = True
        elif term == "gravity":
            gravity = True
        else:
            raise InputError(f"error model {text!r}: unknown term {term!r}; terms are {TERMS} "
                             "(compliance / periodic optionally with 1-based joints: compliance[2,3], "
                             "periodic[1-6]x2)")
    for flag, term in ((payload, "payload"), (gravity, "gravity")):
        if flag and compliance is False:
            raise InputError(f"error model {text!r}: +{term} needs +compliance (the {term} acts through the "
                             "compliance)")
    return ModelSpec(parts[0], compliance, gains, payload, gravity, periodic, harmonics, spec_pairs)


def split_model_list(text: str) -> list[str]:
    """``"dh, dh+compliance[2,3], poe"`` -> the three names (commas inside brackets do not split)."""
    return [t.strip() for t in re.split(r",(?![^\[]*\])", str(text)) if t.strip()]


def default_compliance_joints(robot: Robot, samples: int = 200, seed: int = 0) -> tuple[int, ...]:
    """0-based joints whose largest |gravity torque| over the joint ranges is >= 25 % of the largest joint's."""
    if robot.mass_model is None:
        raise InputError(f"robot {robot.name!r} has no mass model: the compliance term needs link masses "
                         "(robot-file key 'mass_model')")
    lim = np.clip(robot.limits, -np.pi, np.pi)
    Q = np.random.default_rng(seed).uniform(lim[:, 0], lim[:, 1], size=(samples, robot.n_joints))
    peak = np.abs(gravity_torque(robot.mass_model, Q)).max(axis=0)
    return tuple(int(j) for j in np.nonzero(peak >= _COMPLIANCE_SHARE * peak.max())[0])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b of two 3-vectors: np.cross's formula without its axis handling, which made it ~40 µs a call, the
    costliest part of the per-joint geometry below (called 8 times per joint on every factor evaluation)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _tangent_basis(u: np.ndarray) -> np.ndarray:
    """(2, 3) orthonormal vectors ⊥ unit u (deterministic)."""
    e = np.eye(3)[int(np.argmin(np.abs(u)))]
    b1 = _cross(u, e)
    b1 /= np.linalg.norm(b1)
    return np.stack([b1, _cross(u, b1)])


class ErrorModel:
    """A kinematic error model (see the module docstring): a name, a parameter layout and its math."""

    def __init__(self, kind: str | ModelKind, n_joints: int, compliance: tuple[int, ...] = (), gains: bool = False,
                 estimate_home: bool = False, payload: bool = False, gravity: bool = False,
                 periodic: tuple[int, ...] = (), harmonics: int | tuple[int, ...] = DEFAULT_HARMONICS,
                 pairs: tuple[tuple[int, int], ...] = ()) -> None:
        kind = parse_member(kind, ModelKind, "error model kind", InputError)
        if gains and kind is ModelKind.POE:
            raise InputError("error model 'poe+gains': poe's free ‖ω‖ already is a joint gain; use 'poe' or "
                             "'dh+gains'")
        comp = tuple(sorted({int(j) for j in compliance}))
        if any(j < 0 or j >= n_joints for j in comp):
            raise InputError(f"error model: compliance joints must be within 1..{n_joints}, got "
                             f"{[j + 1 for j in comp]}")
        self.kind, self.n_joints, self.compliance, self.gains = kind, int(n_joints), comp, bool(gains)
        self.estimate_home = bool(estimate_home)
        if payload and not comp:
            raise InputError("error model: the payload term needs compliance joints")
        self.payload = bool(payload)
        if gravity and not comp:
            raise InputError("error model: the gravity term needs compliance joints (it acts through them)")
        self.gravity = bool(gravity)
        if pairs:   # joint-harmonic pairs: the joints and harmonic numbers they name
            pairs = tuple(sorted({(int(j), int(k)) for j, k in pairs}))
            periodic, harmonics = tuple(sorted({j for j, _ in pairs})), tuple(sorted({k for _, k in pairs}))
        per_j = tuple(sorted({int(j) for j in periodic}))
        if any(j < 0 or j >= n_joints for j in per_j):
            raise InputError(f"error model: periodic joints must be within 1..{n_joints}, got "
                             f"{[j + 1 for j in per_j]}")
        if per_j and np.ndim(harmonics) == 0 and not 1 <= int(harmonics) <= 8:
            raise InputError(f"error model: the periodic term needs 1..8 harmonics, got {harmonics}")
        #: the harmonic numbers of the periodic term (1..K for ``xK``); ``harmonics`` is their count
        self.orders = _harmonic_orders(harmonics) if per_j else ()
        self.periodic, self.harmonics = per_j, len(self.orders)
        #: (joint, harmonic number) of each sin / cos parameter pair, joint-major (joints x orders without ``pairs``)
        self.pairs = pairs or tuple((j, k) for j in per_j for k in self.orders)
        per = {"frames": 0, "offsets": 1, "dh": 4, "poe": 6}[kind] + (1 if gains else 0)
        self._per_joint = per
        self._i_comp = per * self.n_joints
        self._i_pay = self._i_comp + len(comp)
        self._i_grav = self._i_pay + (1 if payload else 0)
        self._i_per = self._i_grav + (2 if gravity else 0)
        self._i_home = self._i_per + 2 * len(self.pairs)
        self.n_params = self._i_home + (6 if estimate_home else 0)

    @classmethod
    def from_name(cls, name: str, robot: Robot, estimate_home: bool = False) -> ErrorModel:
        """Build from a name like ``"dh+compliance"``; ``+compliance`` without joints picks them from the mass model."""
        kind, comp, gains, payload, gravity, per, harmonics, pairs = parse_model(name)
        if comp is None:
            comp = default_compliance_joints(robot)
        if per is None:
            per = tuple(i for i, j in enumerate(robot.joints) if j.type == "revolute")
        model = cls(kind, robot.n_joints, () if comp is False else comp, gains, estimate_home, payload, gravity,
                    () if per is False else per, harmonics, pairs)
        model.check_robot(robot)
        return model

    @property
    def name(self) -> str:
        out = self.kind.value
        if self.compliance:
            out += "+compliance[" + ",".join(str(j + 1) for j in self.compliance) + "]"
        if self.payload:
            out += "+payload"
        if self.gravity:
            out += "+gravity"
        if self.gains:
            out += "+gains"
        if self.periodic and not self.is_product:
            out += "+periodic[" + ",".join(f"{j + 1}k{k}" for j, k in self.pairs) + "]"
        elif self.periodic and self.orders == tuple(range(1, self.harmonics + 1)):
            out += f"+periodic[{_joint_text(self.periodic)}]x{self.harmonics}"
        elif self.periodic:
            ks = str(self.orders[0]) if len(self.orders) == 1 else f"[{_joint_text(tuple(k - 1 for k in self.orders))}]"
            out += f"+periodic[{_joint_text(self.periodic)}]k{ks}"
        return out + ("+home" if self.estimate_home else "")

    def __repr__(self) -> str:
        return f"ErrorModel({self.name!r}, {self.n_params} parameters)"

    @property
    def is_product(self) -> bool:
        """The periodic term is every listed joint times every harmonic number (``xK`` / ``kN`` names)."""
        return len(self.pairs) == len(self.periodic) * len(self.orders)

    @property
    def free_twists(self) -> bool:
        """Plain ``poe`` (no term, no home pose): δ is exactly the twists' deviation ``ξ_i − ξ_i,0``, so a solver
        may take the n twists themselves as its variables (the camera joint graph does; every other model, and
        ``poe`` with a term, is one δ variable)."""
        return self.kind is ModelKind.POE and self.n_params == 6 * self.n_joints

    def check_robot(self, robot: Robot) -> None:
        """Raise InputError when the model cannot act on ``robot`` (joint count, prismatic joints, mass model)."""
        if robot.n_joints != self.n_joints:
            raise InputError(f"error model {self.name!r} is for {self.n_joints} joints, robot {robot.name!r} has "
                             f"{robot.n_joints}")
        if self.kind is ModelKind.DH and any(j.type != "revolute" for j in robot.joints):
            raise InputError(f"error model 'dh' supports revolute joints only (robot {robot.name!r}); use 'poe'")
        if self.compliance and robot.mass_model is None:
            raise InputError(f"error model {self.name!r}: robot {robot.name!r} has no mass model (robot-file key "
                             "'mass_model': link masses and centres of mass)")
        bad = [robot.joint_names[j] for j in self.periodic if robot.joints[j].type != "revolute"]
        if bad:
            raise InputError(f"error model {self.name!r}: +periodic is for revolute joints; {bad} of robot "
                             f"{robot.name!r} are prismatic")

    # ---- layout ----------------------------------------------------------------------------------
    def _joint_fields(self) -> list[tuple[str, str, str]]:
        """Per-joint (field, unit, prior key)."""
        f = {"frames": [], "offsets": [("offset", "rad", "offset")],
             "dh": [("axis_a1", "rad", "axis"), ("axis_a2", "rad", "axis"), ("line_t1", "m", "line_m"),
                    ("line_t2", "m", "line_m")],
             "poe": [("wx", "-", "twist_w"), ("wy", "-", "twist_w"), ("wz", "-", "twist_w"),
                     ("vx", "m", "twist_v_m"), ("vy", "m", "twist_v_m"), ("vz", "m", "twist_v_m")]}[self.kind]
        return f + ([("gain", "-", "gain")] if self.gains else [])

    def _fields(self, robot: Robot) -> list[tuple[str, str, str]]:
        out = [(f"{j}.{f}", u, k) for j in robot.joint_names for f, u, k in self._joint_fields()]
        out += [(f"{robot.joint_names[j]}.compliance", "rad/Nm", "compliance") for j in self.compliance]
        out += [("payload.mass", "kg", "payload_kg")] if self.payload else []
        out += [("gravity.tilt_a1", "rad", "gravity_rad"), ("gravity.tilt_a2", "rad", "gravity_rad")] \
            if self.gravity else []
        out += [(f"{robot.joint_names[j]}.periodic_{f}{k}", "rad", "periodic_rad") for j, k in self.pairs
                for f in ("sin", "cos")]
        if self.estimate_home:
            out += [(f"home.{c}", u, k) for c, u, k in (("rx", "rad", "home_rad"), ("ry", "rad", "home_rad"),
                                                          ("rz", "rad", "home_rad"), ("x", "m", "home_m"),
                                                          ("y", "m", "home_m"), ("z", "m", "home_m"))]
        return out

    def parameter_names(self, robot: Robot) -> list[str]:
        return [f for f, _, _ in self._fields(robot)]

    def parameter_units(self, robot: Robot) -> list[str]:
        return [u for _, u, _ in self._fields(robot)]

    def prior_sigmas(self, robot: Robot, scale: float = 1.0, length_sigma_m: float | None = None) -> np.ndarray:
        """(p,) std of a Gaussian prior on δ: :data:`PRIOR_SIGMAS` times ``scale`` for the geometric deviations
        (the ridge that model selection learns); the compliance prior stays at its documented weak value (the
        nominal c = 0 is known to be wrong, shrinking towards it would bias the physical estimate).
        ``length_sigma_m`` caps the joint-line lengths' sigmas [m] alone (the robot's nominal dimensions as a
        metric reference, e.g. for the target-scale check) and leaves the angles as they are."""
        sig = np.array([PRIOR_SIGMAS[k] * (1.0 if k in _UNSCALED else float(scale))
                        for _, _, k in self._fields(robot)])
        if length_sigma_m is not None:
            lengths = np.array([k in _LENGTH_KINDS for _, _, k in self._fields(robot)])
            sig[lengths] = np.minimum(sig[lengths], float(length_sigma_m))
        return sig

    def zero(self) -> np.ndarray:
        return np.zeros(self.n_params)

    def delta_from(self, other: ErrorModel, robot: Robot, delta: np.ndarray) -> np.ndarray:
        """``delta`` of the nested model ``other`` in this model's layout, matched by parameter name (hence by
        meaning); this model's other parameters zero. A warm start from a smaller fitted model."""
        pos = {n: i for i, n in enumerate(self.parameter_names(robot))}
        out = self.zero()
        for n, v in zip(other.parameter_names(robot), delta, strict=True):
            out[pos[n]] = v
        return out

    def _check_delta(self, delta: np.ndarray) -> np.ndarray:
        delta = np.asarray(delta, dtype=float)
        if delta.shape != (self.n_params,):
            raise InputError(f"error model {self.name!r}: expected {self.n_params} parameters, got {delta.shape}")
        return delta

    def _block(self, delta: np.ndarray, i: int) -> np.ndarray:
        return delta[self._per_joint * i: self._per_joint * (i + 1)]

    # ---- geometry --------------------------------------------------------------------------------
    def _joint_twist(self, xi0: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Twist of one joint and its (6, per) Jacobian w.r.t. that joint's block."""
        per = self._per_joint
        J = np.zeros((6, per))
        if self.kind is ModelKind.POE:
            return xi0 + d[:6], np.eye(6, per)
        if self.kind is not ModelKind.DH:
            xi = xi0.copy()
        else:
            w0 = xi0[:3]
            s0 = float(np.linalg.norm(w0))
            u = w0 / s0
            h = float(w0 @ xi0[3:]) / s0**2                       # pitch
            p0 = _cross(w0, xi0[3:]) / s0**2                     # foot point of the line
            B = _tangent_basis(u)
            wt = u + d[0] * B[0] + d[1] * B[1]
            nt = float(np.linalg.norm(wt))
            uh = wt / nt
            p = p0 + d[2] * B[0] + d[3] * B[1]
            xi = s0 * np.concatenate([uh, -_cross(uh, p) + h * uh])
            for k in range(2):
                du = (B[k] - uh * (uh @ B[k])) / nt
                J[:3, k] = s0 * du
                J[3:, k] = s0 * (-_cross(du, p) + h * du)
                J[3:, 2 + k] = -s0 * _cross(uh, B[k])
        if self.gains:
            g = 1.0 + d[-1]
            J[:, :-1] *= g
            J[:, -1] = xi
            return g * xi, J
        return xi, J

    def twists(self, robot: Robot, delta: np.ndarray) -> np.ndarray:
        """(n, 6) twists at δ."""
        delta = self._check_delta(delta)
        tw0 = robot.twists     # stacked once (the property stacks the joints' twists on every access)
        return np.stack([self._joint_twist(tw0[i], self._block(delta, i))[0] for i in range(self.n_joints)])

    def twist_jacobian(self, robot: Robot, delta: np.ndarray) -> np.ndarray:
        """(6n, p) ∂ξ/∂δ (rows: the twists of joints 1..n)."""
        delta = self._check_delta(delta)
        n, per = self.n_joints, self._per_joint
        D = np.zeros((6 * n, self.n_params))
        tw0 = robot.twists
        for i in range(n):
            D[6 * i: 6 * i + 6, per * i: per * (i + 1)] = self._joint_twist(tw0[i], self._block(delta, i))[1]
        return D

    def home(self, robot: Robot, delta: np.ndarray) -> np.ndarray:
        """(4, 4) home pose at δ (``T_st Exp(δ_h)`` with ``estimate_home``, else the robot's)."""
        delta = self._check_delta(delta)
        return robot.T_home @ exp_se3(delta[self._i_home:]) if self.estimate_home else robot.T_home

    # ---- joints ----------------------------------------------------------------------------------
    def _compliance_values(self, robot: Robot, delta: np.ndarray) -> np.ndarray:
        c = np.zeros(self.n_joints) if robot.compliance is None else robot.compliance.copy()
        c[list(self.compliance)] += delta[self._i_comp: self._i_pay]
        return c

    def _offsets(self, delta: np.ndarray) -> np.ndarray:
        if self.kind is not ModelKind.OFFSETS:
            return np.zeros(self.n_joints)
        return delta[: self._i_comp].reshape(self.n_joints, self._per_joint)[:, 0]

    def _gravity(self, robot: Robot, delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Gravity vector g(δ) (3,) [m/s²] in the base frame and ∂g/∂(a1, a2) (3, 2) (the ``gravity`` term)."""
        g0 = robot.mass_model.gravity_base
        s0 = float(np.linalg.norm(g0))
        B = _tangent_basis(g0 / s0)
        a = delta[self._i_grav: self._i_grav + 2]
        w = g0 / s0 + a[0] * B[0] + a[1] * B[1]
        nw = float(np.linalg.norm(w))
        gh = w / nw
        return s0 * gh, np.stack([s0 * (B[k] - gh * (gh @ B[k])) / nw for k in range(2)], axis=1)

    def _mass_model(self, robot: Robot, delta: np.ndarray | None):  # noqa: ANN202 - MassModel
        """The robot's mass model with the gravity direction of δ (``gravity`` term; payload not applied)."""
        mm = robot.mass_model
        if self.gravity and delta is not None:
            mm = replace(mm, gravity_base=self._gravity(robot, delta)[0])
        return mm

    def _torques(self, robot: Robot, Q: np.ndarray, delta: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray | None]:
        """τ(Q) of the robot's mass model (gravity of δ) and (payload term) τ_unit(Q) of 1 kg at its payload COM,
        cached for the last (mass model, Q) pair (solvers call it per step; not cached with the gravity term)."""
        c = getattr(self, "_tau_cache", None)
        mm = self._mass_model(robot, delta)
        if c is not None and c[0] is mm and c[1].shape == Q.shape and np.array_equal(c[1], Q):
            return c[2], c[3]
        tau = gravity_torque(mm, Q)
        unit = None
        if self.payload:
            unit = gravity_torque(replace(mm, masses_kg=np.zeros(mm.n_joints), payload_mass_kg=1.0), Q)
        self._tau_cache = (mm, Q.copy(), tau, unit)
        return tau, unit

    def _torque(self, robot: Robot, Q: np.ndarray, delta: np.ndarray | None = None) -> np.ndarray:
        """τ(Q) [Nm] with the payload deviation and gravity direction of δ (when the model has those terms)."""
        tau, unit = self._torques(robot, Q, delta)
        if self.payload and delta is not None:
            tau = tau + delta[self._i_pay] * unit
        return tau

    def _periodic_values(self, robot: Robot, delta: np.ndarray) -> np.ndarray | None:
        """(n, K', 2) periodic coefficients: the robot's own (``joint_periodic``) plus δ's (None: neither)."""
        if not self.periodic and robot.joint_periodic is None:
            return None
        C = padded(robot.joint_periodic, self.n_joints, self.orders[-1] if self.orders else 1)
        if self.periodic:
            d = delta[self._i_per: self._i_home].reshape(len(self.pairs), 2)
            C[[j for j, _ in self.pairs], [k - 1 for _, k in self.pairs]] += d
        return C

    def effective_joints(self, robot: Robot, delta: np.ndarray, Q: np.ndarray) -> np.ndarray:
        """(m, n) ``q + θ + c ⊙ τ(q) + Δq_periodic(q)`` (c, Δq: the robot's own plus δ's)."""
        delta = self._check_delta(delta)
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        out = Q + self._offsets(delta)[None]
        c = self._compliance_values(robot, delta)
        if np.any(c != 0):
            out = out + c[None] * self._torque(robot, Q, delta)
        C = self._periodic_values(robot, delta)
        if C is not None:
            out = out + periodic_error(C, Q)
        return out

    def joint_parameter_jacobian(self, robot: Robot, delta: np.ndarray, Q: np.ndarray) -> np.ndarray:
        """(m, n, p) ∂q_eff/∂δ: 1 for an offset, τ_j(q) for a compliance, sin / cos(k q_j) for a periodic term."""
        self._check_delta(delta)
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        m, n = Q.shape
        D = np.zeros((m, n, self.n_params))
        if self.kind is ModelKind.OFFSETS:
            for i in range(n):
                D[:, i, self._per_joint * i] = 1.0
        if self.compliance:
            tau = self._torque(robot, Q, delta)
            for k, j in enumerate(self.compliance):
                D[:, j, self._i_comp + k] = tau[:, j]
        c = self._compliance_values(robot, delta)
        if self.payload:
            D[:, :, self._i_pay] = c[None] * self._torques(robot, Q, delta)[1]
        if self.gravity:   # τ is linear in g: ∂τ/∂a_k = τ(q; ∂g/∂a_k)
            mm = self._mass_model(robot, delta)
            if self.payload:
                mm = mm.with_payload(mm.payload_mass_kg + delta[self._i_pay], mm.payload_com_tool_m)
            dg = self._gravity(robot, delta)[1]
            for k in range(2):
                D[:, :, self._i_grav + k] = c[None] * gravity_torque(replace(mm, gravity_base=dg[:, k]), Q)
        if self.periodic:
            for i, (j, k) in enumerate(self.pairs):
                D[:, j, self._i_per + 2 * i: self._i_per + 2 * i + 2] = periodic_basis(Q[:, j], (k,))[:, 0]
        return D

    def joint_jacobian(self, robot: Robot, delta: np.ndarray, Q: np.ndarray) -> np.ndarray:
        """(m, n, n) ∂q_eff/∂q = I + diag(c) ∂τ/∂q + diag(∂Δq_periodic/∂q)."""
        delta = self._check_delta(delta)
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        D = np.broadcast_to(np.eye(self.n_joints), (len(Q), self.n_joints, self.n_joints)).copy()
        c = self._compliance_values(robot, delta)
        if np.any(c != 0):
            mm = self._mass_model(robot, delta)
            if self.payload:
                mm = mm.with_payload(mm.payload_mass_kg + delta[self._i_pay], mm.payload_com_tool_m)
            D += c[None, :, None] * gravity_torque_jacobian(mm, Q)
        C = self._periodic_values(robot, delta)
        if C is not None:
            idx = np.arange(self.n_joints)
            D[:, idx, idx] += periodic_rate(C, Q)
        return D

    # ---- tool pose -------------------------------------------------------------------------------
    def fk(self, robot: Robot, delta: np.ndarray, Q: np.ndarray) -> np.ndarray:
        """(m, 4, 4) ``T_base_tool`` at δ for joint readings Q (m, n)."""
        tw = self.twists(robot, delta)
        return prefix_products(tw, self.effective_joints(robot, delta, Q))[:, -1] @ self.home(robot, delta)

    def jacobian(self, robot: Robot, delta: np.ndarray, Q: np.ndarray) -> np.ndarray:
        """(m, 6, p) space-frame Jacobian of ``T_base_tool`` w.r.t. δ: ``T(δ + dδ) T(δ)⁻¹ ≈ Exp(J dδ)``."""
        tw = self.twists(robot, delta)
        Qe = self.effective_joints(robot, delta, Q)
        P = prefix_products(tw, Qe)
        J = identification_jacobian(tw, None, Qe, P) @ self.twist_jacobian(robot, delta)
        J = J + space_jacobian(tw, P) @ self.joint_parameter_jacobian(robot, delta, Q)
        if self.estimate_home:
            # T_st Exp(δ_h + dδ) ≈ T_st Exp(δ_h) Exp(J_r(δ_h) dδ), J_r(x) = J_l(−x); to the space frame by Ad(F)
            Jr = left_jacobian_se3(-delta[self._i_home:])
            J[:, :, self._i_home:] = adjoint(P[:, -1] @ self.home(robot, delta)) @ Jr
        return J

    # ---- results ---------------------------------------------------------------------------------
    def apply(self, robot: Robot, delta: np.ndarray, *, checked: bool = True) -> Robot:
        """The robot at δ: twists of the chart, offsets baked in exactly (later twists and the home rotated by
        ``exp(ξ_i θ_i)``), compliance set on the robot (its mass model kept).

        ``checked`` (default) validates the robot as the constructor does (a δ whose chart gives a revolute joint
        ω = 0, e.g. a gain of -1, is an InputError naming the joint); False (internal: a solver's trial steps and
        fold scores, :meth:`Robot.with_twists`) refuses only NaN or inf."""
        delta = self._check_delta(delta)
        tw = self.twists(robot, delta)
        T_home = self.home(robot, delta)
        theta = self._offsets(delta)
        G = np.eye(4)
        baked = tw.copy()
        for i in range(self.n_joints if np.any(theta != 0) else 0):   # no offsets: G stays I (exactly)
            baked[i] = adjoint(G) @ tw[i]
            G = G @ exp_se3(tw[i] * theta[i])
        fields = {}
        mm = self._mass_model(robot, delta)   # with the estimated gravity direction (``gravity`` term)
        if self.payload:
            mass = mm.payload_mass_kg + float(delta[self._i_pay])
            if mass < 0:
                raise InputError(f"error model {self.name!r}: the estimated payload mass is {mass:.3g} kg < 0 — the "
                                 "data do not support the payload term (drop +payload, or give the payload in "
                                 "the robot file's mass_model)")
            mm = mm.with_payload(mass, mm.payload_com_tool_m)
        if self.payload or self.gravity:
            fields["mass_model"] = mm
        if self.compliance or robot.compliance is not None:
            fields["compliance"] = self._compliance_values(robot, delta)
        if self.periodic:
            fields["joint_periodic"] = self._periodic_values(robot, delta)
        # unchecked: a validated robot moved by the chart (rigid home by construction), per solver step
        return robot.with_twists(baked, G @ T_home, checked=checked, **fields)

    def values(self, robot: Robot, delta: np.ndarray) -> dict:
        """Physical values at δ: ``joint_gain_ppm``, ``pitch_m``, ``offset_rad``, ``compliance_urad_per_nm`` (and
        with ``+periodic`` ``periodic_amplitude_urad``: per joint, the amplitude √(a² + b²) of each of the model's
        harmonics of that joint, in the order of :attr:`pairs` (1..K for ``xK``; the name's ``kN`` / ``JkN`` else))."""
        delta = self._check_delta(delta)
        per = {}
        if self.periodic:
            C = self._periodic_values(robot, delta)
            ks = {j: [k for jj, k in self.pairs if jj == j] for j in self.periodic}   # the model's own harmonics
            per = {"periodic_amplitude_urad": {robot.joint_names[j]: (1e6 * np.hypot(*C[j, [k - 1 for k in ks[j]]].T)
                                                                       ).tolist() for j in self.periodic}}
        tw = self.twists(robot, delta)
        gains = np.linalg.norm(tw[:, :3], axis=1)
        c = self._compliance_values(robot, delta)
        return {"model": self.name, "joint_gain_ppm": ((gains - 1) * 1e6).tolist(),
                "pitch_m": (np.einsum("ij,ij->i", tw[:, :3], tw[:, 3:]) / gains**2).tolist(),
                "offset_rad": self._offsets(delta).tolist(),
                "compliance_urad_per_nm": {robot.joint_names[j]: float(c[j] * 1e6) for j in self.compliance},
                **({"payload_kg": float((robot.mass_model.payload_mass_kg if robot.mass_model else 0.0)
                                        + delta[self._i_pay])} if self.payload else {}),
                **({"gravity_base_m_s2": self._gravity(robot, delta)[0].tolist(),
                    "gravity_tilt_mrad": float(1e3 * np.arccos(np.clip(
                        self._gravity(robot, delta)[0] @ robot.mass_model.gravity_base
                        / np.linalg.norm(robot.mass_model.gravity_base) ** 2, -1, 1)))} if self.gravity else {}),
                **per}

    def gauge(self, robot: Robot, delta: np.ndarray, base_free: bool = True, tool_free: bool = True,
              tol: float = 1e-9) -> Gauge:
        """Gauge directions at δ (see the module docstring); columns not orthonormalised."""
        delta = self._check_delta(delta)
        n, p = self.n_joints, self.n_params
        tw = self.twists(robot, delta)
        A_home = adjoint(inv_se3(self.home(robot, delta)))
        cols: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        D = self.twist_jacobian(robot, delta)
        if base_free and tool_free and self.kind in (ModelKind.DH, ModelKind.POE):
            for eta in np.eye(6):
                target = (ad(eta)[None] @ tw[:, :, None])[..., 0].ravel()
                dd, *_ = np.linalg.lstsq(D, target, rcond=None)
                if np.linalg.norm(D @ dd - target) < 1e-8 * max(1.0, np.linalg.norm(target)):
                    cols.append((dd, eta.copy(), -A_home @ eta))
        if self.kind is ModelKind.OFFSETS or self.estimate_home:
            if self.kind is ModelKind.OFFSETS and base_free:
                dd = np.zeros(p)
                dd[0] = 1.0
                cols.append((dd, tw[0].copy(), np.zeros(6)))
            if self.kind is ModelKind.OFFSETS and (tool_free or self.estimate_home):
                dd = np.zeros(p)
                dd[self._per_joint * (n - 1)] = 1.0
                b = A_home @ tw[-1]
                if self.estimate_home and not tool_free:   # the home absorbs it: δ_h = −b
                    dd[self._i_home:] = -b
                    b = np.zeros(6)
                cols.append((dd, np.zeros(6), b))
        if self.compliance:
            lim = np.clip(robot.limits, -np.pi, np.pi)
            Qs = np.random.default_rng(0).uniform(lim[:, 0], lim[:, 1], size=(64, n))
            tau = gravity_torque(robot.mass_model, Qs)
            for k, j in enumerate(self.compliance):
                if np.abs(tau[:, j]).max() < tol:
                    dd = np.zeros(p)
                    dd[self._i_comp + k] = 1.0
                    cols.append((dd, np.zeros(6), np.zeros(6)))
        if not cols:
            return Gauge(np.zeros((p, 0)), np.zeros((6, 0)), np.zeros((6, 0)))
        return Gauge(*(np.stack(c, axis=1) for c in zip(*cols, strict=True)))


__all__ = ["DEFAULT_HARMONICS", "ErrorModel", "Gauge", "MAX_HARMONIC", "MODEL_KINDS", "ModelKind", "ModelSpec",
           "PRIOR_SIGMAS", "TERMS", "default_compliance_joints", "parse_model", "split_model_list"]
