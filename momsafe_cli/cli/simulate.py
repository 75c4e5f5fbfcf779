"""``momsafe simulate``: the closed-loop clamping simulation (docs/model.md §4–6)."""

from __future__ import annotations

import click

from momsafe_cli.cli.options import (
    STRATEGY_CASES,
    body_region_option,
    common_options,
    complete_robots,
    contact_option,
    l_index_option,
    say,
    scenario_option,
)


def _parse_pair(text, option, units):
    from momsafe_cli.errors import ConfigError, quote

    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != 2:
        raise ConfigError(f"{option} must be two numbers A,B [{units}], got {quote(text)}")
    return vals


def _outcome_line(s) -> str:
    def f(v, fmt="{:.4g}"):
        return "n/a" if v is None else fmt.format(v)
    line = f"  outcome: {s['outcome']}"
    if s["outcome"] == "diverged":
        line += f" at {s['end_s']:.4f} s ({s['outcome_reason']})"
    elif s["outcome_reason"]:
        line += f" ({s['outcome_reason']})"
    line += (f"; momentum criterion {'met' if s['criterion_met'] else 'NOT met'}"
             f" (peak delivered {f(s['peak_contact_momentum_Ns'])} N*s), force criterion "
             f"{'met' if s['force_criterion_met'] else 'NOT met'} (limit "
             f"{s['force_limit_N']:.4g} N, {s['body_region']})")
    return line


