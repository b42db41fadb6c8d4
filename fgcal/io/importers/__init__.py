"""Importers: convert third-party measurement files into fgcal dataset folders (docs/conventions.md)."""

from __future__ import annotations

from fgcal.io.importers.ical_positioner import PositionerSet, import_ical_positioner, load_ical_positioner
from fgcal.io.importers.ipa_ur10 import IpaSeries, import_ipa_series, load_ipa_series

__all__ = ["IpaSeries", "PositionerSet", "import_ical_positioner", "import_ipa_series", "load_ical_positioner",
           "load_ipa_series"]
