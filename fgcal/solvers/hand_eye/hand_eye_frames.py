"""Frame-safe hand-eye: the consistency of reported tool poses with the camera, and the frame check.

Before a hand-eye-only result is returned, the staged closed form is run on the calibration poses as given and on
the usual mistakes — inverted (T_tool_base), the other setup, translations in millimetres, inverted + millimetres
(:func:`frame_check`). When the consistency as given is poor and a hypothesis fits clearly better, the solve
raises a :class:`~fgcal.errors.SolveError` that says which one fits (:func:`check_frames_or_raise`) instead of
returning a silently wrong hand-eye (docs/hand-eye.md).
"""

from __future__ import annotations

import logging

import numpy as np

from fgcal.errors import SolveError
from fgcal.kinematics.lie import inv_se3, log_so3
from fgcal.kinematics.setup import SETUPS, Setup
from fgcal.records.frame_check import POOR_POSITION_MM, POOR_ROTATION_DEG, FrameCheck, frame_scores
from fgcal.solvers.core.handeye import handeye_for_setup

log = logging.getLogger(__name__)

#: hopeless even without a better alternative: refuse to return a result (override: check_frames=False)
HOPELESS_POSITION_MM = 50.0
HOPELESS_ROTATION_DEG = 5.0


def consistency(setup: Setup, T_base_tool: np.ndarray, T_cam_target: np.ndarray, T_base_side: np.ndarray,
                T_tool_side: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per pose: (position [mm], angle [deg]) between the reported tool pose and the one the camera implies."""
    T_cam = setup.T_base_tool(T_cam_target, T_base_side, T_tool_side)
    d = inv_se3(T_base_tool) @ T_cam
    return (1e3 * np.linalg.norm(T_cam[:, :3, 3] - T_base_tool[:, :3, 3], axis=1),
            np.degrees(np.linalg.norm(log_so3(d[:, :3, :3]), axis=1)))


def _other(setup: Setup) -> Setup:
    """The other camera setup."""
    return next(s for s in SETUPS.values() if s is not setup)


def _hypotheses(setup: Setup, T: np.ndarray) -> dict[str, tuple[Setup, np.ndarray]]:
    other = _other(setup)
    mm = T.copy()
    mm[:, :3, 3] *= 1e-3
    return {"as given": (setup, T), "inverted": (setup, inv_se3(T)), "other setup": (other, T),
            "millimetres": (setup, mm), "inverted millimetres": (setup, inv_se3(mm))}


def frame_check(setup: Setup, T_base_tool: np.ndarray, T_cam_target: np.ndarray, method: str = "shah",
                alternatives: dict[str, np.ndarray] | None = None) -> FrameCheck:
    """Hand-eye consistency of the poses as given and of the usual frame mistakes (the record:
    :class:`fgcal.records.frame_check.FrameCheck`).

    Tries: as given; inverted (T_tool_base); the other setup; translations in millimetres; inverted and in
    millimetres; and ``alternatives`` (name -> T_base_tool of the same images, e.g. the columns under a format
    mistake). Inverted poses and the other setup are not always distinguishable from the poses alone
    (eye-in-hand with inverted poses is the same equation as eye-to-hand with the poses as given).
    The consistency of a hypothesis is measured in metres after its conversion.
    """
    out: dict = {}
    hypotheses = {**_hypotheses(setup, T_base_tool), **{w: (setup, T) for w, T in (alternatives or {}).items()}}
    for name, (s, T) in hypotheses.items():
        try:
            # the alternatives by their closed form only (fast; conservative: refining would only lower them)
            U, V, _ = handeye_for_setup(s, T, T_cam_target, method, check_motion=False, refine=name == "as given")
            dp, dr = consistency(s, T, T_cam_target, U, V)
            out[name] = {"position_mean_mm": float(dp.mean()), "rotation_mean_deg": float(dr.mean())}
        except (SolveError, np.linalg.LinAlgError) as exc:
            out[name] = {"position_mean_mm": float("inf"), "rotation_mean_deg": float("inf"), "error": str(exc)}

    scores = frame_scores(out)
    g = out["as given"]
    return FrameCheck(out, min(scores, key=scores.__getitem__),
                      bool(g["position_mean_mm"] > POOR_POSITION_MM or g["rotation_mean_deg"] > POOR_ROTATION_DEG))


def _frame_message(setup: Setup, fc: FrameCheck, fixes: dict[str, str] | None = None) -> str | None:
    """The one-line diagnosis when the frames look wrong (None when the poses fit as given)."""
    g, best = fc.hypotheses["as given"], fc.best
    got = f"{g['position_mean_mm']:.1f} mm / {g['rotation_mean_deg']:.2f} deg"
    if not fc.poor:
        return None
    b = fc.hypotheses[best]
    fits = f"{b['position_mean_mm']:.2f} mm / {b['rotation_mean_deg']:.3f} deg"
    other = _other(setup).name
    scores = fc.scores
    clearly = best != "as given" and scores[best] * 3 < scores["as given"]
    if clearly and best in (fixes or {}):
        return (f"hand-eye consistency {got} with the tool poses as given; with {best} they fit ({fits}): "
                f"{fixes[best]}")
    if clearly and best in ("inverted", "other setup"):
        return (f"hand-eye consistency {got} with the tool poses as given; inverted they fit ({fits}): the tool "
                f"poses look like T_tool_base, not T_base_tool (or the dataset's setup is wrong: with poses "
                f"as given the data fit setup: {other} — the two are the same equation); declare tool_poses: "
                f"{{frame: T_tool_base}} or setup: {other} in dataset.yaml")
    if clearly and "millimetres" in best:
        inv = best.startswith("inverted")
        return (f"hand-eye consistency {got} with the tool poses as given; {'inverted and ' if inv else ''}read as "
                f"millimetres they fit ({fits}): the tool positions look like millimetres, not metres"
                f"{' (and the poses like T_tool_base)' if inv else ''}; declare tool_poses: {{units: mm"
                f"{', frame: T_tool_base' if inv else ''}}} in dataset.yaml")
    if g["position_mean_mm"] > HOPELESS_POSITION_MM or g["rotation_mean_deg"] > HOPELESS_ROTATION_DEG:
        return (f"hand-eye consistency {got}: the tool poses and the camera disagree, and neither inverted "
                f"poses, the other setup nor millimetres fit better (best: {best}, {fits}); check the "
                f"image/pose pairing, the target geometry and the intrinsics (check_frames=False to solve anyway)")
    return None


def check_frames_or_raise(setup: Setup, T_bt: np.ndarray, T_ct: np.ndarray, method: str, enforce: bool,
                          warnings: list[tuple[str, str]], alternatives: dict[str, tuple[np.ndarray, str]] | None = None
                          ) -> FrameCheck:
    """The frame check of the calibration poses ``T_bt`` (T_base_tool) and their PnP ``T_ct`` (T_cam_target):
    raises :class:`~fgcal.errors.SolveError` when ``enforce`` and the frames look wrong, else appends the
    diagnosis to ``warnings`` as (code, text) (:data:`fgcal.records.warnings.CODES`); returns the check (results
    record it: ``set_frame_check``). ``alternatives``: more hypotheses, what -> (T_base_tool of the same images
    under a column mistake, the fix to name)."""
    alternatives = alternatives or {}
    fc = frame_check(setup, T_bt, T_ct, method, {w: T for w, (T, _) in alternatives.items()})
    msg = _frame_message(setup, fc, {w: fix for w, (_, fix) in alternatives.items()})
    if msg is not None:
        if enforce:
            raise SolveError(f"hand-eye ({setup.name}): {msg}")
        warnings.append(("frame_check_not_enforced", f"frame check (not enforced): {msg}"))
        log.warning("hand-eye frame check: %s", msg)
    elif fc.poor:
        g = fc.hypotheses["as given"]
        warnings.append(("hand_eye_consistency_poor", f"hand-eye consistency is poor ({g['position_mean_mm']:.1f} mm / "
                         f"{g['rotation_mean_deg']:.2f} deg) but no frame fix fits better"))
    return fc
