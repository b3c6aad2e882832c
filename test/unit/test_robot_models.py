"""dcreact_ros.robot_models: the fact sheet's three inertia sets as URDFs, checked against the fact sheet.

Reference: ``shared/reference/lwr4plus_facts.md`` (§2.2 DH table, §2.4 arm masses, §3 tables, §4 sanity check).

How printed numbers are compared
--------------------------------
§4 prints every number rounded to the decimals shown (3–4 significant digits, fewer on the small wrist
terms; a bare "0" stands for 0 at the row's decimals). An entry printed with d decimals is reproduced
when our value rounds to it: |x − p| ≤ ½·10⁻ᵈ. Of the 151 printed entries checked here, three are just outside
that, by 0.1–5 % of the half unit: Piaggio g(q0_exp)₅ = 0.014994 printed 0.02, the Gaz eig max
2.393484 printed 2.394 and the Gaz DH-frame g(q0_sim)₅ = −0.349476 printed −0.350. All three, and
every other entry, are exactly what rounding first to d+1 decimals and then to d (half up) gives: the
fact sheet rounded twice. So an entry passes when it equals one of the two roundings of our value
(an interval of at most 0.55 units of the last printed digit), and nothing wider. What this cannot
see: an error that moves a §4 number by less than that, e.g. the small off-diagonal tensor terms, or
the wrist terms printed with one significant digit (Gaz M₇₇ "0.0001"); the Gaz centres of mass are
checked exactly against the original DH table instead, and the Gaz file against today's URDF.

The ISIR set
------------
§4 evaluated model C with [I]'s own joint offsets (0.102, 0.2085, …). Our ``isir`` URDF keeps the §2.1
offsets, which put the same pitch axes at the same heights and move only the link frames 1, 3, 5 along
their own roll axes, so the generator re-expresses those centres of mass in our frames. That makes it
the same rigid bodies on the same joint axes as model C: ``test_isir_is_model_c`` checks that M, g and
the flange pose equal those of ``urdf_text("isir", source_frames=True)`` (the set with [I]'s offsets,
written only for this check) to round-off, and that the latter really has [I]'s offsets. The §4 row
is then compared with the generated file itself.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from decimal import ROUND_HALF_UP, Decimal
from pathlib import Path

import numpy as np
import pinocchio as pin
import pybullet as p
import pytest
from helpers.imports import ROS_ROOTS, imported_roots
from helpers.model import Q0_EXP, Q0_SIM
from numpy.testing import assert_allclose

from dcreact_ros import robot_models as rm
from dcreact_ros.core.model import RobotModel
from dcreact_ros.resources import URDF_NAME, share_dir, urdf_path
from sim_bridge.world import LwrWorld, SimConfig

Q_HORIZONTAL = np.array([0.0, math.pi / 2, 0.0, 0.0, 0.0, 0.0, 0.0])
Q_RANDOM = np.random.default_rng(4).uniform(-2.0, 2.0, (5, 7))

# Fact sheet §4 table, as printed (ASCII minus). eig: min and max eigenvalue of M(q0_sim).
SECTION_4 = {
    "piaggio": {
        "diag M(q0_sim)": "2.121, 2.219, 0.474, 0.544, 0.0169, 0.0091, 0.0004",
        "g(q0_sim)": "0, -37.83, 6.49, 12.58, -0.22, -0.66, 0",
        "g(q0_exp)": "0, -38.62, -2.06, 12.86, 0.02, -0.02, 0",
        "g(horizontal)": "0, -48.08, 0, 15.11, 0, -0.87, 0",
        "eig M(q0_sim)": "0.00041, 2.696",
        "M13, M24": "0.755, -0.645",
    },
    "gaz": {  # "B Gaz (regularised)": g is "same as raw"
        "diag M(q0_sim)": "1.890, 2.067, 0.362, 0.445, 0.0095, 0.0060, 0.0001",
        "g(q0_sim)": "0, -37.19, 5.61, 11.08, -0.35, -0.21, 0.01",
        "g(q0_exp)": "0, -38.20, -2.21, 11.76, -0.37, -0.01, 0",
        "g(horizontal)": "0, -47.28, -0.40, 13.37, -0.41, -0.28, -0.01",
        "eig M(q0_sim)": "0.00012, 2.394",
        # "Independent check of the mapping": gravity computed in DH frames.
        "g(q0_sim) in DH frames": "0, -37.192, 5.611, 11.077, -0.350, -0.214, 0.0085",
    },
    "isir": {
        "diag M(q0_sim)": "1.829, 1.958, 0.421, 0.476, 0.102, 0.072, 0.070",
        "g(q0_sim)": "0, -33.44, 5.07, 10.10, -0.19, -0.02, 0",
        "g(q0_exp)": "0, -34.53, -2.13, 10.94, -0.24, 0, 0",
        "g(horizontal)": "0, -42.44, -0.47, 12.18, -0.26, -0.02, 0",
        "eig M(q0_sim)": "0.0194, 2.279",
    },
}

# Fact sheet §4: full M(q0_sim) of the regularised Gaz model, printed to 4 decimals.
GAZ_M_Q0_SIM = """
 1.8902 -0.1218  0.6386 -0.3370  0.0041  0.0161  0.0004
