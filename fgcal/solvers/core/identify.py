"""The paper's identification step: iterative linear least squares on He et al.'s POE error model.

From m measured tool poses ``T_a`` (``T_base_tool``, (m, 4, 4), metres) and joint readings ``Q`` (m, n):

1. ``y_j = log(T_a,j T_n,j⁻¹)^∨`` for every pose (eq. 10) and the identification Jacobian ``J_j`` (eq. 27);
2. stack them (eqs. 30–31) and solve ``ỹ = J̃ x`` by least squares (eq. 32) — on the identifiable subspace
   found by SVD (:mod:`fgcal.records.identifiability`), so a rank-deficient problem is reported, not inverted;
3. update the parameters ``P_i = P_{i-1} + x`` (eq. 45) and repeat until the update is negligible or the
   iteration limit is hit.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fgcal.errors import InputError, SolveError
from fgcal.kinematics.robot import Robot, pose_cost_rounding, pose_error_space
from fgcal.metrics import ErrorSummary, summarize_errors
from fgcal.records.identifiability import DEFAULT_RCOND, Identifiability, SubspaceSolve, analyse, solve_identifiable
from fgcal.records.identifiability import _svd as identifiability_svd


@dataclass(frozen=True)
class IterationRecord:
    """One iteration of the identification (iteration 0 is the starting model).

    Attributes:
        iteration: 0 for the initial model, then 1, 2, ...
        calibration: pose errors on the calibration poses with this iteration's model.
        validation: the same on validation poses (if given).
        update_norm: ‖x‖ of the step that produced this model (0 for iteration 0).
        rank: rank of the stacked Jacobian used for that step.
        cost: Σ‖y_j‖² of this model (the least-squares cost, mixed rad / m as in the paper).
        step_fraction: the accepted fraction of the paper's step (1: the plain step; 1/2, 1/4, ...: shortened).
        damping: Levenberg–Marquardt damping of the accepted step (0: none).
    """

    iteration: int
    calibration: ErrorSummary
    validation: ErrorSummary | None
    update_norm: float
    rank: int
    cost: float = float("nan")
    step_fraction: float = 1.0
    damping: float = 0.0

    def to_dict(self) -> dict:
        return {"iteration": self.iteration, "calibration": self.calibration.to_dict(),
                "validation": None if self.validation is None else self.validation.to_dict(),
                "update_norm": float(self.update_norm), "rank": int(self.rank),
                "cost": float(self.cost), "step_fraction": float(self.step_fraction),
                "damping": float(self.damping)}


@dataclass(frozen=True)
class IdentificationResult:
    """Outcome of :func:`identify`.

    Attributes:
        robot: the calibrated robot (twists no longer unit-norm in general).
        converged: True when the update fell below ``tol`` before ``max_iterations``.
        status: ``"converged"``, ``"max_iterations"`` or ``"diverged"`` (the error grew and the best
            model so far was returned).
        history: one :class:`IterationRecord` per iteration, starting with the initial model.
        identifiability: rank / conditioning of the final stacked Jacobian.
        parameters_initial, parameters: (6n + 6,) parameter vectors before and after.
    """

    robot: Robot
    converged: bool
    status: str
    history: list[IterationRecord]
    identifiability: Identifiability
    parameters_initial: np.ndarray
    parameters: np.ndarray = field(repr=False)

    @property
    def iterations(self) -> int:
        return len(self.history) - 1


def _check_inputs(robot: Robot, Q: np.ndarray, T: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    Q = np.asarray(Q, dtype=float)
    T = np.asarray(T, dtype=float)
    if Q.ndim != 2 or Q.shape[1] != robot.n_joints:
        raise InputError(f"{name}: joint readings must have shape (m, {robot.n_joints}), got {Q.shape}")
    if T.shape != (len(Q), 4, 4):
        raise InputError(f"{name}: expected {len(Q)} tool poses of shape (4, 4), got {T.shape}")
    for arr, what in ((Q, "joint readings"), (T, "tool poses")):
        if not np.all(np.isfinite(arr)):
            row = int(np.argwhere(~np.isfinite(arr.reshape(len(arr), -1)))[0, 0])
            raise InputError(f"{name}: {what} contain NaN or inf (row {row})")
    return Q, T


#: step search when the paper's step raises the cost: halvings of the step, then LM damping (first, factor, last)
_SHORTENINGS = 6
#: plain steps tried past one that raised the cost before it is refused (Chamberlain's watchdog)
_WATCHDOG = 2
_DAMPING_FIRST, _DAMPING_GROWTH, _DAMPING_MAX = 1e-10, 10.0, 1e6
def _lower(new: float, old: float, T_a: np.ndarray) -> bool:
    """True when ``new`` is below ``old`` by more than rounding (a real decrease of the cost)."""
    return bool(new < old - pose_cost_rounding(old, T_a))


def _damped_step(J: np.ndarray, y: np.ndarray, lam: float, rcond: float, names: list[str]) -> SubspaceSolve:
    """Levenberg–Marquardt step ``min ‖J x − y‖² + lam · s_max² ‖D⁻¹ x‖²`` on the identifiable subspace.

    ``D`` is the column equilibration of :mod:`fgcal.records.identifiability`; ``lam = 0`` is the paper's
    step (eq. 32), larger ``lam`` shortens the step towards the scaled gradient direction.
    """
    ident, U, s, Vt, D, keep = identifiability_svd(J, rcond, names)
    sk = s[keep]
    z = Vt[keep].T @ ((U[:, keep].T @ y) * sk / (sk * sk + lam * s[0] ** 2))
    return SubspaceSolve(D * z, ident)


@dataclass(frozen=True)
class _Step:
    """One accepted (or tried) iterate: parameters, model, cost and how the step was taken."""

    P: np.ndarray
    model: Robot
    cost: float
    step_norm: float
    identifiability: Identifiability
    fraction: float = 1.0
    damping: float = 0.0


def _linearise(model: Robot, Q: np.ndarray, T_a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(y (6m,), J (6m, p)) of eqs. 10 and 27 at ``model`` (non-finite where the plain iteration ran away: the
    step solve then raises LinAlgError, which the callers handle)."""
    with np.errstate(over="ignore", invalid="ignore"):
        y = pose_error_space(T_a, model.fk(Q)).reshape(-1)
        return y, model.identification_jacobian(Q).reshape(len(y), -1)


