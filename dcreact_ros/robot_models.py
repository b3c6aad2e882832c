"""The LWR IV+ URDF with each of the fact sheet's three published inertia sets, from one generator (ROS-free).

The fact sheet (``shared/reference/lwr4plus_facts.md``) gives one kinematic model (§2.1) and three
link-level inertia sets:

``gaz``
    Table L-B: the Gaz/Flacco/De Luca ICRA 2016 "feasible" set mapped into the URDF link frames,
    with the regularised tensors of §3.2 (the raw tensors of links 1, 2, 3, 5, 6, 7 are not valid
    rigid bodies and PyBullet zeroes them). The base link is [F]'s. This is the default robot:
    ``urdf/lwr4plus.urdf`` is ``urdf_text("gaz")``, byte for byte.
``piaggio``
    Table L-A: the CentroEPiaggio boxes-and-cylinders guess [P], base link included.
``isir``
    Table L-C: the ISIR CAD-like set [I], base link included. [I] puts the roll joints 1, 3, 5
    elsewhere along their axes (§2.1, "Where the sources disagree"); its pitch axes coincide with
    §2.1's, so its links are the same bodies on the same joint axes and its centres of mass are
    re-expressed exactly in the §2.1 link frames (links 1, 3, 5 shift along their own z axis;
    tensors about the centre of mass are unchanged). The result is dynamically identical to [I]'s
    own model (``test/unit/test_robot_models.py`` checks it).

:func:`urdf_text` writes the complete URDF for a set: every joint, link, limit, frame and collision
shape exactly as in ``urdf/lwr4plus.urdf`` (§2.1 kinematics, §2.6 limits, the same collision
primitives), only the ``<inertial>`` blocks of ``lwr_link_0`` … ``lwr_link_7`` taken from the set, so
that studies across the three compare inertias only. The files in ``urdf/`` are its output;
regenerate them with::

    python -m dcreact_ros.robot_models urdf/          # --check: only report files that differ

Inertias are about the centre of mass, in link axes, listed (ixx, iyy, izz, ixy, ixz, iyz) [kg·m²];
masses [kg]; centres of mass in the link frame [m].
"""

from __future__ import annotations

import argparse
import math
import sys
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path

from dcreact_ros.resources import URDF_NAME, share_dir

__all__ = [
    "DEFAULT_MODEL",
    "INERTIA_SETS",
    "MODELS",
    "InertiaSet",
    "Inertial",
    "model_urdf_name",
    "model_urdf_path",
    "renamed_urdf_text",
    "urdf_text",
    "write_urdfs",
]

#: The inertia sets, in the fact sheet's order of preference (the default first).
MODELS: tuple[str, ...] = ("gaz", "piaggio", "isir")
#: The set of the package's default ``urdf/lwr4plus.urdf``.
DEFAULT_MODEL = "gaz"

#: Links carrying an inertial block, base first (link i's frame sits at joint i; link 7's is the flange).
LINKS: tuple[str, ...] = tuple(f"lwr_link_{i}" for i in range(8))


@dataclass(frozen=True)
class Inertial:
    """One link's inertial: mass [kg], centre of mass in the link frame [m], inertia about it [kg·m²]."""

    mass: float
    com: tuple[float, float, float]
    inertia: tuple[float, float, float, float, float, float]  # ixx, iyy, izz, ixy, ixz, iyz


@dataclass(frozen=True)
class InertiaSet:
    """An inertia set as the fact sheet tabulates it.

    ``links`` maps ``lwr_link_0`` … ``lwr_link_7`` to their inertials, centres of mass in the link
    frames of the joint offsets ``frame_offsets`` (``None``: those of §2.1). ``description`` is the
    "inertials" item of the URDF's header comment.
    """

    name: str
    table: str
    description: tuple[str, ...]
    links: dict[str, Inertial]
    frame_offsets: tuple[float, ...] | None = None


def _links(*rows: tuple[float, tuple[float, float, float], tuple[float, ...]]) -> dict[str, Inertial]:
    """Rows base, 1 … 7 of a table: (mass, com, (ixx, iyy, izz, ixy, ixz, iyz))."""
    assert len(rows) == len(LINKS)
    return {
        link: Inertial(float(m), (float(c[0]), float(c[1]), float(c[2])), tuple(map(float, t)))  # type: ignore[arg-type]
        for link, (m, c, t) in zip(LINKS, rows, strict=True)
    }