-0.1218  2.0668 -0.3997 -0.5446  0.0216  0.0167 -0.0006
 0.6386 -0.3997  0.3624 -0.0050  0.0017  0.0025  0.0004
-0.3370 -0.5446 -0.0050  0.4451 -0.0116 -0.0160  0.0002
 0.0041  0.0216  0.0017 -0.0116  0.0095 -0.0005  0.0001
 0.0161  0.0167  0.0025 -0.0160 -0.0005  0.0060 -0.0000
 0.0004 -0.0006  0.0004  0.0002  0.0001 -0.0000  0.0001
"""

# Fact sheet §3.2 "Original numbers (Gaz DH frames)": mass and centre of mass in DH frame i, links 1…7,
# and §2.2's standard DH table (a, alpha, d), base frame on the mounting plane (0.3105 below the shoulder).
GAZ_DH_ORIGINAL = [
    (4.1948152162, (-0.0216387515, 0.01, -0.0376881829)),
    (4.2996847737, (0.0003284751, -0.0041132249, 0.0823647642)),
    (3.658530333, (0.0002593328, 0.1137431845, -0.000100257)),
    (2.3846673548, (-0.0014648843, -0.0000461, 0.148580959)),
    (1.7035567183, (-0.0003791484, -0.0553526131, -0.0101255137)),
    (0.4000713156, (0.0020739022, 0.0586184696, -0.044799983)),
    (0.6501439811, (-0.0004601303, 0.0014789221, 0.0715608282)),
]
GAZ_DH_LINK4_TENSOR = (0.0124233226, 0.0072708907, 0.0099884782, 2.25e-7, -0.0005187982, -0.0005484476)
DH = [(0, math.pi / 2, 0), (0, -math.pi / 2, 0), (0, -math.pi / 2, 0.40), (0, math.pi / 2, 0)]
DH += [(0, math.pi / 2, 0.39), (0, -math.pi / 2, 0), (0, 0, 0)]
DH_BASE_HEIGHT = 0.3105
# The URDF's massless-frame stand-in, 1 mg at the flange (0.078 along z of DH frame 7); not part of the table.
FLANGE_MASS = (1e-6, (0.0, 0.0, 0.078))

# Fact sheet §2.4, "Arm mass in the models" [kg], as printed.
ARM_MASS = {"gaz": ("links 1-7", "17.29"), "piaggio": ("with base", "15.10"), "isir": ("with base", "13.63")}


# ------------------------------------------------------------------------------------------- helpers
def _round(x: float, decimals: int) -> Decimal:
    return Decimal(repr(float(x))).quantize(Decimal(1).scaleb(-decimals), rounding=ROUND_HALF_UP)


def _printed(row: str) -> list[tuple[str, int]]:
    """The entries of a printed row with their decimals (a bare 0 takes the row's)."""
    items = row.split(",") if "," in row else row.split()
    items = [t.strip() for t in items]
    decimals = [len(t.split(".")[1]) if "." in t else 0 for t in items]
    row_decimals = max(decimals)
    return [(t, row_decimals if float(t) == 0 and "." not in t else d) for t, d in zip(items, decimals, strict=True)]


def _mismatches(values: np.ndarray, row: str) -> list[str]:
    """Entries of ``row`` that are neither rounding of ``values`` (see the module docstring)."""
    entries = _printed(row)
    assert len(entries) == len(values)
    out = []
    for i, (x, (text, d)) in enumerate(zip(values, entries, strict=True)):
        printed = Decimal(text).quantize(Decimal(1).scaleb(-d))
        if printed not in (_round(x, d), _round(float(_round(x, d + 1)), d)):
            out.append(f"[{i}] {x:.6g} printed {text}")
    return out


def _pin(text: str) -> RobotModel:
    return RobotModel(pin.buildModelFromXML(text), "lwr_flange")


def _quantities(model: RobotModel) -> dict[str, np.ndarray]:
    M = model.mass_matrix(Q0_SIM)
    return {
        "diag M(q0_sim)": np.diag(M),
        "g(q0_sim)": model.gravity(Q0_SIM),
        "g(q0_exp)": model.gravity(Q0_EXP),
        "g(horizontal)": model.gravity(Q_HORIZONTAL),
        "eig M(q0_sim)": np.linalg.eigvalsh(M)[[0, -1]],
        "M13, M24": np.array([M[0, 2], M[1, 3]]),
        "g(q0_sim) in DH frames": model.gravity(Q0_SIM),
    }


@pytest.fixture(scope="module")
def models() -> dict[str, RobotModel]:
    """Pinocchio on each generated file, loaded like the project loads a URDF."""
    return {name: RobotModel.from_urdf(rm.model_urdf_path(name)) for name in rm.MODELS}


def _strip_inertials(text: str) -> bytes:
    root = ET.fromstring(text)
    for link in root.findall("link"):
        if link.get("name") in rm.LINKS:
            link.remove(link.find("inertial"))
    return ET.tostring(root)


# ------------------------------------------------------------------------------------------- the files
@pytest.mark.parametrize("name", sorted(rm.generated_files()))
def test_generated_file_is_the_generators_output(name: str) -> None:
    path = share_dir() / "urdf" / name
    assert path.read_text(encoding="utf-8") == rm.generated_files()[name], (
        f"{path} differs from dcreact_ros.robot_models: regenerate with `python -m dcreact_ros.robot_models urdf/`"
    )


def test_the_default_urdf_is_the_gaz_variant_byte_for_byte() -> None:
    assert set(rm.generated_files()) == {URDF_NAME, *(f"lwr4plus_{n}.urdf" for n in rm.MODELS)}
    assert urdf_path().read_bytes() == rm.model_urdf_path("gaz").read_bytes()
    assert rm.urdf_text() == rm.urdf_text("gaz")


def test_model_urdf_path() -> None:
    for name in rm.MODELS:
        assert rm.model_urdf_path(name) == share_dir() / "urdf" / f"lwr4plus_{name}.urdf"
        assert rm.model_urdf_path(name).is_file()
    with pytest.raises(ValueError, match="unknown inertia set"):
        rm.model_urdf_path("raw_gaz")
    with pytest.raises(ValueError, match="unknown inertia set"):
        rm.urdf_text("Gaz")


@pytest.mark.parametrize("name", ["piaggio", "isir"])
def test_the_variants_differ_only_in_the_link_inertials(name: str) -> None:
    """Joints, limits, frames, shapes: those of the gaz file; every inertial of links 0…7 is the set's own."""
    gaz, text = rm.urdf_text("gaz"), rm.urdf_text(name)
    assert _strip_inertials(text) == _strip_inertials(gaz)
    ours = {link.get("name"): ET.tostring(link.find("inertial")) for link in ET.fromstring(text).findall("link")}
    theirs = {link.get("name"): ET.tostring(link.find("inertial")) for link in ET.fromstring(gaz).findall("link")}
    assert [link for link in rm.LINKS if ours[link] == theirs[link]] == []
    assert ours["lwr_flange"] == theirs["lwr_flange"]


def test_write_urdfs_and_the_command_line(tmp_path: Path) -> None:
    written = rm.write_urdfs(tmp_path)
    assert sorted(p.name for p in written) == sorted(rm.generated_files())
    assert rm.write_urdfs(tmp_path) == []  # nothing left to change
    drifted = tmp_path / "lwr4plus_isir.urdf"
    drifted.write_text(drifted.read_text().replace('value="0.10869"', 'value="0.1087"'))
    assert rm.write_urdfs(tmp_path, check=True) == [drifted]
    assert rm.main([str(tmp_path), "--check"]) == 1
    assert "0.1087" in drifted.read_text()  # --check wrote nothing
    assert rm.main([str(tmp_path)]) == 0
    assert rm.main([str(tmp_path), "--check"]) == 0


def test_the_module_needs_no_ros_pinocchio_or_pybullet() -> None:
    loaded = imported_roots(["dcreact_ros.robot_models"], roots={*ROS_ROOTS, "pinocchio", "pybullet", "yaml"})
    assert loaded == []


# ------------------------------------------------------------------------------------------- the numbers
@pytest.mark.parametrize("name", rm.MODELS)
def test_arm_mass_matches_section_2_4(name: str) -> None:
    links = rm.link_inertials(name)
    which, printed = ARM_MASS[name]
    total = sum(links[link].mass for link in (rm.LINKS if which == "with base" else rm.LINKS[1:]))
    assert _mismatches(np.array([total]), printed) == []


@pytest.mark.parametrize(
    ("name", "quantity"), [(name, quantity) for name, rows in SECTION_4.items() for quantity in rows]
)
def test_section_4_row(models: dict[str, RobotModel], name: str, quantity: str) -> None:
    """diag M(q0_sim), g(q0_sim), g(q0_exp), g with the arm horizontal, eig M(q0_sim) of the generated file."""
    assert _mismatches(_quantities(models[name])[quantity], SECTION_4[name][quantity]) == []


def test_gaz_mass_matrix_matches_section_4(models: dict[str, RobotModel]) -> None:
    M = models["gaz"].mass_matrix(Q0_SIM)
    assert_allclose(M, M.T, rtol=0, atol=1e-15)
    assert _mismatches(M.ravel(), GAZ_M_Q0_SIM) == []


def _dh_gravity(q: np.ndarray) -> np.ndarray:
    """g(q) from the original Gaz table in DH frames (§2.2, §3.2): the gradient of the potential energy."""
    T = np.eye(4)
    T[2, 3] = DH_BASE_HEIGHT
    frames = [T]
    for (a, alpha, d), theta in zip(DH, q, strict=True):
        ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
        A = np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0, sa, ca, d], [0, 0, 0, 1]])
        frames.append(frames[-1] @ A)
    bodies = [*GAZ_DH_ORIGINAL, FLANGE_MASS]
    coms = [(m, (frames[min(i + 1, 7)] @ np.array([*c, 1.0]))[:3]) for i, (m, c) in enumerate(bodies)]
    g = np.zeros(7)
    for j in range(7):  # joint j+1 turns about z of DH frame j
        axis, origin = frames[j][:3, 2], frames[j][:3, 3]
        g[j] = sum(m * 9.81 * np.cross(axis, com - origin)[2] for m, com in coms[j:])
    return g