def _plain_steps(robot: Robot, P: np.ndarray, model: Robot, cost: float, Q: np.ndarray, T_a: np.ndarray,
                 rcond: float, names: list[str], tries: int, room: int) -> list[_Step]:
    """Up to ``tries`` (at most ``room``) consecutive paper steps (eq. 32 + 45) from P: all of them up to the
    first whose cost is below ``cost``, or [] when none is. ``tries=1``: the single plain step, kept whatever
    its cost (the undamped iteration)."""
    out = []
    for _ in range(min(tries, room)):
        y, J = _linearise(model, Q, T_a)
        try:
            step = solve_identifiable(J, y, rcond, names)
        except np.linalg.LinAlgError:
            return []                 # the iteration ran into non-finite numbers: no step
        P = P + step.x
        c, model = _cost(robot, P, Q, T_a)
        out.append(_Step(P, model, c, float(np.linalg.norm(step.x)), step.identifiability))
        if tries == 1 or _lower(c, cost, T_a):
            return out
        if not np.isfinite(c):
            break
    return []


def _descent_step(robot: Robot, P: np.ndarray, model: Robot, cost: float, Q: np.ndarray, T_a: np.ndarray,
                  rcond: float, names: list[str]) -> _Step:
    """The first step below ``cost``: the paper's step shortened (1/2 .. 1/64), then LM-damped; when nothing
    lowers the cost, the last candidate (its cost not below ``cost``)."""
    y, J = _linearise(model, Q, T_a)
    step = solve_identifiable(J, y, rcond, names)
    candidates = [(step, 0.5 ** k, 0.0) for k in range(1, _SHORTENINGS + 1)]
    lam = _DAMPING_FIRST
    while lam <= _DAMPING_MAX:
        candidates.append((None, 1.0, lam))
        lam *= _DAMPING_GROWTH
    for cand, fraction, lam in candidates:
        cand = cand if cand is not None else _damped_step(J, y, lam, rcond, names)
        x = fraction * cand.x
        new_cost, new_model = _cost(robot, P + x, Q, T_a)
        if _lower(new_cost, cost, T_a):
            break
    return _Step(P + x, new_model, new_cost, float(np.linalg.norm(x)), cand.identifiability, fraction, lam)


