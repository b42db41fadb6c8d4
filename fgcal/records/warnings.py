"""The record of what a solve warns of (:class:`Warnings`): one sentence per warning, in the order the solve
raised them (the hand-eye frame check not enforced, a poor hand-eye consistency, a tool-pose prior held for want
of images, ...), each with a short stable code (:data:`CODES`) that scripts and tests test instead of the text.

A result holds it in ``metrics["warnings"]`` (the list of texts result files have always had) and
``metrics["warning_codes"]`` (the code of each, in the same order; written when a warning has a code, a file
written before the codes has none: its warnings read with the code ``""``), written through
:meth:`fgcal.records.result.CalibrationResult.set_warnings` /
:meth:`~fgcal.records.result.CalibrationResult.add_warning` and read typed by
:attr:`fgcal.records.result.CalibrationResult.warnings`.
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass

from fgcal.errors import InputError
from fgcal.validate import show

#: every warning code a solve writes -> what it means (one per place that writes a warning)
CODES: dict[str, str] = {
    "frame_check_not_enforced": "the hand-eye frame check found the tool poses, setup or units wrong-looking (a "
                                "better-fitting reading, or none that fits) and check_frames=False solved anyway",
    "hand_eye_consistency_poor": "the hand-eye consistency is poor but no frame fix fits better",
    "tool_pose_prior_held": "too few calibration images (poses) to choose the hand-eye graph's tool-pose prior by "
                            "cross-validation: the reported tool poses were held (sigma 0)",
}
#: the metrics key of the codes (beside ``warnings``, the texts)
CODES_KEY = "warning_codes"
_CODE = re.compile(r"[a-z0-9_]*")


@dataclass(frozen=True)
class Warnings:
    """The warnings of a solve (iterable over their texts; empty: none).

    Attributes:
        texts: one sentence per warning, in the order raised.
        codes: the code of each text (a key of :data:`CODES`; ``""``: a warning read from a file written before
            the codes). Empty: all ``""``.
    """

    texts: tuple[str, ...] = ()
    codes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if isinstance(self.texts, str) or not all(isinstance(t, str) for t in self.texts):
            raise InputError(f"warnings: expected texts, got {show(self.texts)}")
        object.__setattr__(self, "texts", tuple(self.texts))
        codes = tuple(self.codes) if self.codes else ("",) * len(self.texts)
        if isinstance(self.codes, str) or len(codes) != len(self.texts) or \
                not all(isinstance(c, str) and _CODE.fullmatch(c) for c in codes):
            raise InputError(f"warnings: expected one code (lower case, digits, _) per text, got {show(self.codes)} "
                             f"for {len(self.texts)} texts")
        object.__setattr__(self, "codes", codes)

    def __iter__(self) -> Iterator[str]:
        return iter(self.texts)

    def __len__(self) -> int:
        return len(self.texts)

    @staticmethod
    def of(pairs: Sequence[tuple[str, str]]) -> Warnings:
        """From (code, text) pairs, in order; a code not in :data:`CODES` is an InputError."""
        out = Warnings()
        for code, text in pairs:
            out = out.added(code, text)
        return out

    def added(self, code: str, text: str) -> Warnings:
        """These warnings and ``text`` (with its ``code``, a key of :data:`CODES`) after them."""
        if code not in CODES:
            raise InputError(f"warning code {code!r} is not one of {sorted(CODES)}")
        return Warnings((*self.texts, str(text)), (*self.codes, code))

    def pairs(self) -> list[tuple[str, str]]:
        """(code, text) of each warning, in order."""
        return list(zip(self.codes, self.texts, strict=True))

    def to_dict(self) -> list[str]:
        """The texts as results store them (``metrics["warnings"]``); the codes: :meth:`to_metrics`."""
        return list(self.texts)

    def to_metrics(self) -> dict[str, list[str]]:
        """The ``metrics`` keys: ``warnings`` (the texts) and, when a warning has a code, ``warning_codes``."""
        return {"warnings": self.to_dict(), **({CODES_KEY: list(self.codes)} if any(self.codes) else {})}

    @staticmethod
    def from_dict(d: Sequence, where: str = "warnings", codes: Sequence | None = None,
                  codes_where: str = CODES_KEY) -> Warnings:
        """From :meth:`to_dict` output (and the codes, None: a file without them); not a list of texts is an
        :class:`~fgcal.errors.InputError` naming ``where``, codes that are not one text each one naming
        ``codes_where``. A code this version does not know (a newer file) is read as it is."""
        if not isinstance(d, list) or not all(isinstance(t, str) for t in d):
            raise InputError(f"{where}: expected a list of texts, got {show(d)}")
        if codes is not None and (not isinstance(codes, list) or len(codes) != len(d)
                                  or not all(isinstance(c, str) and _CODE.fullmatch(c) for c in codes)):
            raise InputError(f"{codes_where}: expected one code (lower case, digits, _) per warning ({len(d)}), got "
                             f"{show(codes)}")
        return Warnings(tuple(d), tuple(codes or ()))

    @staticmethod
    def from_metrics(metrics: Mapping, where: str = "metrics") -> Warnings:
        """From a result's ``metrics`` (``warnings`` and ``warning_codes``; empty without them)."""
        return Warnings.from_dict(metrics.get("warnings", []), f"{where}.warnings", metrics.get(CODES_KEY),
                                  f"{where}.{CODES_KEY}")