def test_gaz_centres_of_mass_are_the_original_dh_table_mapped(models: dict[str, RobotModel]) -> None:
    """Gravity straight from the original DH-frame table (no URDF) equals Pinocchio on the gaz file."""
    gaz = models["gaz"]
    for q in (Q0_SIM, Q0_EXP, Q_HORIZONTAL, *Q_RANDOM):
        assert_allclose(gaz.gravity(q), _dh_gravity(q), rtol=0, atol=1e-12)
    links = rm.link_inertials("gaz")
    assert [links[link].mass for link in rm.LINKS[1:]] == [m for m, _ in GAZ_DH_ORIGINAL]
    assert links["lwr_link_4"].inertia == GAZ_DH_LINK4_TENSOR  # DH frame 4 = URDF frame 4


def test_isir_is_model_c(models: dict[str, RobotModel]) -> None:
    """[I]'s inertials with [I]'s joint offsets (§4's model C) and re-expressed on §2.1's are one robot."""
    source = _pin(rm.urdf_text("isir", source_frames=True))
    placements = source.pinocchio_model.jointPlacements
    assert [placements[i].translation[2] for i in range(1, 8)] == pytest.approx(rm.ISIR.frame_offsets, abs=1e-15)
    ours = models["isir"]
    assert ours.pinocchio_model.jointPlacements[1].translation[2] == pytest.approx(0.11, abs=1e-15)
    for q in (Q0_SIM, Q0_EXP, Q_HORIZONTAL, *Q_RANDOM):
        assert_allclose(ours.mass_matrix(q), source.mass_matrix(q), rtol=0, atol=1e-13)
        assert_allclose(ours.gravity(q), source.gravity(q), rtol=0, atol=1e-12)
        for a, b in zip(ours.frame_pose(q), source.frame_pose(q), strict=True):
            assert_allclose(a, b, rtol=0, atol=1e-14)
    # The check is not vacuous: the table's centres of mass pasted unmoved into §2.1's frames make another
    # robot (links 3 and 5; link 1's shift is along the fixed joint-1 axis and changes nothing).
    pasted = pin.buildModelFromXML(rm.urdf_text("isir"))
    for i in (3, 5):
        tabulated, moved = rm.ISIR.links[rm.LINKS[i]].com[2], rm.link_inertials("isir")[rm.LINKS[i]].com[2]
        assert tabulated - moved == pytest.approx(0.0085, abs=1e-15)
        body = pasted.inertias[i]
        pasted.inertias[i] = pin.Inertia(body.mass, body.lever + np.array([0.0, 0.0, tabulated - moved]), body.inertia)
    g_pasted = RobotModel(pasted, "lwr_flange").gravity(Q0_SIM)
    assert np.abs(g_pasted - ours.gravity(Q0_SIM)).max() > 0.05


