"""momsafe: safety of physical human-robot interaction from tissue compression data.

Pipeline: ingest raw compression logs -> fit the nonlinear 5-element tissue model ->
turn an energy injury criterion into a momentum one -> simulate the clamping closed loop
-> report.  See ``docs/model.md`` for every equation and its source.
"""

__version__ = "0.1.0"
