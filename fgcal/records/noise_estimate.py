"""The record of a noise estimation (:class:`NoiseEstimate`): the sigma of every noise group before and after the
iterated variance-component estimation of :mod:`fgcal.solvers.core.noise`, and whether the solve used it.

A result holds it in ``metrics["noise_estimation"]`` (:meth:`NoiseEstimate.to_dict`), written through
:meth:`fgcal.records.result.CalibrationResult.set_noise_estimation` and read typed by
:attr:`fgcal.records.result.CalibrationResult.noise_estimation`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from fgcal.errors import InputError
from fgcal.validate import show

#: the unit of each noise group's sigma (SI)
UNITS = {"corners": "px", "corners_edge": "px", "corners_subpix": "px", "encoder": "rad", "tool_position": "m",
         "tool_rotation": "rad", "tracker_position": "m", "tracker_rotation": "rad"}
METHOD = "iterated VCE"


@dataclass
class NoiseEstimate:
    """Estimated sigmas of the noise groups (SI units, see :data:`UNITS`) and the rounds that led to them.

    Attributes:
        declared: sigma of each group before the estimation; estimated: after (= declared if not identifiable).
        n, redundancy: rows and redundancy of each group at the final solution.
        identifiable: whether the data determine the group's sigma; rounds: per round the sigmas used and scales.
        converged: every scale within the tolerance of 1 before the round cap.
        used: whether the solve used the estimated sigmas (a cross-validated choice; None: not said).
    """

    declared: dict[str, float]
    estimated: dict[str, float] = field(default_factory=dict)
    n: dict[str, int] = field(default_factory=dict)
    redundancy: dict[str, float] = field(default_factory=dict)
    identifiable: dict[str, bool] = field(default_factory=dict)
    rounds: list[dict] = field(default_factory=list)
    converged: bool = False
    used: bool | None = None

    def to_dict(self) -> dict:
        groups = {g: {"unit": UNITS.get(g, ""), "declared": self.declared[g], "estimated": self.estimated[g],
                      "n": self.n.get(g, 0), "redundancy": self.redundancy.get(g, 0.0),
                      "identifiable": self.identifiable.get(g, False)} for g in self.declared}
        out = {"groups": groups, "rounds": self.rounds, "converged": self.converged, "method": METHOD}
        return out if self.used is None else {**out, "used": self.used}

    @staticmethod
    def from_dict(d: Mapping, where: str = "noise_estimation") -> NoiseEstimate:
        """From :meth:`to_dict` output; one without ``groups`` (or a group without ``declared`` / ``estimated``) is
        an :class:`~fgcal.errors.InputError` naming ``where``."""
        groups = d.get("groups") if isinstance(d, Mapping) else None
        if not isinstance(groups, Mapping) or any(not isinstance(g, Mapping) or "declared" not in g
                                                  or "estimated" not in g for g in groups.values()):
            raise InputError(f"{where}: expected groups with declared and estimated sigmas, got {show(d)}")
        used = d.get("used")
        return NoiseEstimate({k: g["declared"] for k, g in groups.items()},
                             {k: g["estimated"] for k, g in groups.items()},
                             {k: g.get("n", 0) for k, g in groups.items()},
                             {k: g.get("redundancy", 0.0) for k, g in groups.items()},
                             {k: g.get("identifiable", False) for k, g in groups.items()},
                             list(d.get("rounds") or []), bool(d.get("converged", False)),
                             None if used is None else bool(used))
