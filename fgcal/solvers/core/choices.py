"""Data-dependent defaults of a solve, decided on the dataset at hand by grouped cross-validation.

A default chosen on simulations (noise re-estimation, refining a declared camera, ...) is a guess about the
user's data; here each such choice is made on the user's calibration configurations instead: every candidate
is solved on all of them, then k folds of configurations (a configuration with all its images on one side) are
left out in turn and predicted from their joint readings by the candidate calibrated on the others
(:func:`fgcal.solvers.camera.graph.leave_out_residuals`: one Gauss–Newton step per fold from the candidate's solution).
The validation configurations of the dataset take no part.

Rule (the paired one-standard-error rule of :func:`fgcal.solvers.core.model_selection.one_standard_error`): the
candidates are ordered baseline first — "leave it as declared" — and the first one whose mean left-out RMS
[px] is within one paired standard error of the best is chosen. A candidate other than the baseline is taken
only when it predicts left-out images better by more than the image-to-image noise of that difference.
Every choice is recorded with its table (:class:`Choice`, ``result.metrics["choices"]``).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, replace
from functools import partial
from typing import Any

import numpy as np

from fgcal.errors import FgcalError, InputError
from fgcal.records.choices import RULE, Choice
from fgcal.records.result import CalibrationResult
from fgcal.records.scales import TargetScaleEvidence
from fgcal.validate import AUTO

log = logging.getLogger(__name__)

#: number of cross-validation folds (configurations) of the camera graph's choices
FOLDS = 5
#: fewest calibration configurations for a choice by cross-validation (else the baseline is kept, and said so)
MIN_CONFIGURATIONS = 8
@dataclass(frozen=True)
class ChosenSettings:
    """What reproduces a default graph solve without its cross-validations (:func:`replay_options`).

    Attributes:
        graph: the GraphOptions as chosen (noise sigmas, intrinsics refined or not).
        refit_k: the outlier refit threshold as chosen [robust σ] (None: no refit).

    A ``features: auto`` board's feature kinds are not replayed: they are chosen again on the problem solved.
    """

    graph: object
    refit_k: float | None


def replay_options(options, settings: ChosenSettings):  # noqa: ANN001, ANN201 - SolveOptions
    """``options`` (SolveOptions) that solve like the result ``settings`` came from, with its choices fixed instead
    of cross-validated: the chosen graph options, declared (= chosen) noise, the chosen refit threshold. For
    many solves on parts of one dataset (a learning curve) whose choices were made on all of it."""
    outliers = options.outliers
    if outliers is not None:
        outliers = replace(outliers, refit_k=settings.refit_k, refit_cv=False)
    return replace(options, graph=settings.graph, estimate_noise=False, outliers=outliers)


def config_folds(problem, k: int = FOLDS, seed: int = 0) -> list[np.ndarray] | None:  # noqa: ANN001 - VisionProblem
    """k random folds of the calibration configurations that have images (None: fewer than MIN_CONFIGURATIONS)."""
    cal = problem.images_of(calibration=True)
    configs = np.unique(problem.config_of_image[cal])
    if len(configs) < max(MIN_CONFIGURATIONS, k):
        return None
    perm = np.random.default_rng(seed).permutation(configs)
    return [np.sort(f) for f in np.array_split(perm, k)]


def left_out_rms(result: CalibrationResult, folds: Sequence[np.ndarray], score=None) -> dict[int, float]:  # noqa: ANN001
    """image index -> RMS [px] of that calibration image predicted by the fold that left it out. ``score``: a
    VisionProblem whose images are predicted instead of the result's own (indices then into it; e.g. the saddle
    corners only, :func:`choose_features`)."""
    from fgcal.solvers.camera.graph import leave_out_residuals

    return {i: float(np.sqrt(np.mean(np.sum(r * r, axis=1))))
            for i, r in leave_out_residuals(result, folds, score).items()}


#: a candidate's left-out scores: sample index (an image, a measurement row) -> its left-out RMS [px] or error [mm]
Scorer = Callable[[CalibrationResult], dict[int, float]]


def choose(what: str, candidates: Sequence[tuple[str, CalibrationResult | None]], folds: Sequence | None,
           names: Sequence[str], note: str = "", cache: dict[int, dict[int, float]] | None = None,
           score=None, scorer: Scorer | None = None, unit: str = "px",  # noqa: ANN001 - VisionProblem
           rule: str = RULE) -> tuple[Choice, CalibrationResult, dict[str, float]]:
    """Pick one of ``candidates`` (name, result), baseline first, by the rule of the module doc.

    A candidate whose solve failed or did not converge (None, or ``converged`` False) is listed and never chosen.
    Returns the choice, the chosen result and the chosen candidate's left-out mean squares by sample name
    [px² or mm²] (the held-out check's reference, :func:`fgcal.solvers.core.trust.held_out`). ``cache`` (id of a result
    -> its scores) lets a result that takes part in several choices be scored once (not shared between different
    ``score`` problems). ``score``: every candidate predicts this problem's left-out images (:func:`left_out_rms`;
    ``names`` are then its image names), so candidates that observe different features share one score.

    ``scorer``: how a candidate is scored, ``scorer(result) -> {sample index: left-out score}`` (default: the camera
    graph's :func:`left_out_rms` over ``folds`` and ``score``), so other solvers share this rule and its records:
    the hand-eye-only graph (left-out images through their reported tool poses, [px]) and the tracker graph
    (left-out measurement rows, ``unit`` "mm"); ``folds`` None means too few groups to cross-validate, ``rule``
    says how the folds were made.
    """
    cache = {} if cache is None else cache
    scorer = scorer or partial(left_out_rms, folds=folds, score=score)
    base_name, base = candidates[0]
    if folds is None:
        return Choice(what, base_name, base_name, rule=rule, unit=unit,
                      note=note or "too few calibration configurations to cross-validate: kept as declared"), base, {}
    usable = [(n, r) for n, r in candidates if r is not None and r.converged]
    if not any(n == base_name for n, _ in usable):
        usable.insert(0, (base_name, base))
    scores = {}
    for n, r in usable:
        if id(r) not in cache:
            try:
                cache[id(r)] = scorer(r)
            except RuntimeError as exc:   # gtsam: a fold's linear system is indeterminate (e.g. a marker left bare)
                log.info("choice of %s: candidate %s cannot be cross-validated (%s)", what, n,
                         str(exc).splitlines()[0])
                cache[id(r)] = {}
        if cache[id(r)]:
            scores[n] = cache[id(r)]
    if base_name not in scores:
        return Choice(what, base_name, base_name, rule=rule, unit=unit, note=note or (
            "the baseline could not be cross-validated (a fold's linear system was indeterminate): kept as declared")
                      ), base, {}
    usable = [(n, r) for n, r in usable if n in scores]
    common = sorted(set.intersection(*(set(s) for s in scores.values())))
    if len(common) < 2:
        return Choice(what, base_name, base_name, rule=rule, unit=unit, note="no calibration sample could be scored"
                      ), base, {}
    S = np.array([[scores[n][i] for i in common] for n, _ in usable])
    # here, not at the top: model_selection imports the tracker solvers, which fgcal compare does not need (0.1 s
    # of its start and of its workers' fork server; docs/speed.md section 15)
    from fgcal.solvers.core.model_selection import one_standard_error

    best, pick, mean, se = one_standard_error(S)
    count = "n_images" if unit == "px" else "n_rows"
    rows = [{"candidate": n, f"mean_{unit}": float(mean[k]), f"se_{unit}": float(se[k]), count: len(common),
             "chosen": k == pick} for k, (n, _) in enumerate(usable)]
    rows += [{"candidate": n, f"mean_{unit}": float("nan"), f"se_{unit}": float("nan"), count: 0, "chosen": False,
              "note": "solve failed or did not converge"} for n, r in candidates if all(n != u for u, _ in usable)]
    chosen_name, chosen = usable[pick]
    log.info("choice of %s by cross-validation: %s (%s)", what, chosen_name,
             ", ".join(f"{r['candidate']} {r[f'mean_{unit}']:.4f} {unit}" for r in rows))
    ms = {names[i]: scores[chosen_name][i] ** 2 for i in scores[chosen_name]}
    return Choice(what, base_name, chosen_name, rows, rule=rule, note=note, unit=unit), chosen, ms


__all__ = ["FOLDS", "MIN_CONFIGURATIONS", "REFIT_LOOSE", "Choice", "Scorer", "balance_kinds", "choose",
           "choose_features", "choose_refit", "choose_refit_threshold", "config_folds", "feature_subproblem",
           "left_out_rms", "refit_names"]


# ---------------------------------------------------------------------------------------------------------
# the metric scale against the robot's nominal dimensions

#: how well a robot's nominal link dimensions are known [m] when they serve as the metric reference of the
#: target-scale check (manufacturing tolerances of industrial arms are 0.1–1 mm; calibrations move lengths by a few)
ROBOT_DIMENSION_SIGMA_M = 2e-3


def target_scale_evidence(result: CalibrationResult) -> TargetScaleEvidence | None:
    """The printed target's scale as the robot's nominal dimensions see it: ``result``'s graph solved again (from
    its solution) with a free target scale and the kinematic prior tightened to ROBOT_DIMENSION_SIGMA_M on the
    lengths. Returns its :class:`~fgcal.records.scales.TargetScaleEvidence` (None when the result keeps no graph or
    the solve fails):
    a scale far from 1 means the declared marker length / square size (or the focal lengths) is off."""
    from fgcal.solvers.camera.graph import graph_inputs, model_name, solve_graph
    from fgcal.solvers.core import noise

    problem, opts, init = graph_inputs(result)
    if problem is None or not result.converged:
        return None
    if result.error_model.free_twists:   # the twists themselves: the prior on their line lengths
        o = replace(opts, estimate_target_scale=True, twist_prior_sigma_v_m=ROBOT_DIMENSION_SIGMA_M)
    else:
        o = replace(opts, estimate_target_scale=True, length_prior_sigma_m=ROBOT_DIMENSION_SIGMA_M)
    o = replace(o, model=model_name(opts, problem.robot), compute_covariance=True)
    try:
        r = solve_graph(problem, o, init, start=noise.kept_values(result))
    except (FgcalError, RuntimeError) as exc:       # gtsam's indeterminate system: no evidence
        log.info("target-scale check: the solve failed (%s)", str(exc).splitlines()[0])
        return None
    if "target_scale" not in r.metrics:
        return None
    return TargetScaleEvidence(float(r.metrics["target_scale"]), float(r.metrics["target_scale_sigma"]), r.status,
                               ROBOT_DIMENSION_SIGMA_M)


# ---------------------------------------------------------------------------------------------------------
# the joint camera graph's defaults

#: an estimated group sigma within this relative change of its declaration counts as unchanged (no candidate)
SAME_SIGMA = 0.05


def solve_graph_with_choices(problem, options, graph_solve: Callable  # noqa: ANN001
                             ) -> tuple[CalibrationResult, dict[str, float], object]:
    """The joint graph with its data-dependent defaults decided by cross-validation (module doc).

    Args:
        problem: the VisionProblem; options: its SolveOptions (``estimate_noise`` True / False / ``"auto"``,
            ``graph.estimate_intrinsics`` None = decide for a camera given in dataset.yaml).
        graph_solve: ``graph_solve(GraphOptions) -> CalibrationResult`` (one graph solve with the outlier stages);
            for a ``features: auto`` problem ``graph_solve(GraphOptions, problem)`` (the candidates' problems).
    Returns:
        the chosen result (its covariance computed, ``metrics["choices"]`` with every choice and its table),
        the chosen candidate's left-out mean squares by image name [px²] ({} when no CV ran) and the problem it
        was solved on (``problem``, or for ``features: auto`` the chosen feature kinds' :func:`feature_subproblem`).

    Choices: for a ChArUco board with ``features: auto``, the feature kinds (:func:`choose_features`); the noise
    (``declared`` / ``estimated`` / one group estimated, when the estimate moved more than one group), then, for a
    declared camera, ``declared camera`` / ``refined intrinsics``, then the outlier refit threshold
    (:func:`choose_refit`, with the outlier stages). The error model is not chosen here
    (docs/trust.md: a compliance term chosen on 12 configurations made the exports lossy for nothing).
    """
    from fgcal.solvers.core import noise, rounds
    from fgcal.vision.boards import BoardFeatures

    g = options.graph
    mode = options.estimate_noise
    auto_features = getattr(problem, "features", None) is BoardFeatures.AUTO
    intr_auto = g.estimate_intrinsics is None and problem.camera_sigma is None and problem.camera is not None
    out = options.outliers
    refit_auto = out is not None and out.refit_k is not None and out.refit_cv
    folds = config_folds(problem) if (mode is AUTO or intr_auto or auto_features or refit_auto) else None
    cache: dict[int, dict[int, float]] = {}
    choices: list[Choice] = []
    ref_ms: dict[str, float] = {}
    with rounds.deferred_covariance():
        if auto_features:
            c, problem, chosen, g = choose_features(problem, g, graph_solve, folds)
            choices.append(c)
            graph_solve = partial(graph_solve, problem=problem)
        else:
            chosen = graph_solve(g)
        names = problem.image_names
        chosen_opts, estimate = g, None
        if mode is not False:
            est_res, estimate = noise.solve_joint_graph(problem, g, graph_solve, first=chosen)
            cands = _noise_candidates(problem, g, chosen, est_res, estimate, graph_solve)
            if mode is True:
                choices.append(Choice("noise", "declared", "estimated", note="asked for (estimate_noise=True)"))
                chosen, chosen_opts = est_res, cands[1][2] if len(cands) > 1 else g   # [1]: all groups estimated
            else:
                c, chosen, ref_ms = choose("noise", [(n, r) for n, r, _ in cands], folds, names, cache=cache)
                choices.append(c)
                chosen_opts = next(o for n, r, o in cands if n == c.chosen)
        if intr_auto:
            refined, failed = _refined_intrinsics(graph_solve, replace(chosen_opts, estimate_intrinsics=True))
            c, chosen, ms = choose("intrinsics", [("declared camera", chosen), ("refined intrinsics", refined)], folds,
                                   names, cache=cache, note=failed)
            choices.append(c)
            ref_ms = ms or ref_ms
            chosen_opts = replace(chosen_opts, estimate_intrinsics=c.chosen == "refined intrinsics")
        if refit_auto:
            c, chosen, ms = choose_refit(chosen, folds)
            choices.append(c)
            ref_ms = ms or ref_ms
    rounds.finish_covariance(chosen)
    refit_k = chosen.options.get("outliers", {}).get("refit_k") if out is not None else None
    chosen.replay = ChosenSettings(chosen_opts, refit_k)
    evidence = target_scale_evidence(chosen) if options.trust_checks else None
    if evidence is not None:
        chosen.set_target_scale_evidence(evidence)
    if estimate is not None:
        used = any(c.what == "noise" and c.chosen != "declared" for c in choices)
        chosen.set_noise_estimation(replace(estimate, used=used))
    chosen.add_choices(choices, replace=True)
    return chosen, ref_ms, problem


def feature_subproblem(problem, features: str):  # noqa: ANN001, ANN201 - VisionProblem
    """The ``features: auto`` problem (saddle and marker corners, a ChArUco board's ``both`` map) observing only
    ``features`` (:data:`fgcal.vision.boards.AUTO_FEATURES`): ``corners`` keeps the saddle corners, ``markers`` the
    marker corners (as single points of the same map), ``both`` all. Images left without a feature are skipped
    (listed in ``skipped``); configurations, map and noise are kept, so candidates share their configurations."""
    from fgcal.vision.boards import AUTO_FEATURES, is_marker_corner_id

    if features not in AUTO_FEATURES:
        raise InputError(f"features must be one of {list(AUTO_FEATURES)}, got {features!r}")
    if features == "both":
        return replace(problem, features="")
    markers = features == "markers"
    names, cfgs, obs, skipped = [], [], [], list(problem.skipped)
    for name, c, o in zip(problem.image_names, problem.config_of_image, problem.observations, strict=True):
        sel = o.select(is_marker_corner_id(o.marker_ids) == markers)
        if not len(sel.marker_ids):
            skipped.append((name, f"no {'marker' if markers else 'saddle'} corner (features: {features})"))
            continue
        names.append(name)
        cfgs.append(int(c))
        obs.append(sel)
    if not obs:
        raise InputError(f"features: {features}: no image shows a {'marker' if markers else 'saddle'} corner")
    return replace(problem, image_names=names, config_of_image=np.array(cfgs, int), observations=obs,
                   skipped=skipped, features="")


def choose_features(problem, g, graph_solve: Callable, folds: Sequence[np.ndarray] | None  # noqa: ANN001
                    ) -> tuple[Choice, object, CalibrationResult, object]:
    """``features: auto``: the joint graph (declared noise, the outlier stages) solved on both kinds (``both``, with
    the marker-corner scale: the baseline), the saddle corners (``corners``) and the marker corners (``markers``),
    each cross-validated on the SAME left-out saddle corners (the ``corners`` candidate's, after its outlier
    stages), chosen by the rule of the module doc (:data:`fgcal.vision.boards.AUTO_FEATURES`, baseline first).

    The ``both`` candidate weighs the two kinds against each other by their residuals (:func:`balance_kinds`).
    ``graph_solve(GraphOptions, problem)``. Returns the choice, the chosen :func:`feature_subproblem`, its result
    and the GraphOptions it was solved with (``g``, or for ``both`` the balanced marker-corner sigmas). A candidate
    whose solve fails is listed and not chosen; the baseline's failure is raised.
    """
    from fgcal.solvers.camera.graph import graph_inputs
    from fgcal.vision.boards import AUTO_FEATURES

    subs = {f: feature_subproblem(problem, f) for f in AUTO_FEATURES}
    g_both, both, balance = balance_kinds(subs["both"], g, partial(graph_solve, problem=subs["both"]))
    cands: list[tuple[str, CalibrationResult | None]] = [(AUTO_FEATURES[0], both)]
    for f in AUTO_FEATURES[1:]:
        try:
            cands.append((f, graph_solve(g, problem=subs[f])))
        except (FgcalError, RuntimeError) as exc:
            log.info("features: auto: the %s candidate failed (%s)", f, str(exc).splitlines()[0])
            cands.append((f, None))
    saddle = dict(cands).get("corners")
    kept = None if saddle is None else graph_inputs(saddle)[0]
    score = subs["corners"] if kept is None else kept   # the saddle corners that candidate kept
    note = "" if folds is None else "every candidate scored on the same left-out saddle corners"
    if balance:
        note = "; ".join(n for n in (note, f"both: {balance}") if n)
    c, chosen, _ = choose("features", cands, folds, score.image_names, cache={}, score=score, note=note)
    return c, subs[c.chosen], chosen, g_both if c.chosen == "both" else g


#: ``features: auto``'s ``both`` candidate: at most this many re-weighted solves of :func:`balance_kinds`
BALANCE_ROUNDS = 3
#: ... and the marker-corner groups' residual level within this relative difference of the saddle corners' counts
#: as balanced
BALANCE_TOLERANCE = 0.1


def balance_kinds(problem, g, solve: Callable) -> tuple[object, CalibrationResult, str]:  # noqa: ANN001
    """Both feature kinds of a ChArUco board on one footing: the graph solved on ``problem`` (saddle and marker
    corners) with the marker-corner groups' sigmas rescaled until their residual level (the variance-component
    scale s_g = sqrt(e_gᵀ e_g / r_g) of :mod:`fgcal.solvers.core.noise`) equals the saddle corners' (within
    BALANCE_TOLERANCE, at most BALANCE_ROUNDS re-solves). The saddle corners' sigma (the declared one) and the
    encoders' stay: this decides only how the kinds weigh against each other, not the noise level (that is the
    noise choice's, after). Why: the marker corners' sigmas come from the edge refinement's noise model, made on
    clean renders, not from the dataset's declaration; on lossy or small images (a JPEG rosbag at 640x480: the
    model's 0.024 px against ~0.05 px of residuals, while the declared 0.5 px of the saddle corners is 12x their
    residuals) the declared weights gave the marker corners ~500x their due weight against the saddle corners, and
    the ``both`` solve's sigmas were too small for the marker corners' JPEG shifts (docs/targets.md).

    ``solve(GraphOptions)``: one graph solve of ``problem``. Returns the GraphOptions of the returned result, the
    result, and a one-line account ("" when nothing was rescaled: no marker-corner group, a group the data do not
    determine, or already balanced)."""
    from fgcal.solvers.core import noise, rounds

    result = solve(g)
    sig = noise.joint_graph_sigmas(problem, g)
    markers = [k for k in sig if k.startswith("corners_")]
    opts, factors, n = g, dict.fromkeys(markers, 1.0), 0
    for _ in range(BALANCE_ROUNDS):
        if not result.converged:
            break
        stats = noise.result_statistics(result)
        saddle = stats.get("corners")
        if saddle is None or not saddle.identifiable:
            break
        ratio = {m: stats[m].scale / saddle.scale for m in markers if m in stats and stats[m].identifiable}
        if all(abs(r - 1.0) <= BALANCE_TOLERANCE for r in ratio.values()):
            break
        sig = {**sig, **{m: sig[m] * r for m, r in ratio.items()}}
        trial = noise.with_sigmas(g, sig)
        with rounds.starting_from(noise.kept_values(result) if result.status == "converged" else None):
            new = solve(trial)
        if not new.converged:
            log.info("features: auto: the re-weighted both solve did not converge; kept the previous weights")
            break
        result, opts, n = new, trial, n + 1
        factors = {m: factors[m] * ratio.get(m, 1.0) for m in markers}
    if not n:
        return opts, result, ""
    text = ", ".join(f"{m} x{f:.3g}" for m, f in factors.items())
    log.info("features: auto: both kinds balanced to the saddle corners' residual level (%s; %d solves)", text, n)
    return opts, result, f"marker-corner sigmas rescaled to the saddle corners' residual level ({text})"


def _refined_intrinsics(graph_solve: Callable, g) -> tuple[CalibrationResult | None, str]:  # noqa: ANN001
    """The refined-intrinsics candidate, or (None, why) when its solve fails — e.g. on data the joint readings do not
    fit, LM can drive fy through zero: the candidate then loses, the declared camera stays, and the verdict is the
    trust checks' (never a crash of the default solve)."""
    from fgcal.solvers.core import rounds

    try:
        with rounds.starting_from(None):
            return graph_solve(g), ""
    except FgcalError as exc:
        log.warning("the refined-intrinsics candidate failed: %s", exc)
        return None, f"refined intrinsics failed: {exc}"


