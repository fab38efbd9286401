"""`wmrgen import urdf` (wmrgen/urdf_import.py) on the URDFs in tests/urdf/, against rigid-body
statics and inertia transforms worked out by hand in this file.

Nothing expected here comes from the importer: the numbers are read from the URDF files
with xml.etree by element name (the joints' origins, the links' inertials), the bodies'
positions are the chains of those origins written out below, and the loads are force and
moment balances.  The imported model files are derived into a folder of the test's own
(`wmrgen derive`), and the generated models (through the public API) must give them.

- tests/urdf/diff_drive.urdf, TurtleBot class: base_footprint (the root, on the ground) ->
  base_link 0.010 m up; two wheels at y = +-0.144 (the left one named wheel_left_joint), a
  ball castor behind, a battery to the left (so the left wheel carries more: a left/right
  swap shows), a lidar and a massless camera frame.  The wheel frames are rolled by -1.5708
  about x, so the axle is the wheel's own z axis (spin inertia izz, yaw inertia iyy, distinct
  from ixx and from each other: an inertia read about the wrong axis shows).
- tests/urdf/skid_steer.urdf, Husky class: base_link (root) with four wheels at x = +-a,
  y = +-b, the chassis' mass centre off the centreline, a top plate; wheel axis y (spin iyy,
  yaw izz); four contacts, so the loads follow the equal-stiffness rule.
"""

from __future__ import annotations

import itertools
import math
import subprocess
import sys
import tomllib
import xml.etree.ElementTree as ET

import numpy as np
import pytest

import wmrgen
from wmrgen.base.errors import UrdfImportError
from wmrgen.urdf_import import import_urdf

from .conftest import ROOT
from .witness import mujoco_urdf

URDF = ROOT / "tests" / "urdf"
DIFF, SKID = URDF / "diff_drive.urdf", URDF / "skid_steer.urdf"


# ---- the URDFs' numbers, read by element name -------------------------------------------
def _tree(path):
    return ET.parse(path).getroot()


def _xyz(el) -> np.ndarray:
    return np.array([float(c) for c in el.get("xyz", "0 0 0").split()])


def joint_xyz(root, name) -> np.ndarray:
    return _xyz(root.find(f"joint[@name='{name}']/origin"))


def joint_rpy(root, name) -> np.ndarray:
    return np.array([float(c) for c in root.find(f"joint[@name='{name}']/origin").get("rpy").split()])


def mass(root, link) -> float:
    return float(root.find(f"link[@name='{link}']/inertial/mass").get("value"))


def com(root, link) -> np.ndarray:
    return _xyz(root.find(f"link[@name='{link}']/inertial/origin"))


def inertia(root, link, key) -> float:
    return float(root.find(f"link[@name='{link}']/inertial/inertia").get(key))


def radius(root, link) -> float:
    return float(root.find(f"link[@name='{link}']/collision/geometry/*").get("radius"))


def diff_hand() -> dict:
    """The TurtleBot-class robot by hand, in base_footprint's frame (ground at z = 0)."""
    u = _tree(DIFF)
    base = joint_xyz(u, "base_joint")                      # base_link's origin
    r = radius(u, "wheel_left_link")
    wheel_l, wheel_r = base + joint_xyz(u, "wheel_left_joint"), base + joint_xyz(u, "wheel_right_joint")
    assert wheel_l[2] - r == pytest.approx(0.0, abs=1e-12)  # the wheels stand on z = 0
    castor = base + joint_xyz(u, "caster_back_joint")
    bodies = [  # (mass, position): every link with a mass
        (mass(u, "base_link"), base + com(u, "base_link")),
        (mass(u, "wheel_left_link"), wheel_l), (mass(u, "wheel_right_link"), wheel_r),
        (mass(u, "caster_back_link"), castor),
        (mass(u, "battery_link"), base + joint_xyz(u, "battery_joint")),
        (mass(u, "base_scan"), base + joint_xyz(u, "scan_joint")),
    ]
    M = sum(m for m, _ in bodies)
    G = sum(m * p for m, p in bodies) / M
    W = M * 9.81
    # three contacts: right, left, castor (x, y) on the ground; vertical force, roll, pitch
    xy = np.array([[wheel_r[0], wheel_r[1]], [wheel_l[0], wheel_l[1]], [castor[0], castor[1]]])
    A = np.vstack([np.ones(3), xy[:, 1], xy[:, 0]])
    N = np.linalg.solve(A, W * np.array([1.0, G[1], G[0]]))
    # inertias: the wheel frame rolled by theta about x: the body y axis is (0, cos, -sin) in it
    th = joint_rpy(u, "wheel_left_joint")[0]
    ixx, iyy, izz = (inertia(u, "wheel_left_link", k) for k in ("ixx", "iyy", "izz"))
    spin = math.cos(th) ** 2 * iyy + math.sin(th) ** 2 * izz
    yaw = math.sin(th) ** 2 * iyy + math.cos(th) ** 2 * izz
    # the chassis' inertial pitched by p about y: the body z axis is (-sin p, 0, cos p) in it
    p = float(u.find("link[@name='base_link']/inertial/origin").get("rpy").split()[1])
    I_p = math.sin(p) ** 2 * inertia(u, "base_link", "ixx") + math.cos(p) ** 2 * inertia(u, "base_link", "izz")
    return dict(N_r=N[0], N_l=N[1], N_c=N[2], W=W, M=M, r=r, spin=spin, yaw=yaw, I_p=I_p,
                wrong=(ixx, iyy), b=wheel_l[1], castor_x=castor[0])