# ------------------------------------------------------------------------------------------- PyBullet
@pytest.mark.parametrize("name", rm.MODELS)
def test_pybullet_loads_the_set_and_agrees_with_pinocchio(name: str) -> None:
    """LwrWorld loads the file with every tensor intact (PyBullet zeroes invalid ones) and matches Pinocchio."""
    links = rm.link_inertials(name)
    with LwrWorld(SimConfig(urdf_path=str(rm.model_urdf_path(name)))) as world:
        c, body = world.client, world.robot
        for j in range(7):
            mass, _, principal = p.getDynamicsInfo(body, j, physicsClientId=c)[:3]
            inertial = links[rm.LINKS[j + 1]]
            ixx, iyy, izz, ixy, ixz, iyz = inertial.inertia
            tensor = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
            assert mass == pytest.approx(inertial.mass, rel=1e-12)
            assert_allclose(np.sort(principal), np.linalg.eigvalsh(tensor), rtol=1e-9, atol=0)
        M_pb = np.array(p.calculateMassMatrix(body, Q0_SIM.tolist(), physicsClientId=c))
        M_pin = world.model.mass_matrix(Q0_SIM)
        assert np.linalg.norm(M_pb - M_pin) <= 1e-8 * np.linalg.norm(M_pin)
        zeros = [0.0] * 7
        g_pb = np.array(p.calculateInverseDynamics(body, Q0_SIM.tolist(), zeros, zeros, physicsClientId=c))
        assert np.linalg.norm(g_pb - world.model.gravity(Q0_SIM)) <= 1e-8 * np.linalg.norm(g_pb)