# ------------------------------------------------------------------------------------------- the sets
# Table L-B, fact sheet §3.2. Masses and centres of mass at full precision: the "Original numbers"
# table mapped with the §2.2 transforms (decimal arithmetic: a sign swap of two coordinates and a
# shift by a joint offset, e.g. link 1 (x, y, z)_DH -> (x, -z, y + 0.2005)). The tensors are the
# "Regularised tensors" table, link 4 the "Mapped" (= original, identity frame) one at full precision.
# The base link is [F]'s, as in the mapped table.
GAZ = InertiaSet(
    name="gaz",
    table="L-B",
    description=(
        "  - inertials: Table L-B (Gaz/Flacco/De Luca 2016 feasible set mapped into URDF link frames),",
        "    tensors regularised as in 3.2 (masses and centres of mass unchanged);",
    ),
    links=_links(
        (1.2, (0.0, 0.0, 0.055), (0.00229, 0.00216, 0.00229, 0.0, 0.0, 0.0)),
        (
            4.1948152162,
            (-0.0216387515, 0.0376881829, 0.2105),
            (0.019212, 0.019212, 0.017073, -0.0053329, 0.0041268, -0.0041268),
        ),
        (
            4.2996847737,
            (0.0003284751, -0.0041132249, 0.0823647642),
            (0.047932, 0.050000, 0.0021226, -4.53e-6, 0.00011661, -0.00090432),
        ),
        (
            3.658530333,
            (0.0002593328, -0.000100257, 0.0862568155),
            (0.048075, 0.050000, 0.0019583, -1.15e-6, 0.00027142, 0.00056403),
        ),
        (
            2.3846673548,
            (-0.0014648843, -0.0000461, 0.148580959),
            (0.0124233226, 0.0072708907, 0.0099884782, 2.25e-7, -0.0005187982, -0.0005484476),
        ),
        (
            1.7035567183,
            (-0.0003791484, 0.0101255137, 0.1346473869),
            (0.0081375, 0.0079425, 0.0038296, 2.35e-5, -0.00015461, 0.0034972),
        ),
        (
            0.4000713156,
            (0.0020739022, 0.0586184696, -0.044799983),
            (0.0021626, 0.0018012, 0.0036316, 2.86e-5, -1.74e-5, -0.00055615),
        ),
        (
            0.6501439811,
            (-0.0004601303, 0.0014789221, -0.0064391718),
            (5.82e-5, 8.05e-5, 0.00011875, -3.98e-7, 0.0, 0.0),
        ),
    ),
)

# Table L-A, fact sheet §3.1 (ixy = ixz = iyz = 0 on every link).
PIAGGIO = InertiaSet(
    name="piaggio",
    table="L-A",
    description=(
        "  - inertials: Table L-A (CentroEPiaggio geometric guess [P], boxes and cylinders, base included;",
        "    placeholder numbers, not identified);",
    ),
    links=_links(
        (2.0, (0.0, 0.0, 0.055), (0.0038167, 0.0036, 0.0038167, 0.0, 0.0, 0.0)),
        (2.35, (0.0, -0.06, 0.130), (0.016058, 0.003525, 0.013943, 0.0, 0.0, 0.0)),
        (2.35, (0.0, 0.06, 0.070), (0.016058, 0.003525, 0.013943, 0.0, 0.0, 0.0)),
        (2.35, (0.0, 0.06, 0.130), (0.016058, 0.003525, 0.013943, 0.0, 0.0, 0.0)),
        (2.35, (0.0, -0.06, 0.070), (0.016058, 0.003525, 0.013943, 0.0, 0.0, 0.0)),
        (2.35, (0.0, 0.0, 0.124), (0.014865, 0.003525, 0.012750, 0.0, 0.0, 0.0)),
        (1.1, (0.0, 0.0, 0.0625), (0.0028646, 0.0028646, 0.0028646, 0.0, 0.0, 0.0)),
        (0.25, (0.0, 0.0, 0.0), (0.00041667, 0.00041667, 0.00041667, 0.0, 0.0, 0.0)),
    ),
)