def skid_hand() -> dict:
    """The Husky-class robot by hand, in base_link's frame; the ground is at the wheels' bottom."""
    u = _tree(SKID)
    r = radius(u, "front_left_wheel_link")
    names = ("front_right_wheel", "front_left_wheel", "rear_right_wheel", "rear_left_wheel")
    wheels = {n: joint_xyz(u, n) for n in names}
    ground = wheels["front_left_wheel"][2] - r
    a, b = wheels["front_left_wheel"][0], wheels["front_left_wheel"][1]
    bodies = [(mass(u, "base_link"), com(u, "base_link")), (mass(u, "top_plate_link"), joint_xyz(u, "top_plate_joint"))]
    bodies += [(mass(u, f"{n}_link"), wheels[n]) for n in names]
    M = sum(m for m, _ in bodies)
    G = sum(m * p for m, p in bodies) / M
    W = M * 9.81
    # equal stiffness on a rectangle x = +-a, y = +-b: N_j = W/4 + W y_G y_j / (4 b^2) + W x_G x_j / (4 a^2)
    # (the least-squares loads: a rigid body on four equal springs, A A^T diagonal)
    N = {n: W / 4 + W * G[1] * p[1] / (4 * b * b) + W * G[0] * p[0] / (4 * a * a) for n, p in wheels.items()}
    spin = inertia(u, "front_left_wheel_link", "iyy")
    return dict(N=N, W=W, M=M, r=r, spin=spin, yaw=inertia(u, "front_left_wheel_link", "izz"),
                wrong=inertia(u, "front_left_wheel_link", "ixx"), ground=ground, G=G, a=a, b=b,
                I_p=inertia(u, "base_link", "izz"))


# ---- the imported model files, derived ----------------------------------------------------
def wmrgen_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "wmrgen.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=1800, cwd=cwd)


@pytest.fixture(scope="module")
def derived(tmp_path_factory):
    folder = tmp_path_factory.mktemp("urdf")
    files = []
    for urdf in (DIFF, SKID):
        out = folder / f"{urdf.stem}.toml"
        proc = wmrgen_cli("import", "urdf", urdf, "--out", out)
        assert proc.returncode == 0, proc.stderr
        files.append(out)
    proc = wmrgen_cli("derive", "--model", files[0], "--model", files[1], "--out", folder / "out", "--jobs", "2",
                      "--quiet")
    assert proc.returncode == 0, proc.stderr
    return {"diff": wmrgen.Model(str(folder / "out" / "tb_class")),
            "skid": wmrgen.Model(str(folder / "out" / "husky_class")),
            "files": dict(diff=tomllib.loads(files[0].read_text()), skid=tomllib.loads(files[1].read_text()))}


def _loads_at_rest(model) -> dict[str, float]:
    """The normal loads at rest (no torque, level ground), by contact name (wheels, then castors);
    also checks that the robot at rest does not accelerate."""
    x = np.zeros(len(model.state_labels))
    u = np.zeros(len(model.input_labels))
    xdot = model.rhs("noslip", x, u)
    assert np.abs(xdot).max() < 1e-12, f"at rest, it accelerates: {xdot}"
    N = np.ravel(model.outputs("noslip", x, u)["normal_load"])
    wheels = [s[len("theta_"):] for s in model.state_labels if s.startswith("theta_")]
    castors = [c["name"] for c in model.manifest["model"]["structure"].get("castors", [])]
    assert len(N) == len(wheels) + len(castors)
    return dict(zip(wheels + castors, N))


