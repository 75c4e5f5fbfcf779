"""``momsafe map``: robustness maps of the strategies over 1 to 3 axes (docs/maps.md)."""

from __future__ import annotations

import click

from momsafe_cli.cli.options import (
    body_region_option,
    common_options,
    complete_strategies,
    contact_option,
    l_index_option,
    out_dir_option,
    progress_bar,
    say,
    scenario_option,
    vary_option,
)
from momsafe_cli.wording import counted


@click.command(name="map")
@common_options
@scenario_option("Scenario (momsafe simulate --list-scenarios).")
@click.option("--strategy", "strategies", multiple=True, metavar="CASE",
              shell_complete=complete_strategies,
              help="Strategy case, repeatable, named as in simulate and the pipeline file's "
                   "cases [default: adjust].")
@vary_option("An axis, repeatable (1 to 3): NAME=START:STOP:NUM[:log] or NAME=V1,V2,... "
                   "with NAME one of tissue_scale, velocity [m/s], l_index [N*s], body_region "
                   "(=all or names), k1 [1/s^2], k2 [1/s], encoder_noise [rad], model_error, "
                   "delay [steps].")
@l_index_option("Momentum limit [N*s], one for both axes (L, or LX,LY with LX = LY) "
                "[default: from the body region, 2E/v_c].")
@body_region_option("ISO/TS 15066 region where no body_region axis sets it.",
                    default="upper_arm_elbow", show_default=True, dest="body_region")
@contact_option("Contact type of the region's criterion.")
@click.option("--velocity", type=float, default=0.25, show_default=True,
              help="Approach velocity [m/s] where no velocity axis sets it.")
@click.option("--tissue", default="table1", show_default=True,
              help="Tissue: 'table1' or a fit.json.")
@click.option("--tissue-scale", type=float, default=1.0, show_default=True,
              help="Stiffness scale where no tissue_scale axis sets it.")
@click.option("--dt", type=float, default=None, help="Control step [s] [default: 1e-4].")
@out_dir_option("Folder for map.csv, map.h5 and map.pdf [default: out/map].")
@click.option("--workers", type=click.IntRange(min=1), default=1, show_default=True,
              help="Worker processes (local) or Dask workers (local cluster).")
@click.option("--executor", type=click.Choice(["local", "dask"]), default="local",
              show_default=True, help="Where the cells run.")
@click.option("--scheduler", default=None, help="Dask scheduler address (--executor dask).")
@click.option("--force", is_flag=True,
              help="Replace map.csv, map.h5 or map.pdf even if momsafe did not write them.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
def map_command(scenario, strategies, vary, l_index, body_region, contact, velocity, tissue,
                tissue_scale, dt, out_dir, workers, executor, scheduler, force, as_json):
    """Map where each strategy keeps the human safe, over a grid of 1 to 3 axes.

    Every cell is a full closed-loop run.  Writes map.csv (a row per cell and strategy),
    map.h5 (a table per strategy, the axes as dimension scales) and map.pdf (heat maps of
    delivered momentum / L_index, peak force / F_max and the outcome, the safe region's
    boundary on each, and the difference of two strategies).  A cell that cannot run is
    recorded with its reason; the map goes on.

    \b
    Examples:
      momsafe map --strategy adjust --strategy none \\
          --vary tissue_scale=0.5:20:12:log --vary velocity=0.05:0.5:10 --l-index 10 \\
          --out-dir out/map --workers 2
      momsafe map --scenario iso-clamp --strategy no-compensator --vary body_region=all \\
          --vary velocity=0.1,0.25,0.4 --json
      momsafe map --vary k2=10:80:8 --vary delay=0,1,2,4 --l-index 10 --executor dask
    """
    import json
    from pathlib import Path

    if l_index is not None and len(set(l_index)) != 1:
        from momsafe_cli.errors import ConfigError

        raise ConfigError(f"--l-index: a map takes one L_index for both axes, got "
                          f"{','.join(f'{v:g}' for v in l_index)}")
    from momsafe_cli.maps.axes import parse_axis
    from momsafe_cli.maps.grid import MapSpec
    from momsafe_cli.owned import refuse_foreign
    from momsafe_cli.pipeline.executor import Executor
    from momsafe_cli.stages.map_files import MAP_FILES, run_map

    spec = MapSpec(axes=tuple(parse_axis(v) for v in vary),
                   strategies=tuple(strategies) or ("adjust",), scenario=scenario,
                   l_index=None if l_index is None else l_index[0],
                   body_region=body_region, contact=contact,
                   velocity=velocity, tissue=tissue, tissue_scale=tissue_scale, dt=dt)
    total = spec.n_cells * len(spec.strategies)
    out_dir = Path(out_dir or "out/map")
    refuse_foreign([out_dir / name for name in MAP_FILES], force)   # before any cell runs
    with Executor(executor, workers, scheduler) as ex, \
            progress_bar(total=total, desc="map", unit="cell") as bar:
        result = run_map(spec, out_dir, ex, progress=bar.update)
    s = result.summary
    if as_json:
        click.echo(json.dumps(result.to_dict(), indent=2))
        return
    shares = ", ".join(f"{k} {v:.0%}" for k, v in s["safe_share"].items())
    rate = total / result.seconds if result.seconds > 0 else float("inf")
    say(f"map: {counted(spec.n_cells, 'cell')} x "
        f"{counted(len(spec.strategies), 'strategy')} in "
        f"{result.seconds:.1f} s ({rate:.0f} cells/s); safe: {shares}"
        + (f"; {counted(s['failed_cells'], 'cell')} failed (reason in map.csv)"
           if s["failed_cells"] else ""))
    say(f"wrote {', '.join(str(f) for f in result.files)}")
