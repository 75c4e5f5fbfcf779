"""The robots shipped with momsafe, and :func:`load_robot` (docs/model.md §10.5).

Each shipped robot is a URDF in ``momsafe_cli/robot/urdf/`` (package data: kinematic and
inertial data only, its source and licence in its header) with the tool link the controller
moves by default, the gravity it is simulated under and where its numbers come from.  A
user's own URDF is loaded the same way, by path.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from momsafe_cli.errors import ConfigError
from momsafe_cli.robot.chain import URDF_GRAVITY, ChainParams
from momsafe_cli.robot.urdf import read_urdf


@dataclass(frozen=True)
class RobotEntry:
    """A shipped robot.

    Parameters
    ----------
    name : str
        The name ``load_robot`` and ``--robot`` take.
    file : str
        Its URDF in ``momsafe_cli/robot/urdf/``.
    tool_link : str
        The default tool link (the point the controller moves).
    gravity : tuple of 3 float
        Gravitational acceleration in the base frame [m/s^2].
    source : str
        Where its kinematic and inertial numbers come from, and their licence.
    """

    name: str
    file: str
    tool_link: str
    gravity: tuple
    source: str

    @property
    def path(self) -> Path:
        """The installed URDF file."""
        return Path(str(resources.files("momsafe_cli.robot") / "urdf" / self.file))


#: The shipped robots, by name.
ROBOTS = {
    "paper-2r": RobotEntry(
        "paper-2r", "paper_2r.urdf", "tool", (0.0, -9.807, 0.0),
        "the paper's Table II (robot/arm.py TABLE_II: point masses at the link ends); "
        "planar in x-y, gravity -y"),
    "panda": RobotEntry(
        "panda", "panda.urdf", "panda_hand_tcp", URDF_GRAVITY,
        "Franka Emika Panda from example-robot-data (franka_ros), Apache-2.0; hand and "
        "fingers one rigid body on link 7"),
    "ur5": RobotEntry(
        "ur5", "ur5.urdf", "tool0", URDF_GRAVITY,
        "Universal Robots UR5 from example-robot-data (ROS-Industrial ur_description), "
        "BSD-3-Clause"),
}


def load_robot(name_or_path, tool_link: str | None = None, gravity=None) -> ChainParams:
    """A shipped robot by name, or a URDF by path, as a :class:`ChainParams`.

    Parameters
    ----------
    name_or_path : str or pathlib.Path
        A name of :data:`ROBOTS` or the path of a ``.urdf`` file.
    tool_link : str, optional
        The tool link; default the robot's (:data:`ROBOTS`) or, for a file, the end of its
        chain (:func:`momsafe_cli.robot.urdf.read_urdf`).
    gravity : sequence of 3 float, optional
        Gravity in the base frame [m/s^2]; default the robot's, −z (9.81) for a file.

    Raises
    ------
    ConfigError
        Neither a shipped robot's name nor a ``.urdf`` path (lists the names).
    URDFError
        A file that cannot be read as a serial chain (names file, line, element).
    """
    key = str(name_or_path)
    entry = ROBOTS.get(key)
    if entry is not None:
        return read_urdf(entry.path, tool_link or entry.tool_link,
                         entry.gravity if gravity is None else gravity)
    if not key.lower().endswith(".urdf"):
        raise ConfigError(f"unknown robot '{key}': one of {', '.join(ROBOTS)}, or the path of "
                          "a .urdf file")
    return read_urdf(Path(key), tool_link, URDF_GRAVITY if gravity is None else gravity)