def _default(model, name) -> float:
    return {i.symbol: i.value for i in model.info}[name]


@pytest.mark.slow
def test_diff_drive_static_loads_match_the_hand_statics(derived):
    """Left and right wheel and the castor carry the hand's loads: a swapped axle (the left
    wheel's joint mapped to y < 0) or a castor left out would fail here."""
    h = diff_hand()
    N = _loads_at_rest(derived["diff"])
    assert set(N) == {"wheel_right", "wheel_left", "caster_back"}, N
    assert N["wheel_left"] == pytest.approx(h["N_l"], rel=1e-9)
    assert N["wheel_right"] == pytest.approx(h["N_r"], rel=1e-9)
    assert N["caster_back"] == pytest.approx(h["N_c"], rel=1e-9)
    # the test can tell the two sides and the castor apart: the battery loads the left wheel
    assert h["N_l"] - h["N_r"] > 1.0 and h["N_c"] > 1.0
    assert sum(N.values()) == pytest.approx(h["W"], rel=1e-12)


@pytest.mark.slow
def test_diff_drive_inertias_are_read_about_the_right_axes(derived):
    """The wheel's spin inertia is about the axle (its own z axis, rolled onto the body y), its
    yaw inertia about the vertical (its y axis); the chassis' yaw inertia is izz pitched by the
    inertial's rpy."""
    h, m = diff_hand(), derived["diff"]
    spec = derived["files"]["diff"]
    for w in spec["wheels"]:
        assert _default(m, w["spin_inertia"]) == pytest.approx(h["spin"], rel=1e-9)
        assert _default(m, w["yaw_inertia"]) == pytest.approx(h["yaw"], rel=1e-9)
        assert _default(m, w["radius"]) == pytest.approx(h["r"], rel=1e-12)
    # the hand's values differ from the ones a wrong axis gives
    assert min(abs(h["spin"] - v) for v in h["wrong"]) > 0.1 * h["spin"]
    assert abs(h["yaw"] - h["spin"]) > 0.1 * h["spin"]
    assert _default(m, spec["platform"]["yaw_inertia"]) == pytest.approx(h["I_p"], rel=1e-9)


@pytest.mark.slow
def test_skid_steer_static_loads_match_the_equal_stiffness_statics(derived):
    h = skid_hand()
    N = _loads_at_rest(derived["skid"])
    assert set(N) == set(h["N"]), N
    for name, expected in h["N"].items():
        assert N[name] == pytest.approx(expected, rel=1e-9), name
    # the chassis sits right of the centreline and (with the plate) ahead: the loads differ by side and axle
    assert N["front_right_wheel"] - N["front_left_wheel"] > 5.0
    assert derived["skid"].input_labels == ("T_right", "T_left")


@pytest.mark.slow
def test_skid_steer_accelerates_with_the_spin_inertia_about_the_axle(derived):
    """From rest, both sides' torque T (shared by the side's two wheels): the platform cannot yaw
    (both axles' lateral slip held at zero), so per wheel I_w a / r = T_i - r F_i and
    M a = sum F_i: a = (2 T / r) / (M + 4 I_w / r^2) with I_w about the axle (iyy), not ixx."""
    h, m = skid_hand(), derived["skid"]
    T = 6.0
    x = np.zeros(len(m.state_labels))
    xdot = m.rhs("noslip", x, np.array([T, T]))
    a = xdot[m.state_labels.index("xdot_c")]
    expected = (2 * T / h["r"]) / (h["M"] + 4 * h["spin"] / h["r"] ** 2)
    wrong = (2 * T / h["r"]) / (h["M"] + 4 * h["wrong"] / h["r"] ** 2)
    assert a == pytest.approx(expected, rel=1e-9)
    assert abs(expected - wrong) > 1e-3 * expected
    assert abs(xdot[m.state_labels.index("phidot")]) < 1e-12


# ---- the MuJoCo witness on the same URDF files (tests/witness/mujoco_urdf.py) ---------------------
DIFF_CONTACTS = ["wheel_right_link", "wheel_left_link", "caster_back_link"]
SKID_WHEELS = ("front_right_wheel", "front_left_wheel", "rear_right_wheel", "rear_left_wheel")


