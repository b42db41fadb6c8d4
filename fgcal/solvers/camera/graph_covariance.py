"""Uncertainty and identifiability of a joint-graph solution.

* Covariance: ``gtsam.Marginals`` joint marginal of the calibration parameters (twists, hand-eye, markers,
  intrinsics). When Marginals refuses (Cholesky on an ill-conditioned problem), the fallback eliminates the
  joint-value variables from the linearised graph (a Schur complement, computed by GTSAM's partial
  elimination) and takes the pseudo-inverse of the parameter information on its identifiable subspace.
* Identifiability: the same Schur complement of the *data-only* graph (corner and encoder factors plus the
  gauge factor; no regularising priors), i.e. the whitened measurement Jacobian's Gram matrix on the
  parameters; its singular values, rank and unidentifiable directions go into the result.

Both come from one linearisation and one partial elimination (:func:`shared_schur`): the factors of the graph that
are not in the data graph (the priors) touch parameters only, so the graph's Schur complement on the parameters is
the data graph's plus those priors, and ``gtsam.Marginals`` of that reduced graph is the joint marginal of the
parameters (the same Cholesky on the parameters' Schur complement as Marginals of the whole graph, which eliminates
the joint values first). A graph whose extra factors touch a joint value falls back to two linearisations.
"""

from __future__ import annotations

import gtsam
import numpy as np

from fgcal.records.identifiability import DEFAULT_RCOND, CovarianceSummary, Identifiability


def schur_information(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, param_keys: list[int],
                       nuisance_keys: list[int]) -> np.ndarray:
    """Dense information matrix of ``param_keys`` after eliminating ``nuisance_keys`` (in key order)."""
    lin = graph.linearize(values)
    if nuisance_keys:
        _, remaining = lin.eliminatePartialMultifrontal(gtsam.Ordering(nuisance_keys))
    else:
        remaining = lin
    info, _ = remaining.hessian(gtsam.Ordering(param_keys))
    return np.asarray(info)


def shared_schur(graph: gtsam.NonlinearFactorGraph, data_graph: gtsam.NonlinearFactorGraph, values: gtsam.Values,
                 nuisance_keys: list[int]) -> tuple[gtsam.GaussianFactorGraph, gtsam.GaussianFactorGraph] | None:
    """(the graph, the data graph) linearised at ``values`` with ``nuisance_keys`` eliminated, from one
    linearisation of ``graph`` and one partial elimination of its data factors (``data_graph``'s factors are
    factors of ``graph``); None when that does not hold or a factor outside the data graph touches a nuisance key
    (then its Schur complement is not the data graph's plus that factor)."""
    wrappers = [graph.at(i) for i in range(graph.size())]      # alive: pybind11 returns these same objects below
    position = {id(f): i for i, f in enumerate(wrappers)}
    in_data = [position.get(id(data_graph.at(j))) for j in range(data_graph.size())]
    if None in in_data or len(set(in_data)) != len(in_data):
        return None
    lin = graph.linearize(values)
    if lin.size() != graph.size():
        return None
    data, priors = gtsam.GaussianFactorGraph(), gtsam.GaussianFactorGraph()
    data_set, nuisance = set(in_data), set(nuisance_keys)
    for i in range(lin.size()):
        f = lin.at(i)
        if i in data_set:
            data.push_back(f)
        elif nuisance.intersection(f.keys()):
            return None
        else:
            priors.push_back(f)
    remaining = data.eliminatePartialMultifrontal(gtsam.Ordering(nuisance_keys))[1] if nuisance_keys else data
    full = gtsam.GaussianFactorGraph()
    full.push_back(remaining)
    full.push_back(priors)
    return full, remaining


#: margin over the rounding floor of singular values taken as sqrt(eig(AᵀA)) (see gram_rcond)
_GRAM_FLOOR_MARGIN = 10.0


def gram_rcond(rcond: float, n: int) -> float:
    """The relative singular-value threshold usable when the singular values come from the Gram matrix.

    ``eig(AᵀA)`` is exact only to about ``n · eps · λ_max``, so singular values taken as its square roots carry
    rounding of ``sqrt(n · eps) · s_max`` (1.5e-7 for 100 parameters): a null direction comes out anywhere
    below that, depending on the CPU and BLAS build. A threshold under the floor (DEFAULT_RCOND = 1e-8) would
    count rounding as rank; the threshold is raised to ``10 · sqrt(n · eps)`` there.
    """
    return max(float(rcond), _GRAM_FLOOR_MARGIN * float(np.sqrt(max(n, 1) * np.finfo(float).eps)))