def _noise_candidates(problem, g, declared: CalibrationResult, estimated: CalibrationResult, estimate,  # noqa: ANN001
                      graph_solve: Callable) -> list[tuple[str, CalibrationResult, object]]:
    """(name, result, GraphOptions) of the noise candidates: declared, estimated, and each changed group alone."""
    from fgcal.solvers.core import noise, rounds

    base = noise.joint_graph_sigmas(problem, g)
    changed = [k for k, v in estimate.estimated.items() if abs(v / base[k] - 1.0) > SAME_SIGMA]
    out = [("declared", declared, g)]
    if not changed:
        return out
    out.append(("estimated", estimated, noise.with_sigmas(g, estimate.estimated)))
    if len(changed) > 1:
        start = noise.kept_values(estimated) if estimated.status == "converged" else None
        for k in changed:
            sig = {**base, k: estimate.estimated[k]}
            opts = noise.with_sigmas(g, sig)
            with rounds.starting_from(start):
                out.append((f"{k} estimated", graph_solve(opts), opts))
    return out


def camera_refutation(problem, options, staged: CalibrationResult) -> Choice:  # noqa: ANN001
    """For a method that keeps a declared camera (staged): whether refining the intrinsics predicts left-out
    calibration images better — the joint graph solved with the declared and with refined intrinsics (declared
    noise, the outlier stages, started from ``staged``) and cross-validated as in :func:`choose`."""
    from fgcal.solvers.camera.graph import solve_graph
    from fgcal.solvers.core import rounds
    from fgcal.solvers.core.outliers import solve_graph_robust

    folds = config_folds(problem)
    names = ("declared camera", "refined intrinsics")
    if folds is None:
        return Choice("intrinsics", names[0], names[0], note="too few calibration configurations to cross-validate")
    p = replace(problem, initial={**problem.initial, **staged.transforms})
    init = {"markers": staged.marker_map.T_target_marker}
    g = replace(options.graph, compute_covariance=False)

    def solve(opts):  # noqa: ANN001, ANN202
        if options.outliers is not None:
            return solve_graph_robust(p, opts, init, staged, options.outliers)[0]
        return solve_graph(p, opts, init)
    with rounds.deferred_covariance():
        cands = [(names[0], solve(replace(g, estimate_intrinsics=False))),
                 (names[1], solve(replace(g, estimate_intrinsics=True)))]
        choice = choose("intrinsics", cands, folds, p.image_names)[0]
    evidence = target_scale_evidence(cands[0][1])
    if evidence is not None:
        staged.set_target_scale_evidence(evidence)
    return choice