@pytest.mark.slow
def test_mujoco_reading_the_same_urdf_gives_the_castor_load_and_the_sides(derived):
    """MuJoCo's wheels are the URDF's cylinders: each touches the ground along a line (two rim
    points 0.018 m apart), so it can carry a little roll moment of its own, which the model's
    point contact cannot; the left/right split can differ by at most the moment the widths
    carry, (w/2) (N_r + N_l) / (2 b).  The castor's load follows from the pitch balance about
    the axle line, which the widths do not touch: it agrees closely."""
    mj = mujoco_urdf.rest_loads(DIFF, DIFF_CONTACTS, root_height=0.0, timeconst=0.002)
    N = _loads_at_rest(derived["diff"])
    assert mj["caster_back_link"] == pytest.approx(N["caster_back"], rel=1e-4)
    width = float(_tree(DIFF).find("link[@name='wheel_left_link']/collision/geometry/cylinder").get("length"))
    bound = width / 2 * (N["wheel_right"] + N["wheel_left"]) / (2 * diff_hand()["b"])
    for link, name in (("wheel_right_link", "wheel_right"), ("wheel_left_link", "wheel_left")):
        assert abs(mj[link] - N[name]) < bound, (link, mj[link], N[name], bound)
    # a swapped axle would be off by the whole left/right difference, far beyond the bound
    assert N["wheel_left"] - N["wheel_right"] > 2 * bound
    assert sum(mj.values()) == pytest.approx(sum(N.values()), rel=1e-6)


@pytest.mark.slow
def test_mujoco_reading_the_same_urdf_agrees_on_a_straight_run_in_the_stiff_limit(derived):
    """Both sides' torque T from rest for 0.5 s (each wheel T / 2), friction 0.7: the imported
    model (rolling, no slip) and MuJoCo on the URDF with stiffer and stiffer contacts.  The
    distance converges to the model's (first order in the contact time constant); the robot
    with the spin inertia read about x instead of the axle would travel 6 mm further."""
    T, t_end = 6.0, 0.5
    sim = wmrgen.Simulator(derived["skid"], wmrgen.Options(dt_output=0.01, rtol=1e-10, atol=1e-12))
    res = sim.run(torques=wmrgen.Constant(T, T), t_end=t_end)
    assert set(res.mode) == {"noslip"}
    x_model = res.final_pose()["x"]
    h = skid_hand()
    diffs = []
    for tc in (0.004, 0.002, 0.001):
        o = mujoco_urdf.straight_run(SKID, [f"{w}_link" for w in SKID_WHEELS], -h["ground"],
                                     dict.fromkeys(SKID_WHEELS, T / 2), t_end, mu=0.7, timeconst=tc)
        assert abs(o["heading"]) < 1e-4 and abs(o["y"]) < 1e-4, o
        diffs.append(abs(o["x"] - x_model))
    assert all(b < 0.7 * a for a, b in itertools.pairwise(diffs)), diffs
    assert diffs[-1] < 5e-5, diffs  # m, of about 0.14 m travelled
    a_wrong = (2 * T / h["r"]) / (h["M"] + 4 * h["wrong"] / h["r"] ** 2)
    assert abs(0.5 * a_wrong * t_end**2 - x_model) > 30 * diffs[-1]


# ---- the model file itself (no derivation) --------------------------------------------------
def test_every_number_is_a_parameter_with_unit_and_source(tmp_path):
    for urdf in (DIFF, SKID):
        data = tomllib.loads(import_urdf(urdf))
        for name, p in data["parameters"].items():
            assert {"value", "unit", "meaning", "source"} <= set(p), name
            assert p["source"].startswith(("URDF ", "NOT IN URDF")), (name, p["source"])
    text = import_urdf(DIFF)
    assert 'source = "URDF link base_link/inertial/mass"' in text


def test_the_platform_payloads_and_castor_of_the_diff_drive():
    """base_footprint has no mass: the platform is base_link; the massless camera frame is left
    out; the battery, the lidar and the castor's own mass are payloads at their 3-D mass centres."""
    data = tomllib.loads(import_urdf(DIFF))
    p = {k: v["value"] for k, v in data["parameters"].items()}
    u = _tree(DIFF)
    assert p[data["platform"]["mass"]] == mass(u, "base_link")
    pay = {pl["name"]: [p[c] for c in pl["com"]] for pl in data["payloads"]}
    assert set(pay) == {"battery_link", "base_scan", "caster_back_link"}
    base = joint_xyz(u, "base_joint")
    assert pay["battery_link"] == pytest.approx(base + joint_xyz(u, "battery_joint"))
    assert pay["base_scan"] == pytest.approx(base + joint_xyz(u, "scan_joint"))
    [castor] = data["castors"]
    assert p[castor["x"]] == pytest.approx(diff_hand()["castor_x"]) and p[castor["y"]] == 0.0
    # one axle at x = 0, the right wheel first (the torque laws give right, left)
    assert [w["name"] for w in data["wheels"]] == ["wheel_right", "wheel_left"]


