"""Robot models: the planar 2R in closed form (arm.py, docs/model.md §3) and any serial arm
from its URDF (urdf.py, chain.py, registry.py; docs/model.md §10)."""

from momsafe_cli.robot.arm import TABLE_II, ArmParams  # noqa: F401
