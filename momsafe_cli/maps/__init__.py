"""Robustness maps: where each strategy keeps the human safe, over a grid of 1 to 3 axes
(environment stiffness, approach speed, the limit, the body region, observer gains,
non-idealities), every cell a full closed-loop run (docs/maps.md).

:mod:`.axes` (what can vary and how a value enters a run), :mod:`.grid` (the map's
specification, its cells and their runs), :mod:`.output` (``map.h5`` and ``map.csv``),
:mod:`.figures` (the heat-map pages of ``map.pdf``).  The stage is
:mod:`momsafe_cli.stages.map`.
"""