def test_wheels_of_one_axle_are_right_then_left_whatever_rounds_their_x(tmp_path):
    """Two wheels of one axle whose x differs by far less than the grouping tolerance (rounding, a
    CAD offset) are one axle, right first: the left wheel a micrometre ahead must not come first."""
    old = '<origin xyz="0 0.144 0.023" rpy="-1.5708 0 0"/>'
    assert old in DIFF_TEXT
    path = tmp_path / "ahead.urdf"
    path.write_text(DIFF_TEXT.replace(old, '<origin xyz="0.000001 0.144 0.023" rpy="-1.5708 0 0"/>'), encoding="utf-8")
    data = tomllib.loads(import_urdf(path))
    assert [w["name"] for w in data["wheels"]] == ["wheel_right", "wheel_left"]
    assert len(data["axles"]) == 1


def test_the_skid_steer_shares_one_drive_per_side_unless_asked():
    data = tomllib.loads(import_urdf(SKID))
    assert {d["name"]: d["wheels"] for d in data["drives"]} == {
        "right": ["front_right_wheel", "rear_right_wheel"], "left": ["front_left_wheel", "rear_left_wheel"]}
    assert data["assumptions"]["indeterminate_loads"] == "equal_stiffness"
    h = skid_hand()
    p = {k: v["value"] for k, v in data["parameters"].items()}
    # the height of the chassis' mass centre above the wheels' bottom (base_link is not on the ground)
    assert p[data["platform"]["com"][2]] == pytest.approx(com(_tree(SKID), "base_link")[2] - h["ground"])
    assert "drives" not in tomllib.loads(import_urdf(SKID, shared_side_drives=False))


def test_the_import_needs_no_sympy():
    code = ("import sys; from wmrgen.urdf_import import import_urdf; "
            f"import_urdf({str(DIFF)!r}); import_urdf({str(SKID)!r}); "
            "assert 'sympy' not in sys.modules, 'sympy was imported'")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr


# ---- what cannot be mapped: one line naming the joint or link --------------------------------
DIFF_TEXT = DIFF.read_text(encoding="utf-8")
SKID_TEXT = SKID.read_text(encoding="utf-8")
LEFT_CYLINDER = '<geometry><cylinder length="0.018" radius="0.033"/></geometry>'


def _in_link(text: str, link: str, old: str, new: str) -> str:
    """Replace `old` within one link's element only."""
    start = text.index(f'<link name="{link}">')
    end = text.index("</link>", start)
    assert old in text[start:end]
    return text[:start] + text[start:end].replace(old, new) + text[end:]


STEERED = SKID_TEXT.replace(
    '<joint name="front_left_wheel" type="continuous">\n    <parent link="base_link"/>',
    '<joint name="front_left_steer" type="revolute">\n    <parent link="base_link"/>\n'
    '    <child link="front_left_knuckle"/>\n    <origin xyz="0.256 0.2854 0.03282"/>\n    <axis xyz="0 0 1"/>\n'
    '    <limit effort="10" velocity="1" lower="-0.5" upper="0.5"/>\n  </joint>\n'
    '  <link name="front_left_knuckle"/>\n'
    '  <joint name="front_left_wheel" type="continuous">\n    <parent link="front_left_knuckle"/>').replace(
    '<origin xyz="0.256 0.2854 0.03282" rpy="0 0 0"/>\n    <axis xyz="0 1 0"/>', '<origin xyz="0 0 0"/>\n'
    '    <axis xyz="0 1 0"/>')

