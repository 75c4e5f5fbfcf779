"""How a unit is printed in figures and reports: ``N*s`` -> ``N·s``, ``N/mm^3`` -> ``N/mm³``.

Files keep the plain form (``N*s``, ``1/s^2``: HDF5 ``units`` attributes, CSV headers, JSON);
everything a reader sees uses :func:`unit` (the report's style, docs/report.md).
"""

from __future__ import annotations

_SUPER = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")


def unit(u: str) -> str:
    """A unit as a reader sees it: ``N*s`` -> ``N·s``, ``N/mm^3`` -> ``N/mm³``."""
    out, i = [], 0
    u = u.replace("*", "·")
    while i < len(u):
        if u[i] == "^":
            j = i + 1
            while j < len(u) and (u[j].isdigit() or u[j] == "-"):
                j += 1
            out.append(u[i + 1:j].translate(_SUPER))
            i = j
        else:
            out.append(u[i])
            i += 1
    return "".join(out)
