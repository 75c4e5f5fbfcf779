"""Read a robot's URDF into a :class:`~momsafe_cli.robot.chain.ChainParams` (docs/model.md §10.1).

A small reader of the tags a rigid-body model needs, on the standard library's expat parser:
``<link>`` with ``<inertial>`` (``<origin xyz rpy>``, ``<mass value>``, ``<inertia ixx..izz>``)
and ``<joint>`` (``type``, ``<parent link>``, ``<child link>``, ``<origin xyz rpy>``,
``<axis xyz>``, ``<limit lower upper effort velocity>``).  Everything else (visual and
collision geometry, meshes, transmissions, simulator tags) is ignored.  expat gives the line
of every element, so each refusal names the file, the line and the element.

* ``revolute`` and ``prismatic`` joints move; ``continuous`` is a revolute joint without
  position limits (±inf);
* ``fixed`` joints are merged: the child link's inertia joins its parent's body (the
  parallel-axis theorem at the body frame, the inertia rotated into its axes);
* moving joints off the path from the base to the tool link (a gripper's fingers) are held at
  their zero position and merged the same way (listed in ``locked_joints``);
* ``floating`` and ``planar`` joints, XML that does not parse, a link on two parents, a file
  whose links are not one tree (no path from the base to the tool link), an unknown tool
  link or one with no moving joint above it, and a moving body with no mass (nor any mass
  fixed to it: M(q) singular) are refused with one :class:`~momsafe_cli.errors.URDFError`
  line.

The base is the root link (no joint has it as child), fixed at the world origin.  A URDF
states no gravity: the caller gives it (URDF arms −z, the paper's 2R −y: the registry).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from xml.parsers import expat

import numpy as np

from momsafe_cli.errors import URDFError
from momsafe_cli.robot.chain import PRISMATIC, REVOLUTE, URDF_GRAVITY, ChainParams

#: Joint types read, and the code each moving one gets.
_MOVING = {"revolute": REVOLUTE, "continuous": REVOLUTE, "prismatic": PRISMATIC}

#: Joint types refused, and why.
_REFUSED = {
    "floating": "a free 6-DOF body (a mobile or floating base), not a joint of a fixed arm",
    "planar": "a 3-DOF motion in a plane, not a 1-DOF joint of a serial arm",
}


@dataclass
class _Node:
    tag: str
    attrib: dict
    line: int
    children: list = field(default_factory=list)

    def find(self, tag):
        return next((c for c in self.children if c.tag == tag), None)

    def findall(self, tag):
        return [c for c in self.children if c.tag == tag]


def _parse(path: Path) -> _Node:
    """The element tree of ``path``, each element with its line (expat)."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise URDFError(f"cannot read the URDF: {exc.strerror or exc}", path=path) from None
    stack: list[_Node] = []
    root: list[_Node] = []
    parser = expat.ParserCreate()

    def start(tag, attrib):
        node = _Node(tag, attrib, parser.CurrentLineNumber)
        (stack[-1].children if stack else root).append(node)
        stack.append(node)

    def end(tag):
        stack.pop()

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    try:
        parser.Parse(data, True)
    except expat.ExpatError as exc:
        raise URDFError(f"not well-formed XML: {expat.errors.messages[exc.code]}",
                        path=path, line=exc.lineno, column=exc.offset + 1) from None
    if not root or root[0].tag != "robot":
        raise URDFError(f"the root element is <{root[0].tag if root else ''}>, not <robot>: "
                        "not a URDF", path=path, line=root[0].line if root else None)
    return root[0]


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF's fixed-axis roll-pitch-yaw [rad] as a rotation matrix R = Rz(yaw) Ry(pitch)
    Rx(roll) [-]."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


