"""The record of what a solve warns of (:class:`Warnings`): one sentence per warning, in the order the solve
raised them (the hand-eye frame check not enforced, a poor hand-eye consistency, a tool-pose prior held for want
of images, ...).

A result holds it in ``metrics["warnings"]`` (:meth:`Warnings.to_dict`: the list of texts result files have),
written through :meth:`fgcal.records.result.CalibrationResult.set_warnings` /
:meth:`~fgcal.records.result.CalibrationResult.add_warning` and read typed by
:attr:`fgcal.records.result.CalibrationResult.warnings`.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

from fgcal.errors import InputError
from fgcal.validate import show


@dataclass(frozen=True)
class Warnings:
    """The warnings of a solve (iterable over their texts; empty: none).

    Attributes:
        texts: one sentence per warning, in the order raised.
    """

    texts: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if isinstance(self.texts, str) or not all(isinstance(t, str) for t in self.texts):
            raise InputError(f"warnings: expected texts, got {show(self.texts)}")
        object.__setattr__(self, "texts", tuple(self.texts))

    def __iter__(self) -> Iterator[str]:
        return iter(self.texts)

    def __len__(self) -> int:
        return len(self.texts)

    def added(self, text: str) -> Warnings:
        """These warnings and ``text`` after them."""
        return Warnings((*self.texts, str(text)))

    def to_dict(self) -> list[str]:
        """As results store it (``metrics["warnings"]``): the list of texts."""
        return list(self.texts)

    @staticmethod
    def from_dict(d: Sequence, where: str = "warnings") -> Warnings:
        """From :meth:`to_dict` output; not a list of texts is an :class:`~fgcal.errors.InputError` naming
        ``where``."""
        if not isinstance(d, list) or not all(isinstance(t, str) for t in d):
            raise InputError(f"{where}: expected a list of texts, got {show(d)}")
        return Warnings(tuple(d))
