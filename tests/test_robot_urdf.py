"""What the URDF reader refuses, and how (robot/urdf.py): one line naming the file, the line
and the element, a URDFError (exit 2 at the command line, no traceback); ``momsafe robots``."""

import json

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from momsafe_cli.cli import cli
from momsafe_cli.errors import ConfigError, InputError, URDFError
from momsafe_cli.robot.registry import ROBOTS, load_robot
from momsafe_cli.robot.urdf import read_urdf

INERTIAL = ('<inertial><origin xyz="0.1 0 0"/><mass value="{m}"/>'
            '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>')


def _arm(j2_type="revolute", m2="1.0", extra="", j1_parent="base", tool_parent="l2"):
    """A valid two-joint arm (line numbers: one element a line), with hooks to break it."""
    return "\n".join([
        '<?xml version="1.0"?>',
        '<robot name="arm">',
        '<link name="base"/>',
        f'<joint name="j1" type="revolute"><parent link="{j1_parent}"/><child link="l1"/>'
        '<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="5" velocity="1"/></joint>',
        f'<link name="l1">{INERTIAL.format(m="1.0")}</link>',
        f'<joint name="j2" type="{j2_type}"><parent link="l1"/><child link="l2"/>'
        '<origin xyz="0.3 0 0"/><axis xyz="0 1 0"/></joint>',
        f'<link name="l2">{INERTIAL.format(m=m2) if m2 is not None else ""}</link>',
        f'<joint name="tj" type="fixed"><parent link="{tool_parent}"/><child link="tool"/>'
        '<origin xyz="0.2 0 0"/></joint>',
        '<link name="tool"/>',
        extra,
        '</robot>'])


