"""``momsafe criteria``: turn an energy injury criterion into a momentum limit L_index."""

from __future__ import annotations

import click

from momsafe_cli.cli.options import (
    body_region_option,
    common_options,
    contact_option,
    l_index_option,
    say,
)


@click.command()
@common_options
@click.option("--energy", type=float, default=None, help="Energy limit E_index [J].")
@body_region_option("ISO/TS 15066 body region (e.g. upper_arm_elbow); E = (f_t F_max)^2 / (2k).")
@l_index_option("Momentum limit given directly, LX,LY or one number for both axes [N*s] (the "
                "record a run's criteria.json holds for [criteria] l_index).")
@contact_option("Contact type for --body-region: transient (f_t = 2) or quasi-static "
                "(f_t = 1).")
@click.option("--velocity", type=float, default=0.25, show_default=True,
              help="Contact velocity v_c [m/s].")
@click.option("--json", "as_json", is_flag=True, help="Print the JSON record.")
@click.option("-o", "--out", "out", type=click.Path(dir_okay=False), default=None,
              help="Also write the JSON record to this file.")
def criteria(energy, region, l_index, contact, velocity, as_json, out):
    """Momentum limit L_index = 2 E_index / v_c [N*s] from an energy or a body region (or
    given directly with --l-index).

    \b
    Examples:
      momsafe criteria --body-region upper_arm_elbow --contact transient --velocity 0.25
      momsafe criteria --energy 1.25 --velocity 0.25 --json
      momsafe criteria --body-region chest --contact quasi-static -o out/criteria.json
      momsafe criteria --l-index 12 -o out/criteria.json
    """
    import json

    from momsafe_cli.criteria import criterion_inputs
    from momsafe_cli.stages.criteria import criteria as criteria_stage

    inputs = criterion_inputs(l_index=l_index, energy=energy, body_region=region,
                              contact=contact, velocity=velocity)
    rec = criteria_stage(inputs, out)
    if as_json:
        click.echo(json.dumps(rec, indent=2))
    elif rec["E_index_J"] is None:
        say(f"L_index = {', '.join(f'{v:.6g}' for v in rec['L_index_Ns'])} N*s  "
            f"({rec['source']})")
    else:
        say(f"E_index = {rec['E_index_J']:.6g} J, v_c = {rec['v_c_m_s']:.6g} m/s -> "
            f"L_index = {rec['L_index_Ns']:.6g} N*s  ({rec['source']})")