def _cost(robot: Robot, P: np.ndarray, Q: np.ndarray, T_a: np.ndarray) -> tuple[float, Robot]:
    """(Σ‖y_j‖², model) of the parameter vector P (inf when the model is not finite)."""
    if not np.all(np.isfinite(P)):
        return float("inf"), robot
    with np.errstate(over="ignore", invalid="ignore"):    # a trial step may run away: then the cost is inf
        model = robot.with_parameters(P)
        y = pose_error_space(T_a, model.fk(Q))
        cost = float(np.sum(y * y))
    return (cost if np.all(np.isfinite(y)) and np.isfinite(cost) else float("inf")), model


def identify(robot: Robot, Q: np.ndarray, T_base_tool_measured: np.ndarray, *,
             max_iterations: int = 20, tol: float = 1e-12, rcond: float = DEFAULT_RCOND,
             validation: tuple[np.ndarray, np.ndarray] | None = None,
             callback=None, damping: bool = True, model: str | None = None) -> IdentificationResult:
    """Calibrate ``robot`` from measured tool poses by the paper's iterative least squares.

    The paper's step (eq. 32, ``x = J⁺ y``) is taken whenever it, or one of the next two plain steps
    (an overshoot that recovers), lowers the cost ``Σ‖y_j‖²``; when none does, the step is shortened (1/2,
    1/4, ... 1/64), then damped (Levenberg–Marquardt) until the cost drops, and when nothing lowers the cost
    the iteration stops there: converged at a minimum of the cost. When the damped iteration had to leave
    the paper's steps, the plain iteration is also run from the start, and its end point is returned when
    it converged and the damped one did not, or to a lower cost (an excursion longer than the watchdog that
    recovers; measured on rendered sets, docs/reliability-solvers.md). The plain
    iteration runs away when residuals are large (a few wrong poses): J is the derivative of a left
    perturbation of the model pose, y = log(T_a T_n⁻¹) needs J_r⁻¹(y) J, so its fixed point leaves the cost
    minimum, and Gauss–Newton's neglected second-order term gives the map eigenvalues above 1 in size
    (measured ρ up to 10, docs/reliability-solvers.md); every accepted damped step lowers the cost.

    Args:
        robot: the starting (nominal) model.
        Q: (m, n) joint readings [rad or m].
        T_base_tool_measured: (m, 4, 4) measured tool poses in the base frame [m].
        max_iterations: iteration limit.
        tol: stop when ‖x‖ < tol · (1 + ‖P‖) (x: the parameter update of eq. 45) or the cost decreases by
            less than ``tol`` relatively.
        rcond: relative singular-value threshold of the identifiable subspace.
        validation: optional ``(Q_val, T_val)`` evaluated at every iteration (not used for fitting).
        callback: optional ``f(record: IterationRecord)`` called after each iteration (progress).
        model: optional error-model name (``"dh"``, ``"dh+compliance"``, ... see
            :mod:`fgcal.kinematics.error_model`; home pose estimated): :func:`fgcal.solvers.core.identify_model.
            identify_with_model` instead of the paper's free POE (the default, None).
        damping: False gives the paper's undamped iteration (for studies; it can diverge): the best
            iterate is still returned, with status ``"diverged"`` when the last one was worse.

    Returns:
        :class:`IdentificationResult`; ``converged`` is True when the step or the cost decrease became
        negligible, or no damped step lowers the cost any more (a minimum of the cost); False when the
        iteration limit was hit.
    """
    Q, T_a = _check_inputs(robot, Q, T_base_tool_measured, "identify")
    if validation is not None:
        validation = _check_inputs(robot, *validation, "identify(validation)")
    if model is not None:   # an error model of fgcal.kinematics.error_model instead of the paper's free POE
        from fgcal.solvers.core.identify_model import identify_with_model

        return identify_with_model(robot, Q, T_a, model, (IdentificationResult, IterationRecord),
                                   max_iterations=max_iterations, tol=tol, rcond=rcond, validation=validation,
                                   callback=callback)
    if max_iterations < 1:
        raise InputError(f"max_iterations must be >= 1, got {max_iterations}")
    m, p = len(Q), robot.n_parameters
    if 6 * m < p:
        raise SolveError(f"identify: {m} poses give {6 * m} equations for {p} parameters; "
                         f"need at least {int(np.ceil(p / 6))} poses (eq. 29: m >= n + 1)")
    names = robot.parameter_names()

    def record(fit: Robot, it: int, step: float, rank: int, cost: float, fraction: float = 1.0,
               lam: float = 0.0) -> IterationRecord:
        cal = summarize_errors(T_a, fit.fk(Q))
        val = None if validation is None else summarize_errors(validation[1], fit.fk(validation[0]))
        rec = IterationRecord(it, cal, val, step, rank, cost, fraction, lam)
        if callback is not None:
            callback(rec)
        return rec

    P0 = robot.parameters()
    out = _iterate(robot, P0, Q, T_a, max_iterations, tol, rcond, names, damping, record)
    history = out[1]
    if damping and (out[0] != "converged" or len(history) == 1
                    or any(h.step_fraction < 1 or h.damping > 0 for h in history[1:])):
        # the damped iteration left the paper's steps: it can be slow along an ill-conditioned valley, or stop
        # where no damped step of the (first-order) Jacobian lowers the cost. Where the plain iteration
        # converges (after an excursion longer than the watchdog), it is run too and the converged end point
        # of lower cost is returned (the plain one is the paper's answer)
        plain = _iterate(robot, P0, Q, T_a, max_iterations, tol, rcond, names, False, record)
        if plain[0] == "converged" and (out[0] != "converged" or _lower(plain[1][-1].cost, history[-1].cost, T_a)):
            out = plain
    status, history, ident, fit, P = out
    if ident is None:
        ident = analyse(fit.identification_jacobian(Q).reshape(-1, p), rcond, names)
    return IdentificationResult(fit, status == "converged", status, history, ident, P0, P)


