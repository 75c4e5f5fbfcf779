"""How a unit is printed in figures and reports: ``N*s`` -> ``N·s``, ``N/mm^3`` -> ``N/mm³``.

Files keep the plain form (``N*s``, ``1/s^2``: HDF5 ``units`` attributes, CSV headers, JSON);
everything a reader sees uses :func:`unit` (the report's style, docs/report.md).
"""

from __future__ import annotations

import re

_SUPER = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")
_POWER = re.compile(r"\^([-\d]*)")


def unit(u: str) -> str:
    """A unit as a reader sees it: ``N*s`` -> ``N·s``, ``N/mm^3`` -> ``N/mm³``."""
    return _POWER.sub(lambda m: m.group(1).translate(_SUPER), u.replace("*", "·"))