def identifiability_from_information(info: np.ndarray, names: list[str], rcond: float) -> Identifiability:
    """Identifiability from an information matrix Λ = AᵀA: singular values of A are sqrt(eig(Λ)).

    Column equilibration as in :mod:`fgcal.records.identifiability` (D = diag(Λ)^-1/2); the threshold is
    ``gram_rcond(rcond, n)`` (the Gram matrix's rounding floor), which the result records as its rcond.
    """
    d = np.sqrt(np.clip(np.diag(info), 0, None))
    D = np.where(d > 0, 1.0 / np.where(d > 0, d, 1.0), 1.0)
    w, V = np.linalg.eigh(D[:, None] * info * D[None, :])
    order = np.argsort(w)[::-1]
    s = np.sqrt(np.clip(w[order], 0, None))
    V = V[:, order]
    rcond = gram_rcond(rcond, len(s))
    keep = s > rcond * s[0] if s.size else np.zeros(0, bool)
    rank = int(keep.sum())
    null = (V[:, ~keep].T * D)
    if len(null):
        null /= np.linalg.norm(null, axis=1, keepdims=True)
    cond = float(s[0] / s[keep][-1]) if rank else float("inf")
    return Identifiability(len(s), rank, s, cond, rcond, null, names)


def inverse_on_identifiable_subspace(info: np.ndarray) -> tuple[np.ndarray, int]:
    """Covariance from an information matrix: equilibrated so that the stiff gauge factor (σ ~ 1e-6) does
    not swamp the threshold, then inverted on the eigenvectors above 1e-12 of the largest eigenvalue."""
    d = np.sqrt(np.clip(np.diag(info), 1e-300, None))
    w, V = np.linalg.eigh(info / d[:, None] / d[None, :])
    keep = w > 1e-12 * w.max()
    inv = (V[:, keep] / w[keep]) @ V[:, keep].T
    return inv / d[:, None] / d[None, :], int(keep.sum())


def covariance_and_identifiability(result, graph: gtsam.NonlinearFactorGraph,
                                   data_graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, L,
                                   rcond: float = DEFAULT_RCOND) -> None:
    """Fill ``result.parameter_sigmas``, ``correlation``, ``identifiability`` and uncertainty metrics in place."""
    pkeys = L.param_keys()
    vector_keys = {*L.twist_keys, *getattr(L, "kin_keys", []), L.intr_key, L.scale_key,   # kin_keys: error-model δ
                   getattr(L, "mc_scale_key", None)}
    dims = [values.atVector(k).size if k in vector_keys else 6 for k in pkeys]
    offsets = np.concatenate([[0], np.cumsum(dims)])
    nuisance = list(L.joint_keys.values())
    shared = shared_schur(graph, data_graph, values, nuisance)
    cov, rank = None, None
    method = "marginals"
    try:
        marginals = gtsam.Marginals(graph, values) if shared is None else gtsam.Marginals(shared[0], values)
        jm = marginals.jointMarginalCovariance(pkeys)
        cov = np.zeros((offsets[-1], offsets[-1]))
        for a, ka in enumerate(pkeys):
            for b, kb in enumerate(pkeys):
                cov[offsets[a]:offsets[a + 1], offsets[b]:offsets[b + 1]] = jm.at(ka, kb)
    except RuntimeError:
        method = "schur-pinv"
    if cov is None:
        info = schur_information(graph, values, pkeys, nuisance) if shared is None else \
            np.asarray(shared[0].hessian(gtsam.Ordering(pkeys))[0])
        cov, rank = inverse_on_identifiable_subspace(info)
    sig = np.sqrt(np.clip(np.diag(cov), 0, None))
    result.parameter_sigmas = sig
    safe = np.where(sig > 0, sig, 1.0)
    result.correlation = cov / safe[:, None] / safe[None, :]
    result.covariance = cov
    summary = CovarianceSummary(method, rank)
    if "target_scale" in result.parameter_names:
        # metric scale: the printed-marker scale factor and how well the data (with the robot-dimension
        # prior as the metric reference) determine it
        k = result.parameter_names.index("target_scale")
        prior = float(result.options.get("target_scale_prior_sigma", 0.02))
        summary = CovarianceSummary(method, rank, float(result.parameter_values[k]), float(sig[k]),
                                    bool(sig[k] < 0.5 * prior))   # determined: the data halve the prior at least
    result.set_covariance_summary(summary)
    data_info = schur_information(data_graph, values, pkeys, nuisance) if shared is None else \
        np.asarray(shared[1].hessian(gtsam.Ordering(pkeys))[0])
    result.identifiability = identifiability_from_information(data_info, result.parameter_names, rcond)