def _write(tmp_path, text, name="arm.urdf"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _refused(path, needles, line=None, **kw):
    with pytest.raises(URDFError) as info:
        read_urdf(path, **kw)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(str(path)), msg
    if line is not None:
        assert msg.startswith(f"{path}:{line}"), msg
    for needle in needles:
        assert needle in msg, (needle, msg)
    assert isinstance(info.value, InputError) and info.value.exit_code == 2
    return msg


def test_a_valid_arm_reads(tmp_path):
    chain = read_urdf(_write(tmp_path, _arm()))
    assert chain.joint_names == ("j1", "j2") and chain.tool_link == "tool"
    assert chain.n == 2 and chain.total_mass == 2.0


def test_xml_that_does_not_parse_names_line_and_column(tmp_path):
    path = _write(tmp_path, _arm().replace('<link name="l1">', '<link name="l1"', 1))
    _refused(path, ["not well-formed XML", "column"], line=5)


def test_not_a_robot(tmp_path):
    _refused(_write(tmp_path, "<sdf version='1.6'><model/></sdf>"), ["<sdf>", "not a URDF"],
             line=1)


@pytest.mark.parametrize("kind", ["floating", "planar"])
def test_floating_and_planar_joints_are_refused(tmp_path, kind):
    msg = _refused(_write(tmp_path, _arm(j2_type=kind)), ["joint 'j2'", f"type '{kind}'"],
                   line=6)
    assert "revolute, continuous, prismatic and fixed" in msg


def test_an_unknown_joint_type(tmp_path):
    _refused(_write(tmp_path, _arm(j2_type="spherical")), ["joint 'j2'", "unknown type"],
             line=6)


def test_no_path_from_the_base_to_the_tool_link(tmp_path):
    """The tool hangs from a second tree (its root 'other'): no path from the base."""
    path = _write(tmp_path, _arm(extra='<link name="other"/>', tool_parent="other"))
    _refused(path, ["link 'other'", "second root", "no path from the base link 'base' to the "
                    "tool link 'tool'"], line=10, tool_link="tool")


def test_a_second_root_is_refused_even_off_the_path(tmp_path):
    _refused(_write(tmp_path, _arm(extra='<link name="stray"/>')), ["link 'stray'",
                                                                     "one base link"])


def test_a_moving_link_without_mass_is_refused(tmp_path):
    for m2 in ("0", None):
        path = _write(tmp_path, _arm(m2=m2))
        _refused(path, ["link 'l2'", "joint 'j2'", "no mass", "singular"], line=7)


def test_a_massless_link_with_a_mass_fixed_to_it_is_merged(tmp_path):
    """Zero mass on l2 itself but a fixed child with mass: merged, accepted; the merged body
    is the child's mass at the child's centre of mass."""
    extra = (f'<joint name="fx" type="fixed"><parent link="l2"/><child link="lump"/>'
             f'<origin xyz="0 0 0.5" rpy="0 1.5707963267948966 0"/></joint>'
             f'<link name="lump">{INERTIAL.format(m="2.0")}</link>')
    chain = read_urdf(_write(tmp_path, _arm(m2="0", extra=extra)), tool_link="tool")
    assert chain.mass[1] == 2.0
    np.testing.assert_allclose(chain.com[1], [0.0, 0.0, 0.4], atol=1e-15)


def test_an_unknown_tool_link(tmp_path):
    _refused(_write(tmp_path, _arm()), ["tool link 'flange'", "not a link", "base, l1"],
             tool_link="flange")


def test_a_tool_link_with_no_moving_joint_above_it(tmp_path):
    _refused(_write(tmp_path, _arm()), ["no moving joint", "tool link 'base'"],
             tool_link="base")


def test_a_link_with_two_parents(tmp_path):
    extra = ('<joint name="j3" type="fixed"><parent link="base"/><child link="l2"/>'
             '</joint>')
    _refused(_write(tmp_path, _arm(extra=extra)), ["joint 'j3'", "already has a parent joint "
                                                                  "'j2'"], line=10)


def test_joints_forming_a_loop(tmp_path):
    """base's own parent is l2: no root link at all."""
    extra = '<joint name="back" type="fixed"><parent link="l2"/><child link="base"/></joint>'
    _refused(_write(tmp_path, _arm(extra=extra)), ["every link has a parent joint", "loop"])


@pytest.mark.parametrize("breakage, needles", [
    (('<mass value="1.0"/>', '<mass value="-1"/>'), ["link 'l1'", "negative"]),
    (('<origin xyz="0.3 0 0"/>', '<origin xyz="0.3 0"/>'), ["joint 'j2'", "3 finite numbers"]),
    (('<origin xyz="0.3 0 0"/>', '<origin xyz="0.3 nan 0"/>'), ["joint 'j2'", "finite"]),
    (('<axis xyz="0 1 0"/>', '<axis xyz="0 0 0"/>'), ["joint 'j2'", "zero vector"]),
    (('ixx="0.01" ixy="0"', 'ixx="0.01" ixy="0.5"'), ["link 'l1'", "positive semi-definite"]),
    (('<parent link="l1"/>', '<parent link="l9"/>'), ["joint 'j2'", "'l9' is not declared"]),
    (('lower="-1" upper="1"', 'lower="1" upper="-1"'), ["joint 'j1'", "lower limit"]),
])
def test_bad_values_name_the_element(tmp_path, breakage, needles):
    old, new = breakage
    text = _arm()
    assert old in text
    _refused(_write(tmp_path, text.replace(old, new, 1)), needles)


def test_a_missing_file(tmp_path):
    _refused(tmp_path / "nope.urdf", ["cannot read"])


def test_continuous_joints_have_no_position_limits(tmp_path):
    text = _arm(j2_type="continuous").replace(
        '<axis xyz="0 1 0"/>', '<axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="3" '
                               'velocity="2"/>')
    chain = read_urdf(_write(tmp_path, text))
    assert chain.continuous == (False, True)
    assert chain.lower[1] == -np.inf and chain.upper[1] == np.inf
    assert chain.effort[1] == 3.0 and chain.velocity[1] == 2.0


def test_an_unknown_robot_name_lists_the_shipped_ones():
    with pytest.raises(ConfigError, match="paper-2r, panda, ur5"):
        load_robot("kuka")


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_any_damaged_file_reads_or_is_refused_in_one_line(tmp_path, data):
    """A valid arm cut, spliced or with an attribute value replaced anywhere: it reads, or
    the reader raises its one-line URDFError naming the file; never another exception."""
    text = _arm(extra=f'<joint name="fx" type="fixed"><parent link="l2"/><child link="m"/>'
                      f'<origin xyz="0 0 0.1" rpy="0.1 0.2 0.3"/></joint>'
                      f'<link name="m">{INERTIAL.format(m="0.5")}</link>')
    how = data.draw(st.sampled_from(["cut", "splice", "value"]))
    if how == "value":
        quotes = [i for i, c in enumerate(text) if c == '"']
        k = data.draw(st.integers(0, len(quotes) // 2 - 1))
        a, b = quotes[2 * k], quotes[2 * k + 1]
        value = data.draw(st.sampled_from(["", "x", "1 2", "nan", "-1", "1e400", "0 0 0",
                                           "revolute", "planar", "l9", "base", "1 2 3 4"]))
        text = text[:a + 1] + value + text[b:]
    else:
        a = data.draw(st.integers(0, len(text) - 1))
        b = data.draw(st.integers(a, min(len(text), a + 40)))
        piece = text[a:b] if how == "splice" else ""
        at = data.draw(st.integers(0, len(text)))
        text = (text[:a] + text[b:]) if how == "cut" else text[:at] + piece + text[at:]
    path = _write(tmp_path, text)
    try:
        chain = read_urdf(path, tool_link=data.draw(st.sampled_from([None, "tool", "m"])))
    except URDFError as exc:
        msg = str(exc)
        assert "\n" not in msg and msg.startswith(str(path)), msg
        return
    assert chain.n >= 1 and np.all(chain.mass > 0)
    M = chain.mass_matrix(np.zeros(chain.n))
    assert np.all(np.isfinite(M)) and np.allclose(M, M.T)


# ------------------------------------------------------------------------- momsafe robots

def _invoke(*args):
    return CliRunner().invoke(cli, ["robots", *map(str, args)])


def test_robots_lists_every_shipped_robot():
    result = _invoke()
    assert result.exit_code == 0, result.output
    for name in ROBOTS:
        assert name in result.output
    records = json.loads(_invoke("--json").output)
    assert [r["name"] for r in records] == list(ROBOTS)
    by_name = {r["name"]: r for r in records}
    assert by_name["panda"]["joints"] == 7 and by_name["ur5"]["joints"] == 6
    assert by_name["paper-2r"]["reach_m"] == pytest.approx(0.37, rel=1e-15)
    assert by_name["paper-2r"]["mass_kg"] == pytest.approx(2.55, rel=1e-15)
    assert by_name["panda"]["tool_link"] == "panda_hand_tcp"
    assert by_name["ur5"]["tool_link"] == "tool0"
    for r in records:
        assert r["urdf"].endswith(".urdf") and r["source"]


def test_robots_describes_a_users_file(tmp_path):
    path = _write(tmp_path, _arm())
    result = _invoke(path, "--tool-link", "l2", "--json")
    assert result.exit_code == 0, result.output
    record = json.loads(result.stdout)
    assert record["joint_names"] == ["j1", "j2"] and record["tool_link"] == "l2"
    assert record["lower"] == [-1.0, None]        # no <limit> on j2: none (JSON null)
    text = _invoke(path).output
    assert "2 joints" in text and "tool link tool" in text


@pytest.mark.parametrize("text, needles", [
    (_arm(j2_type="floating"), ["joint 'j2'", "floating"]),
    (_arm(j2_type="planar"), ["joint 'j2'", "planar"]),
    (_arm().replace("</robot>", ""), ["not well-formed XML", "column"]),
    (_arm(m2="0"), ["link 'l2'", "no mass"]),
    (_arm(extra='<link name="other"/>', tool_parent="other"), ["no path from the base"]),
])
def test_robots_refuses_a_bad_file_in_one_line(tmp_path, text, needles):
    path = _write(tmp_path, text)
    result = _invoke(path, "--tool-link", "tool")
    assert result.exit_code == 2, result.output
    assert result.output.count("\n") == 1 and result.output.startswith(f"Error: {path}")
    assert "Traceback" not in result.output
    for needle in needles:
        assert needle in result.output


def test_robots_refuses_an_unknown_name_or_tool_link():
    for args, needle in ((("kuka",), "unknown robot 'kuka'"),
                         (("ur5", "--tool-link", "flange"), "tool link 'flange'")):
        result = _invoke(*args)
        assert result.exit_code == 2 and result.output.count("\n") == 1, result.output
        assert needle in result.output