# Table L-C, fact sheet §3.3, as tabulated: centres of mass in [I]'s link frames (its joint offsets).
# Link 6's ixy and ixz are printed "~0" and taken as 0. Link 1's moments are ~10x those of its mirror
# image link 3 (the fact sheet suspects a typo in [I]); they are kept as published.
ISIR = InertiaSet(
    name="isir",
    table="L-C",
    description=(
        "  - inertials: Table L-C (ISIR CAD-like set [I], base included); the centres of mass of links 1, 3, 5",
        "    moved from [I]'s joint offsets into these link frames (the same bodies on the same joint axes);",
    ),
    frame_offsets=(0.102, 0.2085, 0.1915, 0.2085, 0.1915, 0.1985, 0.078),
    links=_links(
        (1.21032, (-0.000638, 5.0e-6, 0.048229), (0.026256, 0.028072, 0.030700, -5.3e-7, 3.78e-5, -2.6e-7)),
        (2.30340, (-6e-8, 0.023327, 0.118146), (0.156081, 0.153468, 0.044074, 6e-8, -1.6e-7, 0.031917)),
        (2.30344, (1.3e-6, -0.032746, 0.073656), (0.014235, 0.014132, 0.0042479, -4e-8, 1.7e-7, 0.0022809)),
        (2.30342, (-1.4e-6, -0.023330, 0.118150), (0.015610, 0.015348, 0.0044071, 5e-8, 1.2e-7, -0.0031922)),
        (2.30344, (1.1e-7, 0.032744, 0.073659), (0.014234, 0.014132, 0.0042482, -6e-8, -1.6e-7, -0.0022806)),
        (1.60060, (-6e-7, 0.020775, 0.086205), (0.0088081, 0.0081352, 0.0035971, 1.2e-7, -6e-8, 0.0026144)),
        (1.49302, (-3e-8, -0.0045175, -0.0029532), (0.029854, 0.029983, 0.032363, 0.0, 0.0, -2.5e-5)),
        (0.10869, (0.0, 0.0, -0.015815), (0.041791, 0.041791, 0.070076, 0.0, 0.0, 0.0)),
    ),
)

INERTIA_SETS: dict[str, InertiaSet] = {s.name: s for s in (GAZ, PIAGGIO, ISIR)}
assert tuple(INERTIA_SETS) == MODELS


# ------------------------------------------------------------------------------------------- kinematics
@dataclass(frozen=True)
class _Joint:
    offset: float  # origin: pure translation along the parent's z [m]
    axis: tuple[float, float, float]
    limit_deg: float  # symmetric position limit
    velocity_deg_s: float
    effort: float


# Fact sheet §2.1 (offsets, axes z, -y, z, +y, z, -y, z) and §2.6 (velocity and effort limits).
JOINTS: tuple[_Joint, ...] = (
    _Joint(0.11, (0.0, 0.0, 1.0), 170.0, 110.0, 176.0),
    _Joint(0.2005, (0.0, -1.0, 0.0), 120.0, 110.0, 176.0),
    _Joint(0.2, (0.0, 0.0, 1.0), 170.0, 128.0, 100.0),
    _Joint(0.2, (0.0, 1.0, 0.0), 120.0, 128.0, 100.0),
    _Joint(0.2, (0.0, 0.0, 1.0), 170.0, 204.0, 100.0),
    _Joint(0.19, (0.0, -1.0, 0.0), 120.0, 184.0, 38.0),
    _Joint(0.078, (0.0, 0.0, 1.0), 170.0, 184.0, 38.0),
)

# Visual = collision primitives per link: (kind, centre z in the link frame, radius, length or None, material).
_SHAPES: tuple[tuple[tuple[str, float, float, float | None, str], ...], ...] = (
    (("cylinder", 0.055, 0.06, 0.11, "lwr_grey"),),
    (("cylinder", 0.10025, 0.06, 0.2005, "lwr_orange"), ("sphere", 0.2005, 0.06, None, "lwr_orange")),
    (("cylinder", 0.1, 0.06, 0.2, "lwr_orange"),),
    (("cylinder", 0.1, 0.06, 0.2, "lwr_orange"), ("sphere", 0.2, 0.06, None, "lwr_orange")),
    (("cylinder", 0.1, 0.06, 0.2, "lwr_orange"),),
    (("cylinder", 0.095, 0.055, 0.19, "lwr_orange"), ("sphere", 0.19, 0.055, None, "lwr_orange")),
    (("cylinder", 0.049, 0.045, 0.058, "lwr_orange"),),
    (("cylinder", -0.01, 0.04, 0.02, "lwr_grey"),),
)