BAD = {
    "mesh-only wheel": (_in_link(DIFF_TEXT, "wheel_left_link", LEFT_CYLINDER,
                                    '<geometry><mesh filename="package://tb/meshes/wheel.stl"/></geometry>'),
                        ["wheel_left_joint", "wheel_left_link", "mesh"]),
    "prismatic joint": (DIFF_TEXT.replace('<joint name="battery_joint" type="fixed">',
                                          '<joint name="battery_joint" type="prismatic">\n    <axis xyz="0 0 1"/>\n'
                                          '    <limit effort="1" velocity="1" lower="0" upper="0.01"/>'),
                        ["battery_joint", "prismatic"]),
    "wheel axis along x": (SKID_TEXT.replace('0.256 -0.2854 0.03282" rpy="0 0 0"/>\n    <axis xyz="0 1 0"/>',
                                             '0.256 -0.2854 0.03282" rpy="0 0 0"/>\n    <axis xyz="1 0 0"/>'),
                           ["front_right_wheel", "not along the body y axis"]),
    "steered wheel": (STEERED, ["front_left_wheel", "front_left_steer", "steered"]),
    # the castor's sphere taken away: the robot stands on its two wheels, and is refused
    "no castor": (_in_link(DIFF_TEXT, "caster_back_link", '<geometry><sphere radius="0.010"/></geometry>',
                           '<geometry><box size="0.02 0.02 0.02"/></geometry>'),
                  ["refused by the model-file checks", "no castor found"]),
    "wheel mass off its mid-plane": (_in_link(DIFF_TEXT, "wheel_right_link", '<origin xyz="0 0 0" rpy="0 0 0"/>\n'
                                              '      <mass', '<origin xyz="0 0 0.004" rpy="0 0 0"/>\n      <mass'),
                                     ["wheel_right_link", "mid-plane"]),
    "zero wheel axis": (DIFF_TEXT.replace('<origin xyz="0 0.144 0.023" rpy="-1.5708 0 0"/>\n    <axis xyz="0 0 1"/>',
                                          '<origin xyz="0 0.144 0.023" rpy="-1.5708 0 0"/>\n    <axis xyz="0 0 0"/>'),
                        ["wheel_left_joint", "not a direction"]),
    "wheel off the ground": (SKID_TEXT.replace('<origin xyz="-0.256 0.2854 0.03282" rpy="0 0 0"/>',
                                               '<origin xyz="-0.256 0.2854 0.04282" rpy="0 0 0"/>'),
                             ["rear_left_wheel", "ground"]),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_what_cannot_be_mapped_is_one_line_naming_it(tmp_path, case):
    text, words = BAD[case]
    assert text not in (DIFF_TEXT, SKID_TEXT), "the edit did not apply"
    path = tmp_path / "robot.urdf"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(UrdfImportError) as err:
        import_urdf(path, tmp_path / "robot.toml")
    message = str(err.value)
    assert "\n" not in message
    for w in words:
        assert w in message, (w, message)
    assert not (tmp_path / "robot.toml").exists()


@pytest.mark.parametrize("case", ["mesh-only wheel", "prismatic joint"])
def test_the_cli_reports_it_in_one_line_with_exit_2(tmp_path, case):
    text, words = BAD[case]
    path = tmp_path / "robot.urdf"
    path.write_text(text, encoding="utf-8")
    proc = wmrgen_cli("import", "urdf", path, "--out", tmp_path / "robot.toml")
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in proc.stderr, proc.stderr
    assert all(w in lines[0] for w in words), lines[0]
    assert not (tmp_path / "robot.toml").exists()


def test_the_cli_never_overwrites_without_force(tmp_path):
    out = tmp_path / "robot.toml"
    out.write_text("# mine\n")
    proc = wmrgen_cli("import", "urdf", DIFF, "--out", out)
    assert proc.returncode == 2 and "--force" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert out.read_text() == "# mine\n"
    proc = wmrgen_cli("import", "urdf", DIFF, "--out", out, "--force")
    assert proc.returncode == 0, proc.stderr
    assert tomllib.loads(out.read_text())["model"]["name"] == "tb_class"
    assert [p.name for p in tmp_path.iterdir()] == ["robot.toml"]  # no temporary left


def test_an_unreadable_urdf_is_one_line(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(UrdfImportError, match="not a readable URDF") as err:
        import_urdf(bad)
    assert "\n" not in str(err.value)
    with pytest.raises(UrdfImportError, match="cannot read"):
        import_urdf(tmp_path / "absent.urdf")
    xacro = tmp_path / "robot.urdf.xacro"
    xacro.write_text(DIFF_TEXT.replace("<link name=\"base_footprint\"/>", '<xacro:include filename="wheels.xacro"/>\n'
                                       '  <link name="base_footprint"/>'))
    with pytest.raises(UrdfImportError, match="expand it to a URDF first"):
        import_urdf(xacro)
