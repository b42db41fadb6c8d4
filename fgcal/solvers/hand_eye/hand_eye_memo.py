"""What one default hand-eye-only solve computes many times, computed once (issue 18's budget).

The default graph solve (outlier gates and refit, the tool-pose prior CV, the declared camera against refined
intrinsics, the image-rejection CV) builds many variants of one :class:`~fgcal.solvers.hand_eye.hand_eye_only.
HandEyeProblem` — the same images with a few corners left out, other tool-pose sigmas, the intrinsics refined —
and each variant used to run its own PnP per image, AX = ZB closed form, frame check and LM solve from the staged
start. A :class:`SolveMemo` travels with the problem (``HandEyeProblem.memo``; ``dataclasses.replace`` passes it to
every variant) and keeps, keyed by the *content* they depend on (:func:`digest` of the corners, ids, target points,
reported poses, camera and settings, never object identity):

* ``pnp``: each image's PnP pose and residuals (an image whose corners the gate did not touch is not solved again;
  the validation images are solved once per camera);
* ``staged``: PnP + AX = ZB (+ the frame check) of a set of calibration images, and the AX = ZB of a set of poses
  (the staged solve with and without the frame check share it);
* ``lm``: the converged LM solution of a hand-eye graph (the same graph is not solved again, whatever its start);
* ``starts``: the shared start of the CVs' internal solves (:func:`fgcal.solvers.hand_eye.hand_eye_only.
  fold_settings`);
* ``warm``: the last solution per graph structure (tool poses held or free, intrinsics fixed or refined), the
  start of the next solve of that structure (:func:`fgcal.solvers.hand_eye.hand_eye_only._solve_graph_once`) — the
  only entry that changes what LM is given: it starts nearer the minimum it converges to anyway;
* ``loose``: where a solve at a looser tolerance (a refit candidate, only scored) stopped, the start of the same
  graph's solve to 1e-8 when that candidate is returned;
* ``points``: each image's target points per marker map (the one entry keyed by identity, see the field);
* ``results``: the result of an internal solve (a CV candidate or fold, started from the CVs' shared start) by the
  content of its graph, its LM tolerance and what else the result records: an internal solve of a graph solved
  before returns that result object (its linearisation and one-step fold scores included) instead of building it
  again around the memo's LM solution (:func:`fgcal.solvers.hand_eye.hand_eye_only._solve_graph_once`);
* ``linear``: a graph linearised at an LM solution, by the graph's content (target points to the bit) and kept with
  that solution (the same ``gtsam.Values`` object): the marginals of a returned solve whose LM solution a CV candidate
  linearised for its one-step folds, or the reverse, linearise once
  (:func:`fgcal.solvers.hand_eye.hand_eye_only._linearized`).

The first three, ``points``, ``results`` and ``linear`` are exact (the same inputs give the same outputs, to the
bit); the warm starts move a solution only within LM's convergence tolerance (docs/hand-eye.md, "Where the
hand-eye default's time goes"; docs/speed.md section 20).
"""

from __future__ import annotations

import hashlib
from collections import Counter
from dataclasses import dataclass, field

import numpy as np


def digest(*parts: object) -> bytes:
    """A 16-byte digest of ``parts`` by content (arrays by dtype, shape and bytes; anything else by ``repr``)."""
    h = hashlib.blake2b(digest_size=16)
    for x in parts:
        if isinstance(x, np.ndarray):
            h.update(f"{x.dtype.str}{x.shape}".encode())    # dtype.str: str(dtype) was half of the hashing time
            h.update(np.ascontiguousarray(x).tobytes())
        else:
            h.update(repr(x).encode())
        h.update(b"\x1f")
    return h.digest()


@dataclass
class SolveMemo:
    """The caches of one default hand-eye solve (see the module docstring); ``counts``: hits and misses per cache."""

    pnp: dict[bytes, tuple] = field(default_factory=dict)
    staged: dict[bytes, tuple] = field(default_factory=dict)
    lm: dict[bytes, tuple] = field(default_factory=dict)
    starts: dict[bytes, tuple] = field(default_factory=dict)
    warm: dict[tuple, object] = field(default_factory=dict)      # structure -> gtsam.Values
    #: a graph's LM key (at 1e-8) -> where its solve at a looser tolerance stopped: the start of its solve to 1e-8
    loose: dict[bytes, object] = field(default_factory=dict)
    #: (id of a marker map, feature ids) -> (that map, its target points): the one entry keyed by identity, safe as
    #: marker maps are immutable and the entry keeps its map alive (its id is not reused while the memo lives)
    points: dict[tuple, tuple] = field(default_factory=dict)
    #: an internal solve's result key -> (its marker map, the CalibrationResult): shared, read-only (scored only)
    results: dict[bytes, tuple] = field(default_factory=dict)
    #: a graph's content -> (its LM solution, the graph linearised there)
    linear: dict[bytes, tuple] = field(default_factory=dict)
    #: LM's relative cost decrease to stop at (the solver's 1e-8; looser inside the re-solved folds of
    #: :func:`fgcal.solvers.hand_eye.hand_eye_only.resolved_image_rms`, which only score left-out images)
    relative_tolerance: float = 1e-8
    counts: Counter = field(default_factory=Counter)

    def get(self, cache: str, key: bytes) -> tuple | None:
        hit = getattr(self, cache).get(key)
        self.counts[f"{cache} {'hit' if hit is not None else 'miss'}"] += 1
        return hit


__all__ = ["SolveMemo", "digest"]