_HEADER_TOP = """<?xml version="1.0"?>
<!--
  KUKA LWR IV+ (LWR 4+) for dcreact_ros, written from ../shared/reference/lwr4plus_facts.md:
  - kinematics: fact sheet 2.1 (joint origins are pure z translations, axes z,-y,z,+y,z,-y,z);
"""
_HEADER_BOTTOM = """  - limits: 2.6 (position +-170/120 deg, velocity 110,110,128,128,204,184,184 deg/s,
    effort 176,176,100,100,100,38,38 Nm);
  - collision: cylinders and spheres of about 0.12 m diameter along each segment.
  Link i frame sits at joint i; lwr_link_7 frame is the flange, and lwr_flange is a fixed frame on it.
  Joint damping and friction are zero: friction is modelled, when wanted, by the simulator.
"""
_GENERATED_NOTE = """  Generated by dcreact_ros/robot_models.py (python -m dcreact_ros.robot_models urdf/):
  edit the generator, not this file.
"""
_SOURCE_FRAMES_NOTE = """  NOT FOR USE: written with the inertia set's own joint offsets, only to check its
  transcription against the fact sheet's section 4 (the collision shapes are those of 2.1 and
  may sit a few mm off).
"""

_FLANGE_WHY = "a tiny explicit inertial keeps PyBullet from giving it 1 kg."


def _fixed_link_xml(
    name: str, parent: str, z: str = "0", *, mass: str = "1e-06", com_z: str = "0", inertia: Sequence[str] = ()
) -> str:
    """A link on a fixed joint ``<name>_joint``, ``z`` along its parent's z axis, its centre of mass ``com_z``
    along its own; by default a frame of tiny mass (PyBullet would give a massless one 1 kg)."""
    ixx, iyy, izz = inertia or ("1e-12", "1e-12", "1e-12")
    return f"""  <link name="{name}">
    <inertial>
      <origin xyz="0 0 {com_z}" rpy="0 0 0"/>
      <mass value="{mass}"/>
      <inertia ixx="{ixx}" ixy="0" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}"/>
    </inertial>
  </link>
  <joint name="{name}_joint" type="fixed">
    <parent link="{parent}"/>
    <child link="{name}"/>
    <origin xyz="0 0 {z}" rpy="0 0 0"/>
  </joint>
"""


_FLANGE = f"""  <!-- The flange frame: massless in reality; {_FLANGE_WHY} -->
{_fixed_link_xml("lwr_flange", "lwr_link_7")}</robot>
"""


def _num(x: float) -> str:
    return repr(float(x))


def _vec(v: Sequence[float]) -> str:
    return " ".join(_num(x) for x in v)


def _dec(x: float) -> Decimal:
    return Decimal(repr(float(x)))


def frame_heights(offsets: Sequence[float]) -> tuple[Decimal, ...]:
    """Heights of the link frames 1 … 7 above the base at q = 0 for joint offsets ``offsets`` (exact decimals)."""
    heights, h = [], Decimal(0)
    for offset in offsets:
        h += _dec(offset)
        heights.append(h)
    return tuple(heights)


def link_inertials(model: str, *, source_frames: bool = False) -> dict[str, Inertial]:
    """The inertials of ``model`` in the §2.1 link frames (``source_frames``: in the set's own, as tabulated).

    A set tabulated in other link frames (``frame_offsets``) is re-expressed by moving each centre of
    mass by the shift of its link frame; that is exact only along the link's own joint axis, which is
    checked (the other links' frames must coincide).
    """
    inertia_set = _set(model)
    if source_frames or inertia_set.frame_offsets is None:
        return dict(inertia_set.links)
    ours = frame_heights([j.offset for j in JOINTS])
    theirs = frame_heights(inertia_set.frame_offsets)
    out = {LINKS[0]: inertia_set.links[LINKS[0]]}
    for i, joint in enumerate(JOINTS, start=1):
        link = inertia_set.links[LINKS[i]]
        shift = theirs[i - 1] - ours[i - 1]  # source frame origin, in our link frame (along z)
        if shift and joint.axis != (0.0, 0.0, 1.0):
            raise ValueError(f"{model}: link {i} frame moves by {shift} m across its joint axis {joint.axis}")
        x, y, z = link.com
        out[LINKS[i]] = Inertial(link.mass, (x, y, float(_dec(z) + shift)), link.inertia)
    return out


def _set(model: str) -> InertiaSet:
    try:
        return INERTIA_SETS[model]
    except KeyError:
        raise ValueError(f"unknown inertia set {model!r}; the sets are {MODELS}") from None


def _inertial_xml(inertial: Inertial) -> list[str]:
    ixx, iyy, izz, ixy, ixz, iyz = (_num(v) for v in inertial.inertia)
    return [
        "    <inertial>",
        f'      <origin xyz="{_vec(inertial.com)}" rpy="0 0 0"/>',
        f'      <mass value="{_num(inertial.mass)}"/>',
        f'      <inertia ixx="{ixx}" ixy="{ixy}" ixz="{ixz}" iyy="{iyy}" iyz="{iyz}" izz="{izz}"/>',
        "    </inertial>",
    ]