def _text(summary, diag):
    from momsafe_cli.sim.closed_loop import contact_end_text

    s = summary
    def f(v, fmt="{:.4g}"):
        return "n/a" if v is None else fmt.format(v)
    lines = [
        f"scenario {s['scenario']} ({s['environment']}"
        + (f" x{s['tissue_scale']:g}" if s['tissue_scale'] != 1 else "")
        + f")  strategy {s['strategy']}  compensator "
        f"{'on' if s['compensator'] else 'off'}  L_index {s['L_index_Ns']} N*s",
        _outcome_line(s),
        f"  free motion: tracking error RMS {f(s['free_motion_rms_error_mm'])} mm, max "
        f"{f(s['free_motion_max_error_mm'])} mm; phantom |L_hat| peak "
        f"{f(s['free_motion_peak_estimated_momentum_Ns'])} N*s "
        f"({f(diag['free_motion_false_alarm_fraction'], '{:.0%}')} of L_index)",
        f"  contact: peak |L_c| {f(s['peak_contact_momentum_Ns'])} N*s (estimated "
        f"{f(s['peak_estimated_momentum_Ns'])} N*s)" + _engaged(s),
        f"  force: peak {f(s['peak_force_N'])} N, final (last second) "
        f"{f(s['final_force_N'])} N, range {f(s['final_force_range_N'][0])}–"
        f"{f(s['final_force_range_N'][1])} N; contact {contact_end_text(s)}; final "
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
        changes = ", ".join(
            f"{_HALVING_LABELS[k]} {f(v['relative_change'], '{:.2%}')}"
            + ("" if v["converged"] else " (NOT converged)") for k, v in sh["figures"].items())
        lines.append(f"  step halving (dt = {sh['dt_s']:g} s vs dt/2): {changes}; "
                     f"{'converged' if sh['converged'] else 'NOT converged'} "
                     f"(< {sh['tolerance']:.0%}"
                     + ("" if sh["same_outcome"] else
                        f"; at dt/2 the outcome is {sh['half_dt_outcome']}") + ")")
    return "\n".join(lines)


_HALVING_LABELS = {"peak_contact_momentum_Ns": "peak |L_c|", "peak_force_N": "peak force",
                   "final_force_N": "final force"}


def _engaged(summary) -> str:
    """When the adjustment loop (eq. 18) engaged; nothing for strategies without it."""
    if summary["strategy"] != "adjust":
        return ""
    t = summary["adjust_engaged_s"]
    return ", adjustment never engaged" if t is None else f", adjustment engaged at {t:.4g} s"


def _list_scenarios(as_json: bool) -> None:
    import json

    from momsafe_cli.sim.scenario import scenario_descriptions

    desc = scenario_descriptions()
    if as_json:
        click.echo(json.dumps([{"name": n, "description": d} for n, d in desc.items()],
                              indent=2, ensure_ascii=False))
    else:
        width = max(map(len, desc))
        for name, d in desc.items():
            click.echo(f"{name:<{width}}  {d}")


@click.command()
@common_options
@scenario_option("Scenario name (see --list-scenarios).")
@click.option("--list-scenarios", is_flag=True,
              help="List the scenarios with a one-line description and exit.")
@click.option("--tissue", "tissue_spec", default="table1", show_default=True,
              help="Tissue: 'table1' (paper Table I) or a fit.json from `momsafe fit`.")
@click.option("--strategy", type=click.Choice(STRATEGY_CASES), default="adjust",
              show_default=True,
              help="Safety strategy, named as in map and the pipeline file's cases "
                   "(no-compensator: none with the compensator off; bounded: bounds the "
                   "delivered momentum, docs/model.md §9).")
@click.option("--observer", type=click.Choice(["paper", "residual"]), default=None,
              help="Contact observer: the paper's (eqs. 13-15) or the generalized-momentum "
                   "residual (docs/model.md §9.1) [default: paper; residual for bounded].")
@click.option("--no-compensator", is_flag=True,
              help="Switch off the external-momentum compensator (p_ref = M̄ v_ref); "
                   "--strategy no-compensator is --strategy none with it.")
@l_index_option("Momentum limit LX,LY [N*s] (one number: both axes) [default: 10,10].")
@click.option("--energy", type=float, default=None,
              help="Derive L_index = 2E/v_c from an energy limit [J] instead.")
@body_region_option("ISO/TS 15066 body region: the environment's spring constant, mass and "
                    "force limit, and (without --l-index/--energy) L_index = 2E/v_c "
                    "[default environment: upper_arm_elbow].")
@click.option("--tissue-scale", type=float, default=1.0, show_default=True,
              help="Multiply the environment's stiffness (tissue γ1..γ3, spring or rigid k).")
@contact_option("Contact type for --body-region.")
@click.option("--velocity", type=float, default=0.25, show_default=True,
              help="Contact velocity v_c [m/s]: the approach (M-III) speed and the v_c of "
                   "L_index = 2E/v_c.")
@click.option("--duration", type=float, default=20.0, show_default=True,
              help="Simulated time [s].")
@click.option("--dt", type=float, default=None,
              help="Control and integration step [s] [default: 0.1 ms, halved until it "
                   "resolves a stiff contact (docs/model.md §5.2); a given step is kept, "
                   "with a warning if it cannot].")
@click.option("--record-dt", type=float, default=1e-3, show_default=True,
              help="Spacing of the recorded signals [s].")
@click.option("-o", "--out", "out", type=click.Path(dir_okay=False), default=None,
              help="Write the run (signals, configuration, summary) to this HDF5 file.")
@click.option("--plot", "plot", type=click.Path(dir_okay=False), default=None,
              help="Also draw the run (tracking, momentum against L_index, force) to a "
                   ".png, .pdf or .svg file.")
@click.option("--check-step", is_flag=True,
              help="Also run at dt/2 and report the change of the peak momentum, the peak "
                   "force and the final force (converged: < 2 %, docs/model.md §6).")
@click.option("--encoder-resolution", type=float, default=0.0, metavar="RAD",
              help="Quantise the joint angles the controller reads [rad].")
@click.option("--encoder-noise", type=float, default=0.0, metavar="RAD",
              help="White noise on the joint angles the controller reads (σ) [rad].")
@click.option("--torque-noise", type=float, default=0.0, metavar="NM",
              help="White noise on the applied joint torques (σ) [N*m].")
@click.option("--friction", default=None, metavar="COULOMB,VISCOUS",
              help="Joint friction of the plant [N*m, N*m*s/rad].")
@click.option("--model-error", type=float, default=0.0, metavar="F",
              help="The controller's link masses are (1 + F) x the plant's [-].")
@click.option("--delay", type=click.IntRange(min=0), default=0, metavar="N",
              help="Apply the torque N control steps late.")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Seed of the noise.")
@click.option("--robot", default=None, metavar="NAME|PATH.urdf",
              shell_complete=complete_robots,
              help="Run the loop over this robot's URDF chain (see `momsafe robots`; "
                   "docs/model.md §12) [default: the closed-form 2R of the paper].")
@click.option("--force", is_flag=True,
              help="Replace -o FILE even if momsafe did not write it (refused otherwise).")
@click.option("--strict", is_flag=True, help="Exit 1 if the run diverges.")
@click.option("--json", "as_json", is_flag=True, help="Print the JSON summary.")
def simulate(scenario, list_scenarios, tissue_spec, strategy, observer, no_compensator, l_index,
             energy, region, tissue_scale, contact, velocity, duration, dt, record_dt, out, plot,
             check_step, encoder_resolution, encoder_noise, torque_noise, friction,
             model_error, delay, seed, robot, force, strict, as_json):
    """Simulate the 2-DOF arm clamping a human upper arm under the momentum controller.

    The defaults reproduce the paper: paper-clamp, Table I tissue, adjust, compensator on,
    L_index = [10, 10] N*s, dt = 0.1 ms, 20 s.

    \b
    Examples:
      momsafe simulate --json
      momsafe simulate --strategy no-compensator -o out/none-nocomp.h5
      momsafe simulate --tissue out/fits/S01/fit.json --strategy safe-stop --json
      momsafe simulate --body-region upper_arm_elbow --contact transient --velocity 0.2
      momsafe simulate --check-step --json
      momsafe simulate --strategy none --plot out/none.png
      momsafe simulate --list-scenarios
      momsafe simulate --scenario rigid-clamp --strategy none --no-compensator --check-step
      momsafe simulate --tissue-scale 3 --strict      # exit 1: the paper's law diverges
      momsafe simulate --scenario link-clamp --encoder-noise 1e-5 --delay 1 --seed 7
      momsafe simulate --scenario rigid-clamp --strategy bounded --json
      momsafe simulate --robot paper-2r --json    # the same run through the URDF chain

    A run that diverges is reported (outcome "diverged", its time and reason) and exits 0;
    --strict makes it exit 1.
    """
    import json

    if list_scenarios:
        _list_scenarios(as_json)
        return

    if plot:
        from momsafe_cli.report.figures import figure_format

        figure_format(plot)  # refuse a bad plot path before running
    if out or plot:
        from momsafe_cli.owned import refuse_foreign

        # before running: a file momsafe did not write
        refuse_foreign([p for p in (out, plot) if p], force)
    from momsafe_cli.criteria import criterion_inputs, criterion_record
    from momsafe_cli.errors import ConfigError
    from momsafe_cli.sim.config import NonIdeal
    from momsafe_cli.sim.inputs import sim_config
    from momsafe_cli.stages.simulate import simulate as simulate_stage

    if l_index is not None and energy is not None:
        raise ConfigError("give exactly one of --l-index or --energy (or neither)")
    if l_index is None and energy is None and region is None:
        l_index = (10.0,)  # the paper's L_index = [10, 10] N*s
    # A given L_index or energy is the criterion; the region then only sets the environment.
    inputs = criterion_inputs(l_index=l_index,
                              energy=energy,
                              body_region=region if l_index is None and energy is None else None,
                              contact=contact, velocity=velocity)
    nonideal = NonIdeal(encoder_resolution=encoder_resolution, encoder_noise=encoder_noise,
                        torque_noise=torque_noise,
                        friction=_parse_pair(friction, "--friction", "N*m, N*m*s/rad")
                        if friction else (0.0, 0.0),
                        model_error=model_error, delay=delay, seed=seed)
    from momsafe_cli.sim.config import CASES

    strategy, compensator = CASES[strategy]
    cfg = sim_config(criterion=criterion_record(inputs), tissue=tissue_spec, scenario=scenario,
                     strategy=strategy, compensator=compensator and not no_compensator,
                     velocity=velocity,
                     duration=duration, dt=dt, record_dt=record_dt, tissue_scale=tissue_scale,
                     body_region=region, nonideal=nonideal)
    if observer is not None:
        cfg = cfg.replace(observer=observer)
    if robot is not None:
        cfg = cfg.replace(robot=robot)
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
        say(_text(res.summary, res.diagnostics))
        if out:
            say(f"  run written to {out}")
        if plot:
            say(f"  plot written to {plot}")
    if strict and res.summary["outcome"] == "diverged":
        raise SystemExit(1)
