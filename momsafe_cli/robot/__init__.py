"""Planar 2R manipulator model (MODEL.md §3; paper §III-B, Table II)."""

from momsafe_cli.robot.arm import TABLE_II, ArmParams  # noqa: F401