def _shape_xml(kind: str, z: float, radius: float, length: float | None, material: str) -> list[str]:
    if kind == "cylinder":
        geometry = f'<cylinder radius="{_num(radius)}" length="{_num(length)}"/>'  # type: ignore[arg-type]
    else:
        geometry = f'<sphere radius="{_num(radius)}"/>'
    origin = f'      <origin xyz="{_vec((0.0, 0.0, z))}" rpy="0 0 0"/>'
    body = [origin, f"      <geometry>{geometry}</geometry>"]
    visual = ["    <visual>", *body, f'      <material name="{material}"/>', "    </visual>"]
    return [*visual, "    <collision>", *body, "    </collision>"]


def urdf_text(model: str = DEFAULT_MODEL, *, source_frames: bool = False) -> str:
    """The complete URDF of the LWR IV+ with inertia set ``model`` (one of :data:`MODELS`).

    Kinematics (§2.1), limits (§2.6), frames and collision shapes are those of ``urdf/lwr4plus.urdf``
    for every set; only the inertials of ``lwr_link_0`` … ``lwr_link_7`` differ.
    ``urdf_text("gaz")`` is ``urdf/lwr4plus.urdf`` byte for byte.

    ``source_frames`` is **only for checking the transcription**: it writes the set's own joint offsets
    (only ``isir`` has its own) with the centres of mass as tabulated, i.e. the model the fact sheet's
    §4 evaluated. It is dynamically identical to the default text (the tests check that), so it is
    never needed for a study.
    """
    inertia_set = _set(model)
    inertials = link_inertials(model, source_frames=source_frames)
    offsets = [j.offset for j in JOINTS]
    if source_frames and inertia_set.frame_offsets is not None:
        offsets = list(inertia_set.frame_offsets)
    lines = [_HEADER_TOP.rstrip("\n"), *inertia_set.description, _HEADER_BOTTOM.rstrip("\n")]
    if model != DEFAULT_MODEL or source_frames:
        lines.append(_GENERATED_NOTE.rstrip("\n"))
    if source_frames:
        lines.append(_SOURCE_FRAMES_NOTE.rstrip("\n"))
    lines += [
        "-->",
        '<robot name="lwr4plus">',
        '  <material name="lwr_orange"><color rgba="1.0 0.45 0.0 1.0"/></material>',
        '  <material name="lwr_grey"><color rgba="0.6 0.6 0.6 1.0"/></material>',
    ]
    for i, link in enumerate(LINKS):
        if i > 0:
            joint = JOINTS[i - 1]
            limit = math.radians(joint.limit_deg)
            lines += [
                f'  <joint name="lwr_joint_{i}" type="revolute">',
                f'    <parent link="{LINKS[i - 1]}"/>',
                f'    <child link="{link}"/>',
                f'    <origin xyz="0 0 {_num(offsets[i - 1])}" rpy="0 0 0"/>',
                f'    <axis xyz="{_vec(joint.axis)}"/>',
                f'    <limit lower="{_num(-limit)}" upper="{_num(limit)}" '
                f'velocity="{_num(math.radians(joint.velocity_deg_s))}" effort="{_num(joint.effort)}"/>',
                '    <dynamics damping="0.0" friction="0.0"/>',
                "  </joint>",
            ]
        lines.append(f'  <link name="{link}">')
        lines += _inertial_xml(inertials[link])
        for shape in _SHAPES[i]:
            lines += _shape_xml(*shape)
        lines.append("  </link>")
    return "\n".join(lines) + "\n" + _FLANGE


