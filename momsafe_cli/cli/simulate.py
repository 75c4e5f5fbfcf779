"""``momsafe simulate``: the closed-loop clamping simulation (MODEL.md §4–6)."""

from __future__ import annotations

import click

from momsafe_cli.cli.options import common_options, contact_option


def _parse_l_index(text):
    from momsafe_cli.errors import ConfigError

    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise ConfigError(f"--l-index must be LX,LY or one number [N*s], got {text!r}") from None
    if len(vals) not in (1, 2):
        raise ConfigError(f"--l-index must be LX,LY or one number [N*s], got {text!r}")
    return vals


def _text(summary, diag):
    s = summary
    def f(v, fmt="{:.4g}"):
        return "n/a" if v is None else fmt.format(v)
    lines = [
        f"scenario {s['scenario']}  strategy {s['strategy']}  compensator "
        f"{'on' if s['compensator'] else 'off'}  L_index {s['L_index_Ns']} N*s",
        f"  free motion: tracking error RMS {f(s['free_motion_rms_error_mm'])} mm, max "
        f"{f(s['free_motion_max_error_mm'])} mm; phantom |L_hat| peak "
        f"{f(s['free_motion_peak_estimated_momentum_Ns'])} N*s "
        f"({f(diag['free_motion_false_alarm_fraction'], '{:.0%}')} of L_index)",
        f"  contact: peak |L_c| {f(s['peak_contact_momentum_Ns'])} N*s (estimated "
        f"{f(s['peak_estimated_momentum_Ns'])} N*s)" + _engaged(s),
        f"  force: peak {f(s['peak_force_N'])} N, final {f(s['final_force_N'])} N; final "
        f"position ({f(s['final_position_mm'][0], '{:.2f}')}, "
        f"{f(s['final_position_mm'][1], '{:.2f}')}) mm; steady "
        f"contact error "
        + ("n/a (no contact force at the end)" if s['steady_contact_error_mm'] is None
           else f"{s['steady_contact_error_mm']:.4g} mm"),
        f"  observer: RMS |L_hat - L_ext| {f(s['observer_rms_error_Ns'])} N*s",
    ]
    if diag.get("safe_stop_s") is not None:
        lines.append(f"  safe stop at {diag['safe_stop_s']:.4f} s")
    sh = diag.get("step_halving")
    if sh is not None:
        lines.append(f"  step halving (dt/2): peak |L_c| changes by "
                     f"{f(sh['relative_change'], '{:.3%}')} (bound {sh['tolerance']:.0%})")
    return "\n".join(lines)


def _engaged(summary) -> str:
    """When the adjustment loop (eq. 18) engaged; nothing for strategies without it."""
    if summary["strategy"] != "adjust":
        return ""
    t = summary["adjust_engaged_s"]
    return ", adjustment never engaged" if t is None else f", adjustment engaged at {t:.4g} s"


@click.command()
@common_options
@click.option("--scenario", default="paper-clamp", show_default=True, help="Scenario name.")
@click.option("--tissue", "tissue_spec", default="table1", show_default=True,
              help="Tissue: 'table1' (paper Table I) or a fit.json from `momsafe fit`.")
@click.option("--strategy", type=click.Choice(["adjust", "none", "safe-stop"]),
              default="adjust", show_default=True, help="Safety strategy.")
@click.option("--no-compensator", is_flag=True,
              help="Switch off the external-momentum compensator (p_ref = M̄ v_ref).")
@click.option("--l-index", "l_index", default=None,
              help="Momentum limit LX,LY [N*s] (one number: both axes) [default: 10,10].")
@click.option("--energy", type=float, default=None,
              help="Derive L_index = 2E/v_c from an energy limit [J] instead.")
@click.option("--body-region", "region", default=None,
              help="Derive L_index from an ISO/TS 15066 body region instead.")
@contact_option("Contact type for --body-region.")
@click.option("--velocity", type=float, default=0.25, show_default=True,
              help="Contact velocity v_c [m/s]: the approach (M-III) speed and the v_c of "
                   "L_index = 2E/v_c.")
@click.option("--duration", type=float, default=20.0, show_default=True,
              help="Simulated time [s].")
@click.option("--dt", type=float, default=1e-4, show_default=True,
              help="Control and integration step [s].")
@click.option("--record-dt", type=float, default=1e-3, show_default=True,
              help="Spacing of the recorded signals [s].")
@click.option("-o", "--out", "out", type=click.Path(dir_okay=False), default=None,
              help="Write the run (signals, configuration, summary) to this HDF5 file.")
@click.option("--plot", "plot", type=click.Path(dir_okay=False), default=None,
              help="Also draw the run (tracking, momentum against L_index, force) to a "
                   ".png, .pdf or .svg file.")
@click.option("--check-step", is_flag=True,
              help="Also run at dt/2 and report the change of the peak contact momentum "
                   "(numerical convergence, MODEL.md §6; bound 1 %).")
@click.option("--json", "as_json", is_flag=True, help="Print the JSON summary.")
def simulate(scenario, tissue_spec, strategy, no_compensator, l_index, energy, region,
             contact, velocity, duration, dt, record_dt, out, plot, check_step, as_json):
    """Simulate the 2-DOF arm clamping a human upper arm under the momentum controller.

    The defaults reproduce the paper: paper-clamp, Table I tissue, adjust, compensator on,
    L_index = [10, 10] N*s, dt = 0.1 ms, 20 s.

    \b
    Examples:
      momsafe simulate --json
      momsafe simulate --strategy none --no-compensator -o out/none-nocomp.h5
      momsafe simulate --tissue out/fits/S01/fit.json --strategy safe-stop --json
      momsafe simulate --body-region upper_arm_elbow --contact transient --velocity 0.2
      momsafe simulate --check-step --json
      momsafe simulate --strategy none --plot out/none.png
    """
    import json

    if plot:
        from momsafe_cli.report.figures import figure_format

        figure_format(plot)  # refuse a bad plot path before running
    from momsafe_cli.criteria import criterion_inputs, criterion_record
    from momsafe_cli.stages.simulate import sim_config
    from momsafe_cli.stages.simulate import simulate as simulate_stage

    if l_index is None and energy is None and region is None:
        l_index = "10"  # the paper's L_index = [10, 10] N*s
    inputs = criterion_inputs(l_index=_parse_l_index(l_index) if l_index is not None else None,
                              energy=energy, body_region=region, contact=contact,
                              velocity=velocity)
    cfg = sim_config(criterion=criterion_record(inputs), tissue=tissue_spec, scenario=scenario,
                     strategy=strategy, compensator=not no_compensator, velocity=velocity,
                     duration=duration, dt=dt, record_dt=record_dt)
    res = simulate_stage(cfg, check_step=check_step)
    if plot:  # before the run file: a plot that cannot be written leaves no run file behind
        from momsafe_cli.report.figures import run_figure, save_figure, style

        with style():
            save_figure(run_figure(res), plot)
    if out:
        res.save_h5(out)
    if as_json:
        record = dict(res.summary)
        if check_step:
            record["step_halving"] = res.diagnostics.get("step_halving")
        click.echo(json.dumps(record, indent=2))
    else:
        click.echo(_text(res.summary, res.diagnostics))
        if out:
            click.echo(f"  run written to {out}")
        if plot:
            click.echo(f"  plot written to {plot}")
