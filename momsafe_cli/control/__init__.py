"""Control blocks of the momentum-based safety controller (docs/model.md §4; paper §II).

Each block is a small numba-compiled function with the paper's equation numbers:
:mod:`.controller` (momentum reference, pseudo-derivative, compensator C_ff),
:mod:`.observer` (external-momentum observer), :mod:`.adjustment` (adjustment loop).
:class:`Gains` holds their parameters.  Not in the paper (docs/model.md §9):
:mod:`.residual` (generalized-momentum residual observer and contact monitor,
:class:`~.residual.ResidualParams`) and :mod:`.bounded` (the ``bounded`` strategy,
:class:`~.bounded.BoundedParams`).  Over n joints and an m-axis task (docs/model.md §11):
:mod:`.task` (operational-space inertia with eq. 27 or its eigenvalue floor, the null-space
posture, the end-effector maps, the reflected mass) and :mod:`.vector` (every block above
over arrays, same names and argument order).
"""

from momsafe_cli.control.controller import PAPER_GAINS, Gains  # noqa: F401