def renamed_urdf_text(
    prefix: str = "arm_",
    *,
    flange: str = "arm_tool0",
    tool_length: float = 0.1,
    tool_mass: float = 0.1,
    tool_tip: str = "arm_tool_tip",
    model: str = DEFAULT_MODEL,
) -> str:
    """The LWR's URDF under other names and with a tool: the test of "any serial arm from its description".

    Every joint, link and material named ``lwr_*`` is renamed ``<prefix>*`` (``lwr_joint_1`` →
    ``arm_joint_1``, ``lwr_link_0`` → ``arm_link_0``), the flange ``lwr_flange`` becomes ``flange``, and a
    rigid tool is fixed on the flange: a link ``<prefix>tool`` (a thin rod of ``tool_mass`` along the
    flange's z axis, its centre of mass half-way) on a fixed joint, and the frame ``tool_tip`` (a tiny
    inertial, as the flange's, so that PyBullet keeps it massless) ``tool_length`` further along z.
    Kinematics, limits and the arm's inertials are those of :func:`urdf_text` of ``model``.

    Parameters
    ----------
    prefix : str
        Replaces the ``lwr_`` of every name.
    flange : str
        The flange's new name.
    tool_length : float
        Distance from the flange to the tool tip along the flange's z axis [m], > 0.
    tool_mass : float
        Mass of the tool [kg], > 0.
    tool_tip : str
        The tool tip's frame (a link), e.g. the nodes' ``ee_frame``.
    model : str
        The inertia set of the arm (:data:`MODELS`).

    Returns
    -------
    str
        The URDF document.
    """
    if not (tool_length > 0.0 and tool_mass > 0.0):
        raise ValueError(f"the tool needs a positive length and mass, got {tool_length} m, {tool_mass} kg")
    robot = ET.fromstring(urdf_text(model))

    def renamed(name: str) -> str:
        if name == "lwr_flange":
            return flange
        return prefix + name.removeprefix("lwr_") if name.startswith("lwr_") else name

    robot.set("name", prefix + "robot")
    for element in robot.iter():
        for key in ("name", "link"):
            if element.tag == "robot" or key not in element.attrib:
                continue
            element.set(key, renamed(element.get(key, "")))
    across = tool_mass * tool_length**2 / 12.0  # a thin rod's inertia about its centre, across it
    tool = prefix + "tool"
    rod = _fixed_link_xml(
        tool, flange, mass=_num(tool_mass), com_z=_num(tool_length / 2.0), inertia=(repr(across), repr(across), "1e-06")
    )
    tool_xml = f"<tool>\n{rod}{_fixed_link_xml(tool_tip, tool, _num(tool_length))}</tool>"
    robot.extend(list(ET.fromstring(tool_xml)))
    ET.indent(robot, space="  ")
    note = (
        f"<!-- Generated by dcreact_ros.robot_models.renamed_urdf_text: the LWR IV+ ({model}) renamed "
        f"lwr_ -> {prefix}, flange {flange}, with a {_num(tool_length)} m, {_num(tool_mass)} kg tool, "
        f"tip {tool_tip}. -->"
    )
    return '<?xml version="1.0"?>\n' + note + "\n" + ET.tostring(robot, encoding="unicode") + "\n"


def model_urdf_name(name: str) -> str:
    """File name of the URDF of inertia set ``name``: ``lwr4plus_<name>.urdf``."""
    _set(name)
    return f"{Path(URDF_NAME).stem}_{name}{Path(URDF_NAME).suffix}"


def model_urdf_path(name: str) -> Path:
    """The package's ``urdf/lwr4plus_<name>.urdf`` (found like :func:`dcreact_ros.resources.urdf_path`)."""
    return share_dir() / "urdf" / model_urdf_name(name)


def generated_files() -> dict[str, str]:
    """Every URDF file the generator owns (file name → text): the three sets and the default ``lwr4plus.urdf``."""
    files = {model_urdf_name(name): urdf_text(name) for name in MODELS}
    files[URDF_NAME] = urdf_text(DEFAULT_MODEL)
    return files


def write_urdfs(directory: str | Path, *, check: bool = False) -> list[Path]:
    """Write :func:`generated_files` into ``directory``; returns the files that were (``check``: would be) changed.

    A file whose text is already right is not rewritten. ``check`` writes nothing.
    """
    directory = Path(directory)
    changed = []
    for name, text in generated_files().items():
        path = directory / name
        if path.is_file() and path.read_text(encoding="utf-8") == text:
            continue
        changed.append(path)
        if not check:
            directory.mkdir(parents=True, exist_ok=True)
            path.write_text(text, encoding="utf-8")
    return changed


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m dcreact_ros.robot_models", description=__doc__.splitlines()[0])
    parser.add_argument("directory", nargs="?", default="urdf", help="where to write the URDFs (default: urdf)")
    parser.add_argument("--check", action="store_true", help="write nothing; exit 1 if a file differs")
    args = parser.parse_args(argv)
    changed = write_urdfs(args.directory, check=args.check)
    for path in changed:
        print(f"{'differs' if args.check else 'wrote'}: {path}")
    return 1 if args.check and changed else 0


if __name__ == "__main__":
    sys.exit(main())
