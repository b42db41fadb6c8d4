"""The record of a bootstrap over the calibration configurations (:class:`BootstrapSummary`): how much the
calibration and its predicted tool positions vary from run to run, next to what the covariance says.

:func:`fgcal.solvers.core.bootstrap.bootstrap` computes it (``BootstrapResult.summary()``); a result holds it in
``metrics["bootstrap"]`` and in its verdict (:meth:`BootstrapSummary.to_dict`), written through
:meth:`fgcal.records.result.CalibrationResult.set_bootstrap` and read typed by
:attr:`fgcal.records.result.CalibrationResult.bootstrap` and ``Verdict.bootstrap``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from fgcal.errors import InputError
from fgcal.validate import show


@dataclass(frozen=True)
class BootstrapSummary:
    """Run-to-run spread of a calibration over bootstrap resamplings of its configurations.

    Attributes:
        n_runs, n_failed: resamplings solved / failed (failures are not in the spreads).
        position_spread_mean_mm, position_spread_max_mm: over the validation configurations, the spread
            (sqrt of the trace of the 3x3 covariance over the runs) of the predicted tool position [mm] (NaN: none).
        covariance_position_sigma_mean_mm: the covariance's predicted 1σ there, mean [mm] (None without covariance).
        parameter_std_over_sigma_median: median over the twist parameters of their std over the runs / their
            covariance 1σ (None without covariance).
        parameter_std: the twist parameters' std over the runs by name [-] for ω, [m] for v.
    """

    n_runs: int
    n_failed: int
    position_spread_mean_mm: float = math.nan
    position_spread_max_mm: float = math.nan
    covariance_position_sigma_mean_mm: float | None = None
    parameter_std_over_sigma_median: float | None = None
    parameter_std: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"n_runs": int(self.n_runs), "n_failed": int(self.n_failed),
                "position_spread_mean_mm": self.position_spread_mean_mm,
                "position_spread_max_mm": self.position_spread_max_mm,
                "covariance_position_sigma_mean_mm": self.covariance_position_sigma_mean_mm,
                "parameter_std_over_sigma_median": self.parameter_std_over_sigma_median,
                "parameter_std": dict(self.parameter_std)}

    @staticmethod
    def from_dict(d: Mapping, where: str = "bootstrap") -> BootstrapSummary:
        """From :meth:`to_dict` output; one without ``n_runs`` / ``n_failed`` (or not a mapping) is an
        :class:`~fgcal.errors.InputError` naming ``where``."""
        if not isinstance(d, Mapping) or "n_runs" not in d or "n_failed" not in d:
            raise InputError(f"{where}: expected a mapping with n_runs and n_failed, got {show(d)}")

        def opt(key: str) -> float | None:
            return None if d.get(key) is None else float(d[key])

        return BootstrapSummary(int(d["n_runs"]), int(d["n_failed"]),
                                float(d.get("position_spread_mean_mm", math.nan)),
                                float(d.get("position_spread_max_mm", math.nan)),
                                opt("covariance_position_sigma_mean_mm"), opt("parameter_std_over_sigma_median"),
                                {str(k): float(v) for k, v in (d.get("parameter_std") or {}).items()})

    def text(self, covariance: bool = True) -> str:
        """One line for the verdict: the predicted tool position's run-to-run spread (with ``covariance``, and the
        covariance's 1σ where there is one)."""
        cov = self.covariance_position_sigma_mean_mm if covariance else None
        return (f"run-to-run (bootstrap over {self.n_runs} resamplings of the configurations): predicted tool "
                f"position varies by {self.position_spread_mean_mm:.3f} mm (1σ, mean over the validation "
                "configurations)" + (f" vs {cov:.3f} mm from the covariance" if cov is not None else ""))