# ---------------------------------------------------------------------------------------------------------
# the outlier refit threshold

#: the looser refit candidate: this many times the declared threshold (4 -> 8 robust sigmas, the gate's)
REFIT_LOOSE = 2.0


def refit_names(k0: float) -> dict[float | None, str]:
    """The refit-threshold candidates, baseline first: the declared ``k0`` [robust σ], no refit, REFIT_LOOSE x k0."""
    return {k0: f"{k0:g} robust σ (declared)", None: "no refit", REFIT_LOOSE * k0: f"{REFIT_LOOSE * k0:g} robust σ"}


def choose_refit_threshold(k0: float, declared: CalibrationResult, declared_key: Hashable,
                           at: Callable[[float | None], tuple[Hashable, Callable[[], CalibrationResult]]],
                           folds: Sequence | None, names: Sequence[str], what: str = "the corners", **how: Any
                           ) -> tuple[Choice, CalibrationResult, dict[str, float], float | None]:
    """The outlier refit threshold by the rule of the module doc, for any solver with a refit stage: the declared
    ``k0`` (``declared``, its result), no refit and REFIT_LOOSE x ``k0`` (:func:`refit_names`).

    ``at(k) -> (key, solve)``: what threshold ``k`` (None: no refit) leaves out, as a hashable ``key`` (equal keys:
    the same data left out), and a thunk that solves with it. Candidates that leave out the same data as an earlier
    one are one candidate (not solved); when all do (a clean set) no cross-validation runs. ``**how``: the scoring
    of :func:`choose` (``score``, ``scorer``, ``unit``, ``rule``) — every candidate must be scored on the same
    samples, those the declared threshold keeps (``what`` names them in the note). Returns the choice, the chosen
    result (its ``options["outliers"]["refit_k"]`` the chosen threshold), its left-out mean squares by name (as
    :func:`choose`) and the chosen threshold."""
    label = refit_names(k0)
    unit, rule = how.get("unit", "px"), how.get("rule", RULE)
    if folds is None:       # no CV: the other thresholds are not even solved
        return Choice("outlier refit", label[k0], label[k0], rule=rule, unit=unit, note=(
            "too few calibration groups to cross-validate: kept as declared")), declared, {}, k0
    cands: list[tuple[str, CalibrationResult]] = [(label[k0], declared)]
    seen, same, by_name = {declared_key: label[k0]}, [], {label[k0]: k0}
    for k in (None, REFIT_LOOSE * k0):
        key, solve = at(k)
        if key in seen:
            same.append(f"{label[k]} leaves out the same {what.removeprefix('the ')} as {seen[key]}")
            continue
        seen[key] = label[k]
        cands.append((label[k], solve()))
        by_name[label[k]] = k
    if len(cands) == 1:
        return Choice("outlier refit", label[k0], label[k0], rule=rule, unit=unit, note=(
            f"no refit and {label[REFIT_LOOSE * k0]} leave out the same {what.removeprefix('the ')}: nothing to "
            "cross-validate")), declared, {}, k0
    note = "; ".join([*same, f"every candidate scored on {what} the declared threshold keeps"])
    c, chosen, ms = choose("outlier refit", cands, folds, names, note=note, cache={}, **how)
    k = by_name[c.chosen]
    chosen.note_options(outliers={**chosen.options.get("outliers", {}), "refit_k": k})
    return c, chosen, ms, k


