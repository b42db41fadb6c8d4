"""The record of the hand-eye graph's tool-pose prior chosen by cross-validation (:class:`ToolPriorSelection`): the
candidate sigmas, their left-out scores and the chosen one.

:func:`fgcal.solvers.hand_eye.hand_eye_cv.select_tool_prior` computes it; a hand-eye-only result holds it in
``metrics["tool_pose_prior_cv"]`` (:meth:`ToolPriorSelection.to_dict`) and reads it typed by
:attr:`fgcal.records.result.CalibrationResult.tool_pose_prior_cv`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from fgcal.errors import InputError
from fgcal.validate import show

#: the rule the saved record states
RULE = ("strongest prior within one paired standard error of the best (grouped k-fold on the calibration images, "
        "per-image scores through the reported tool poses)")
_KEYS = ("rule", "k", "chosen_sigma", "best_sigma", "sigmas", "mean_px", "se_px", "images_px")


@dataclass
class ToolPriorSelection:
    """The cross-validation table and the chosen prior.

    Attributes:
        sigmas: candidate sigmas (m and rad); mean_px: mean over the calibration images of the left-out
            image's reprojection RMS [px]; se_px: standard error of the paired per-image difference to the best
            candidate [px] (0 for the best); images_px: (n_sigmas, n_images) per-image RMS [px].
        chosen: the chosen sigma (m and rad); best: the sigma with the lowest mean; k: number of folds.
    """

    sigmas: np.ndarray
    mean_px: np.ndarray
    se_px: np.ndarray
    images_px: np.ndarray
    chosen: float
    best: float
    k: int

    def to_dict(self) -> dict:
        """As results store it (``metrics["tool_pose_prior_cv"]``): the rule, the folds, the chosen and best sigma
        and the table as lists."""
        return {"rule": RULE, "k": self.k, "chosen_sigma": self.chosen, "best_sigma": self.best,
                "sigmas": self.sigmas.tolist(), "mean_px": self.mean_px.tolist(), "se_px": self.se_px.tolist(),
                "images_px": self.images_px.tolist()}

    @staticmethod
    def from_dict(d: Mapping, where: str = "tool_pose_prior_cv") -> ToolPriorSelection:
        """From :meth:`to_dict` output; another key or a missing one is an :class:`~fgcal.errors.InputError` naming
        ``where``."""
        if not isinstance(d, Mapping) or set(d) != set(_KEYS):
            raise InputError(f"{where}: expected a mapping of {list(_KEYS)}, got {show(d)}")
        try:
            return ToolPriorSelection(np.asarray(d["sigmas"], float), np.asarray(d["mean_px"], float),
                                      np.asarray(d["se_px"], float), np.asarray(d["images_px"], float),
                                      float(d["chosen_sigma"]), float(d["best_sigma"]), int(d["k"]))
        except (TypeError, ValueError) as exc:
            raise InputError(f"{where}: expected numbers, got {show(d)} ({exc})") from None
