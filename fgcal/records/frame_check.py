"""The record of the hand-eye frame check (:class:`FrameCheck`): how well the reported tool poses fit the camera as
given and under the usual frame mistakes (inverted, the other setup, millimetres, column mistakes).

:func:`fgcal.solvers.hand_eye.hand_eye_frames.frame_check` computes it; a hand-eye-only result holds it in
``metrics["frame_check"]`` (:meth:`FrameCheck.to_dict`), written through
:meth:`fgcal.records.result.CalibrationResult.set_frame_check` and read typed by
:attr:`fgcal.records.result.CalibrationResult.frame_check`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from fgcal.errors import InputError
from fgcal.validate import show

#: a hand-eye consistency this poor (mean over the poses) means the frames are wrong, not the data noisy
POOR_POSITION_MM = 5.0
POOR_ROTATION_DEG = 0.5
AS_GIVEN = "as given"


def frame_scores(hypotheses: Mapping[str, Mapping]) -> dict[str, float]:
    """Per hypothesis ``position / POOR_POSITION_MM + rotation / POOR_ROTATION_DEG`` [-] (what "best" and "clearly
    better" compare)."""
    return {h: v["position_mean_mm"] / POOR_POSITION_MM + v["rotation_mean_deg"] / POOR_ROTATION_DEG
            for h, v in hypotheses.items()}


@dataclass(frozen=True)
class FrameCheck:
    """Hand-eye consistency of the tool poses as given and of the usual frame mistakes.

    Attributes:
        hypotheses: per hypothesis (``as given`` first) ``{"position_mean_mm", "rotation_mean_deg"}`` (and
            ``"error"`` when its hand-eye could not be solved: then both are inf).
        best: the best-fitting hypothesis (lowest :attr:`scores`); poor: the poses as given fit worse than
            :data:`POOR_POSITION_MM` or :data:`POOR_ROTATION_DEG`.
    """

    hypotheses: dict[str, dict]
    best: str
    poor: bool

    @property
    def scores(self) -> dict[str, float]:
        """:func:`frame_scores` of the hypotheses."""
        return frame_scores(self.hypotheses)

    def to_dict(self) -> dict:
        """As results store it (``metrics["frame_check"]``): the hypotheses by name, ``best`` and ``poor``."""
        return {**self.hypotheses, "best": self.best, "poor": self.poor}

    @staticmethod
    def from_dict(d: Mapping, where: str = "frame_check") -> FrameCheck:
        """From :meth:`to_dict` output; one without ``best`` / ``poor`` / the ``as given`` hypothesis, or a
        hypothesis without its two means, is an :class:`~fgcal.errors.InputError` naming ``where``."""
        hyp = {k: v for k, v in d.items() if k not in ("best", "poor")} if isinstance(d, Mapping) else {}
        if (AS_GIVEN not in hyp or "best" not in d or "poor" not in d or any(
                not isinstance(v, Mapping) or "position_mean_mm" not in v or "rotation_mean_deg" not in v
                for v in hyp.values())):
            raise InputError(f"{where}: expected the hypotheses ('{AS_GIVEN}', ...) with their position and rotation "
                             f"means, best and poor, got {show(d)}")
        return FrameCheck({k: dict(v) for k, v in hyp.items()}, str(d["best"]), bool(d["poor"]))