# ------------------------------------------------------------------------------------------- another arm's names
def test_renamed_urdf_with_a_tool(tmp_path: Path, models: dict[str, RobotModel]) -> None:
    """No LWR name is left; the tool tip is 0.1 m along the flange's z; the dynamics are the LWR's plus the tool's
    (0.1 kg at 0.05 m: its gravity torque, from Pinocchio, and PyBullet agrees on the whole arm)."""
    path = tmp_path / "arm.urdf"
    path.write_text(rm.renamed_urdf_text(), encoding="utf-8")
    arm = RobotModel.from_urdf(path, ee_frame="arm_tool_tip")
    lwr = models["gaz"]
    assert arm.joint_names == tuple(f"arm_joint_{i}" for i in range(1, 8))
    assert arm.base_frame == "arm_link_0"
    assert not [name for name in arm.frame_names() if "lwr" in name]
    assert "arm_tool0" in arm.frame_names()
    rotation, flange = lwr.frame_pose(Q0_SIM)
    tip_rotation, tip = arm.frame_pose(Q0_SIM)
    assert_allclose(tip, flange + 0.1 * rotation[:, 2], atol=1e-12)
    assert_allclose(tip_rotation, rotation, atol=1e-12)
    # The tool's weight at its centre of mass, half-way to the tip, and the tip frame's 1e-6 kg (as the flange's).
    centre = lwr.jacobian(Q0_SIM)[:3] + 0.05 * np.cross(lwr.jacobian(Q0_SIM)[3:].T, rotation[:, 2]).T
    tool_gravity = centre.T @ np.array([0.0, 0.0, 0.1 * 9.81]) + arm.jacobian(Q0_SIM)[:3].T @ [0.0, 0.0, 1e-6 * 9.81]
    assert_allclose(arm.gravity(Q0_SIM), lwr.gravity(Q0_SIM) + tool_gravity, atol=1e-9)
    assert np.abs(tool_gravity).max() > 0.05
    with LwrWorld(SimConfig(urdf_path=str(path), ee_frame="arm_tool_tip")) as world:
        assert world.joint_names == arm.joint_names
        zeros = [0.0] * 7
        g_pb = np.array(
            p.calculateInverseDynamics(world.robot, Q0_SIM.tolist(), zeros, zeros, physicsClientId=world.client)
        )
        assert np.linalg.norm(g_pb - arm.gravity(Q0_SIM)) <= 1e-8 * np.linalg.norm(g_pb)
