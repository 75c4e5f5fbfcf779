"""``momsafe robots``: the shipped robots, or what momsafe reads from one URDF."""

from __future__ import annotations

import click

from momsafe_cli.cli.options import common_options, complete_robots


@click.command()
@common_options
@click.argument("robot", required=False, metavar="[NAME|PATH.urdf]",
                shell_complete=complete_robots)
@click.option("--tool-link", default=None, metavar="LINK",
              help="The tool link (the point the controller moves) of the robot described; "
                   "default the robot's, or the end of a file's chain.")
@click.option("--json", "as_json", is_flag=True, help="Print JSON records.")
def robots(robot, tool_link, as_json):
    """The shipped robots (name, joints, mass, reach, tool link, URDF, source), or one
    robot's chain as momsafe reads it (its joints, limits, merged and locked links).

    Reach is the sum of the offsets from the first joint to the tool point (an upper bound
    of their distance; l1 + l2 for the 2R).  A URDF is refused, one line naming the file,
    line and element, when it does not parse, has a floating or planar joint, no path from
    the base to the tool link or a moving link without mass.

    \b
    Examples:
      momsafe robots
      momsafe robots --json
      momsafe robots panda
      momsafe robots my_arm.urdf --tool-link flange --json
    """
    import json

    from momsafe_cli.jsonsafe import json_ready
    from momsafe_cli.robot.registry import ROBOTS, load_robot

    if robot is None:
        if tool_link is not None:
            raise click.UsageError("--tool-link describes one robot: give its NAME or PATH")
        records = []
        for entry in ROBOTS.values():
            chain = load_robot(entry.name)
            records.append({"name": entry.name, "joints": chain.n,
                            "mass_kg": chain.total_mass, "reach_m": chain.reach,
                            "tool_link": chain.tool_link, "urdf": str(entry.path),
                            "source": entry.source})
        if as_json:
            click.echo(json.dumps(json_ready(records), indent=2))
            return
        for r in records:
            click.echo(f"{r['name']:<9} {r['joints']} joints, {r['mass_kg']:.3f} kg, reach "
                       f"{r['reach_m']:.3f} m, tool link {r['tool_link']}")
            click.echo(f"{'':<9} {r['urdf']}")
            click.echo(f"{'':<9} {r['source']}")
        return

    chain = load_robot(robot, tool_link=tool_link)
    record = chain.to_dict()
    if robot in ROBOTS:
        record = {"name": robot, **{k: v for k, v in record.items() if k != "name"},
                  "source": ROBOTS[robot].source}
    if as_json:
        click.echo(json.dumps(json_ready(record), indent=2))
        return
    click.echo(f"{record['name']}: {chain.n} joints, {chain.total_mass:.3f} kg, reach "
               f"{chain.reach:.3f} m, base link {chain.base_link}, tool link {chain.tool_link}")
    click.echo(f"  urdf: {chain.path}")
    click.echo("  gravity: (" + ", ".join(f"{g:g}" for g in chain.gravity) + ") m/s^2")
    width = max(len(n) for n in chain.joint_names)
    click.echo(f"  {'joint':<{width}}  {'type':<10}  {'lower':>8}  {'upper':>8}  "
               f"{'effort':>7}  {'velocity':>8}  moves")
    for k, name in enumerate(chain.joint_names):
        click.echo(f"  {name:<{width}}  {record['joint_types'][k]:<10}  "
                   f"{chain.lower[k]:>8.4g}  {chain.upper[k]:>8.4g}  {chain.effort[k]:>7.4g}  "
                   f"{chain.velocity[k]:>8.4g}  {chain.link_names[k]}")
    if chain.locked_joints:
        click.echo("  held at zero (off the path base -> tool): "
                   + ", ".join(chain.locked_joints))
