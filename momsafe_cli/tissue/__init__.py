"""Human soft-tissue model: the nonlinear 5-element viscoelastic model (docs/model.md §1)."""

from momsafe_cli.tissue.model import (  # noqa: F401
    PARAM_NAMES,
    PARAM_UNITS,
    TABLE_I,
    TissueParams,
    closed_form_force,
    ramp_hold_compression,
    rate_form_force,
)