def _iterate(robot: Robot, P0: np.ndarray, Q: np.ndarray, T_a: np.ndarray, max_iterations: int, tol: float,
             rcond: float, names: list[str], damping: bool, record):  # noqa: ANN001, ANN202
    """One run of :func:`identify`'s iteration from ``P0``: (status, history, identifiability, model, P)."""
    P = P0.copy()
    cost, fit = _cost(robot, P, Q, T_a)
    history = [record(fit, 0, 0.0, 0, cost)]
    status, ident = "max_iterations", None
    best = (cost, fit, P)
    while len(history) <= max_iterations:
        it = len(history)
        try:
            # the paper's steps, kept when one of them (watchdog: up to 1 + _WATCHDOG in a row, an overshoot
            # may recover) gets below the current cost; else a shortened / damped step
            steps = _plain_steps(robot, P, fit, cost, Q, T_a, rcond, names,
                                 1 + _WATCHDOG if damping else 1, max_iterations + 1 - it)
            if damping and not steps:
                steps = [_descent_step(robot, P, fit, cost, Q, T_a, rcond, names)]
        except np.linalg.LinAlgError:
            raise SolveError(f"identify: the least-squares step failed at iteration {it} (SVD did not "
                             "converge): the pose data are not finite or wildly inconsistent") from None
        if not steps:                 # only the undamped iteration: it ran away into non-finite numbers
            status = "diverged"
            break
        new = steps[-1]
        ident = new.identifiability
        if damping and not _lower(new.cost, cost, T_a):
            status = "converged"      # no shortened or damped step lowers the cost: a minimum of the cost
            break
        if not np.isfinite(new.cost):
            status = "diverged"
            break
        decrease = cost - new.cost
        for k, st in enumerate(steps):
            history.append(record(st.model, it + k, st.step_norm, st.identifiability.rank, st.cost,
                                  st.fraction, st.damping))
        P, fit, cost = new.P, new.model, new.cost
        if cost < best[0]:
            best = (cost, fit, P)
        if new.step_norm < tol * (1 + np.linalg.norm(P)) or (damping and decrease <= tol * cost):
            status = "converged"
            break
    if cost > best[0] * (1 + 1e-9) + 1e-30:      # the undamped iteration ran away: hand back the best iterate
        cost, fit, P = best
        status = "diverged" if status != "converged" else status
    return status, history, ident, fit, P