def choose_refit(result: CalibrationResult, folds: Sequence[np.ndarray] | None
                 ) -> tuple[Choice, CalibrationResult, dict[str, float]]:
    """The camera graph's outlier refit threshold (:func:`choose_refit_threshold`): the declared ``refit_k`` (the
    baseline), no refit (the robust Huber solve as it is) and REFIT_LOOSE x ``refit_k`` — each from the same robust
    solve (:func:`fgcal.solvers.core.outliers.refit`: one solve per threshold that leaves out other corners).

    Every candidate is scored on the same left-out corners — those the declared threshold keeps (``score=`` of
    :func:`choose`): a candidate that keeps a corner the baseline leaves out is judged by how well it predicts the
    other corners, not by that corner. A looser threshold leaves out a subset, so the same count is the same corners.
    ``result``: a solve of :func:`fgcal.solvers.core.outliers.solve_graph_robust` at the declared threshold. Returns
    as :func:`choose`."""
    from fgcal.solvers.camera.graph import graph_inputs
    from fgcal.solvers.core.outliers import refit, refit_rejections

    start = None if result.solve_state is None else result.solve_state.refit_start
    k0 = None if start is None else start.opts.refit_k
    base_name = "declared" if k0 is None else refit_names(k0)[k0]
    if start is None or k0 is None:
        return Choice("outlier refit", base_name, base_name, note="no refit stage to choose"), result, {}

    def at(k: float | None) -> tuple[int, Callable[[], CalibrationResult]]:
        p, rej = refit_rejections(start, k)
        return rej.corners.get("refit", 0), lambda: refit(start, k, (p, rej))[0]
    out = result.outliers
    n0 = (out.corners_dropped or {}).get("refit", 0) if out is not None else 0
    score = graph_inputs(result)[0]     # the corners the declared threshold keeps
    c, chosen, ms, _ = choose_refit_threshold(k0, result, n0, at, folds, score.image_names, score=score)
    return c, chosen, ms