class _Reader:
    """The parse of one file, with its error messages."""

    def __init__(self, path: Path):
        self.path = path
        self.robot = _parse(path)

    def fail(self, node: _Node | None, what: str, reason: str):
        raise URDFError(f"{what}: {reason}", path=self.path,
                        line=None if node is None else node.line)

    def numbers(self, node: _Node, attr: str, what: str, count: int, default=None):
        text = node.attrib.get(attr)
        if text is None:
            if default is None:
                self.fail(node, what, f"<{node.tag}> has no {attr}=")
            return np.array(default, dtype=float)
        try:
            values = [float(t) for t in text.split()]
        except ValueError:
            values = []
        if len(values) != count or not all(math.isfinite(v) for v in values):
            self.fail(node, what, f"<{node.tag} {attr}=\"{text}\"> must be {count} finite "
                                  f"number{'s' if count > 1 else ''}")
        return np.array(values)

    def origin(self, node: _Node, what: str) -> tuple[np.ndarray, np.ndarray]:
        o = node.find("origin")
        if o is None:
            return np.eye(3), np.zeros(3)
        xyz = self.numbers(o, "xyz", what, 3, (0.0, 0.0, 0.0))
        rpy = self.numbers(o, "rpy", what, 3, (0.0, 0.0, 0.0))
        return rpy_matrix(*rpy), xyz

    def inertial(self, link: _Node, what: str):
        """(mass [kg], centre of mass [m], inertia about it [kg*m^2]) in the link frame."""
        node = link.find("inertial")
        if node is None:
            return None
        R, c = self.origin(node, what)
        m_node = node.find("mass")
        if m_node is None:
            self.fail(node, what, "<inertial> has no <mass>")
        mass = float(self.numbers(m_node, "value", what, 1)[0])
        if mass < 0:
            self.fail(m_node, what, f"mass {mass} kg is negative")
        i_node = node.find("inertia")
        if i_node is None:
            self.fail(node, what, "<inertial> has no <inertia>")
        ixx, ixy, ixz, iyy, iyz, izz = (
            float(self.numbers(i_node, k, what, 1)[0])
            for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"))
        inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        eig = np.linalg.eigvalsh(inertia)
        if eig[0] < -1e-9 * max(1.0, abs(eig[-1])):
            self.fail(i_node, what, "the inertia is not positive semi-definite "
                                    f"(eigenvalues {', '.join(f'{e:.6g}' for e in eig)} kg*m^2)")
        return mass, c, R @ inertia @ R.T


@dataclass
class _Joint:
    node: _Node
    name: str
    kind: str
    parent: str
    child: str
    R: np.ndarray
    p: np.ndarray


def read_urdf(path, tool_link: str | None = None, gravity=URDF_GRAVITY) -> ChainParams:
    """Read ``path`` into the serial chain from its base link to ``tool_link``.

    Parameters
    ----------
    path : str or pathlib.Path
        The URDF file.
    tool_link : str, optional
        The link whose frame origin is the tool point.  Default: the child of the last moving
        joint, followed down through fixed joints while each link has one fixed child (the
        2R's ``tool``; docs/model.md §10.1).
    gravity : sequence of 3 float
        Gravitational acceleration in the base (world) frame [m/s^2]; default −z, 9.81.

    Returns
    -------
    ChainParams

    Raises
    ------
    URDFError
        One line naming the file, the line, the element and the reason (module docstring).
    """
    path = Path(path)
    rd = _Reader(path)
    robot = rd.robot
    gravity = np.asarray(gravity, dtype=float)
    if gravity.shape != (3,) or not np.all(np.isfinite(gravity)):
        raise URDFError(f"gravity must be 3 finite numbers [m/s^2], got {gravity.tolist()}",
                        path=path)

    links: dict[str, _Node] = {}
    for node in robot.findall("link"):
        name = node.attrib.get("name")
        if not name:
            rd.fail(node, "<link>", "has no name=")
        if name in links:
            rd.fail(node, f"link '{name}'", f"declared twice (first on line {links[name].line})")
        links[name] = node

    joints: list[_Joint] = []
    parent_joint: dict[str, _Joint] = {}
    names: set[str] = set()
    for node in robot.findall("joint"):
        name = node.attrib.get("name")
        if not name:
            rd.fail(node, "<joint>", "has no name=")
        what = f"joint '{name}'"
        if name in names:
            rd.fail(node, what, "declared twice")
        names.add(name)
        kind = node.attrib.get("type", "")
        if kind in _REFUSED:
            rd.fail(node, what, f"type '{kind}' is {_REFUSED[kind]}; momsafe reads revolute, "
                                "continuous, prismatic and fixed joints")
        if kind not in _MOVING and kind != "fixed":
            rd.fail(node, what, f"unknown type '{kind}' (revolute, continuous, prismatic, "
                                "fixed, floating or planar)")
        ends = {}
        for end in ("parent", "child"):
            e = node.find(end)
            if e is None or not e.attrib.get("link"):
                rd.fail(node, what, f"has no <{end} link=...>")
            if e.attrib["link"] not in links:
                rd.fail(e, what, f"its {end} link '{e.attrib['link']}' is not declared")
            ends[end] = e.attrib["link"]
        R, p = rd.origin(node, what)
        j = _Joint(node, name, kind, ends["parent"], ends["child"], R, p)
        if j.child in parent_joint:
            rd.fail(node, what, f"link '{j.child}' already has a parent joint "
                                f"'{parent_joint[j.child].name}': a URDF is a tree")
        parent_joint[j.child] = j
        joints.append(j)

    if not links:
        rd.fail(robot, "<robot>", "declares no link")
    roots = [n for n in links if n not in parent_joint]
    if not roots:
        rd.fail(robot, "<robot>", "every link has a parent joint: the joints form a loop")
    base = roots[0]

    # the tool link and the path base -> tool
    children: dict[str, list[_Joint]] = {}
    for j in joints:
        children.setdefault(j.parent, []).append(j)
    if tool_link is None:
        tool_link = _default_tool(base, children, links)
    if tool_link not in links:
        shown = ", ".join(list(links)[:12]) + (", ..." if len(links) > 12 else "")
        raise URDFError(f"tool link '{tool_link}' is not a link of this file ({shown})",
                        path=path)
    path_joints: list[_Joint] = []
    link = tool_link
    seen = {link}
    while link in parent_joint:
        j = parent_joint[link]
        path_joints.append(j)
        link = j.parent
        if link in seen:
            rd.fail(j.node, f"joint '{j.name}'", f"closes a loop through link '{link}'")
        seen.add(link)
    if len(roots) > 1:
        lost = ("" if link == base else
                f"; no path from the base link '{base}' to the tool link '{tool_link}'")
        rd.fail(links[roots[1]], f"link '{roots[1]}'",
                f"a second root link besides '{base}' (no joint has either as child): a URDF "
                f"is one tree with one base link{lost}")
    path_joints.reverse()
    chain = [j for j in path_joints if j.kind in _MOVING]
    if not chain:
        raise URDFError(f"no moving joint on the path from the base link '{base}' to the tool "
                        f"link '{tool_link}': nothing to simulate", path=path)
    on_chain = {j.name for j in chain}
    body_of_joint = {j.name: k for k, j in enumerate(chain)}

    # every link's body and placement in it, from the base outward
    frame_body: dict[str, int] = {base: -1}
    frame_R: dict[str, np.ndarray] = {base: np.eye(3)}
    frame_p: dict[str, np.ndarray] = {base: np.zeros(3)}
    locked: list[str] = []
    order = [base]
    for link in order:
        for j in children.get(link, []):
            if j.name in on_chain:
                frame_body[j.child] = body_of_joint[j.name]
                frame_R[j.child] = np.eye(3)
                frame_p[j.child] = np.zeros(3)
            else:
                if j.kind in _MOVING:
                    locked.append(j.name)
                frame_body[j.child] = frame_body[link]
                frame_R[j.child] = frame_R[link] @ j.R
                frame_p[j.child] = frame_p[link] + frame_R[link] @ j.p
            order.append(j.child)
    unreached = [n for n in links if n not in frame_body]
    if unreached:
        rd.fail(links[unreached[0]], f"link '{unreached[0]}'",
                f"not reached from the base link '{base}': its joints form a loop")

    n = len(chain)
    rotation = np.empty((n, 3, 3))
    translation = np.empty((n, 3))
    axis = np.empty((n, 3))
    jtype = np.empty(n, dtype=np.int64)
    parent = np.empty(n, dtype=np.int64)
    lower = np.full(n, -np.inf)
    upper = np.full(n, np.inf)
    effort = np.full(n, np.inf)
    velocity = np.full(n, np.inf)
    for k, j in enumerate(chain):
        what = f"joint '{j.name}'"
        parent[k] = frame_body[j.parent]
        rotation[k] = frame_R[j.parent] @ j.R
        translation[k] = frame_p[j.parent] + frame_R[j.parent] @ j.p
        a_node = j.node.find("axis")
        a = (np.array([1.0, 0.0, 0.0]) if a_node is None
             else rd.numbers(a_node, "xyz", what, 3, (1.0, 0.0, 0.0)))
        norm = float(np.linalg.norm(a))
        if norm == 0.0:
            rd.fail(a_node, what, "its axis is the zero vector")
        axis[k] = a / norm
        jtype[k] = _MOVING[j.kind]
        lim = j.node.find("limit")
        if lim is not None:
            if j.kind != "continuous":
                lower[k] = rd.numbers(lim, "lower", what, 1, (0.0,))[0]
                upper[k] = rd.numbers(lim, "upper", what, 1, (0.0,))[0]
                if lower[k] > upper[k]:
                    rd.fail(lim, what, f"lower limit {lower[k]} > upper limit {upper[k]}")
            effort[k] = rd.numbers(lim, "effort", what, 1, (math.inf,))[0]
            velocity[k] = rd.numbers(lim, "velocity", what, 1, (math.inf,))[0]

    # inertia of each body: every link fixed to it, at the body frame
    m_sum = np.zeros(n)
    first = np.zeros((n, 3))
    parts: list[list[tuple[float, np.ndarray, np.ndarray]]] = [[] for _ in range(n)]
    for name, node in links.items():
        b = frame_body[name]
        inert = rd.inertial(node, f"link '{name}'")
        if b < 0 or inert is None:
            continue
        m, c, I_c = inert
        Rl, pl = frame_R[name], frame_p[name]
        c_b = pl + Rl @ c
        parts[b].append((m, c_b, Rl @ I_c @ Rl.T))
        m_sum[b] += m
        first[b] += m * c_b
    com = np.zeros((n, 3))
    inertia = np.zeros((n, 3, 3))
    for b in range(n):
        if not m_sum[b] > 0:
            j = chain[b]
            rd.fail(links[j.child], f"link '{j.child}'",
                    f"moved by joint '{j.name}', it has no mass, nor has any link fixed to it: "
                    "M(q) would be singular (give it an <inertial> with a mass)")
        com[b] = first[b] / m_sum[b]
        for m, c_b, I_b in parts[b]:
            d = c_b - com[b]
            inertia[b] += I_b + m * (float(d @ d) * np.eye(3) - np.outer(d, d))

    frames = list(links)
    return ChainParams(
        name=robot.attrib.get("name", path.stem), path=str(path), base_link=base,
        joint_names=tuple(j.name for j in chain), link_names=tuple(j.child for j in chain),
        joint_type=jtype, continuous=tuple(j.kind == "continuous" for j in chain),
        parent=parent, rotation=rotation, translation=translation, axis=axis, mass=m_sum,
        com=com, inertia=inertia, lower=lower, upper=upper, effort=effort, velocity=velocity,
        gravity=gravity, frame_names=tuple(frames),
        frame_body=np.array([frame_body[f] for f in frames], dtype=np.int64),
        frame_rotation=np.array([frame_R[f] for f in frames]),
        frame_translation=np.array([frame_p[f] for f in frames]),
        tool_link=tool_link, locked_joints=tuple(locked))


def _default_tool(base: str, children: dict, links: dict) -> str:
    """The child of the last moving joint (the most moving joints from the base; on a tie
    the first met, breadth first), then down through fixed joints while the link has exactly
    one child."""
    best, best_depth = base, 0
    queue = [(base, 0)]
    for link, depth in queue:
        for j in children.get(link, []):
            d = depth + (j.kind in _MOVING)
            if j.kind in _MOVING and d > best_depth:
                best, best_depth = j.child, d
            queue.append((j.child, d))
    link = best
    while len(children.get(link, [])) == 1 and children[link][0].kind == "fixed":
        link = children[link][0].child
    return link
