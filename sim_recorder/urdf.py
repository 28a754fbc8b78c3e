"""A KUKA YouBot URDF from primitive shapes, with the dimensions of ``shared/youbot.md``.

Base velocity control via a planar joint chain: the mecanum base is not simulated wheel
by wheel; a fixed root ``base_footprint`` carries a prismatic joint along world x
(``base_x``), a prismatic joint along world y (``base_y``) and a continuous yaw joint
(``base_yaw``), so the base joint rates are the planar base velocity [m/s, m/s, rad/s]
in the world frame. The base body (0.58 x 0.38 x 0.14 m) and its four wheels (fixed
visual cylinders, r = 0.05 m, centres at x = +-0.228, y = +-0.158 m) ride on ``base_yaw``.

The arm sits at (0.143, 0, 0.046) m on ``base_link``; the five revolute joints use the
origins and axes of youbot.md. URDF zero is the *candle* pose (every link straight up),
which is (169, 65, -146, 102.5, 167.5) deg from the zero stops, so the URDF limits are
the zero-stop ranges minus those offsets:

=====  ======  ==================  =====================
joint  axis    zero-stop range     URDF limits [deg]
=====  ======  ==================  =====================
1      z       0 .. 338            -169 .. 169
2      -y      0 .. 155            -65 .. 90
3      y       -297 .. 0           -151 .. 146
4      -y      0 .. 205            -102.5 .. 102.5
5      z       0 .. 335            -167.5 .. 167.5
=====  ======  ==================  =====================

Home pose (:data:`HOME`): base at the origin, arm (0, -20, 20, -58, 0) deg. Links 2 and 3
lean forward 20 and 40 deg from vertical and the wrist points forward 8 deg below the
horizontal, so the camera looks forward along world +x, pitched 8 deg down, at about
0.52 m height. The 8 deg are chosen so that, with the target placed from s(0), the
paper's desired camera pose (``replay.stack.scene``: about 0.02 m above the home camera,
pitched 17 deg up) lies well inside the arm's reach (every arm joint > 15 deg from its
limits when servoed there).

The camera (``camera_link``) is fixed on the gripper (link 5), 0.04 m above the palm axis
and 0.09 m out; its frame is the paper's optical frame (z along the optical axis, x right,
y down in the image). Joint speed limits: pi/2 rad/s (arm), 0.8 m/s and 1.0 rad/s (base,
ours). Masses of arm links 0-5 from youbot.md; the base mass (20 kg) is ours.
"""

from __future__ import annotations

import math
from pathlib import Path

URDF_PATH = Path(__file__).with_name("urdf") / "youbot.urdf"
ROBOT_NAME = "youbot"
ARM_SPEED = math.pi / 2  # [rad/s]
BASE_SPEED = 0.8  # [m/s]
BASE_YAW_SPEED = 1.0  # [rad/s]

_D = math.radians
ARM_JOINTS = ("arm_joint_1", "arm_joint_2", "arm_joint_3", "arm_joint_4", "arm_joint_5")
BASE_JOINTS = ("base_x", "base_y", "base_yaw")
HOME: dict[str, float] = {
    "base_x": 0.0,
    "base_y": 0.0,
    "base_yaw": 0.0,
    "arm_joint_1": 0.0,
    "arm_joint_2": _D(-20.0),
    "arm_joint_3": _D(20.0),
    "arm_joint_4": _D(-58.0),
    "arm_joint_5": 0.0,
}
BASE_HEIGHT = 0.1  # base_link origin above the floor [m]

# name, origin xyz from parent [m], axis, URDF limits [deg], child mass [kg], link length [m]
_ARM: tuple[tuple[str, tuple[float, float, float], str, tuple[float, float], float, float], ...] = (
    ("arm_joint_1", (0.024, 0.0, 0.096), "0 0 1", (-169.0, 169.0), 2.412, 0.019),
    ("arm_joint_2", (0.033, 0.0, 0.019), "0 -1 0", (-65.0, 90.0), 1.155, 0.155),
    ("arm_joint_3", (0.0, 0.0, 0.155), "0 1 0", (-151.0, 146.0), 0.934, 0.135),
    ("arm_joint_4", (0.0, 0.0, 0.135), "0 -1 0", (-102.5, 102.5), 0.877, 0.130),
    ("arm_joint_5", (-0.002, 0.0, 0.130), "0 0 1", (-167.5, 167.5), 0.251, 0.04),
)
_ORANGE = "1.0 0.55 0.1 1"
_GREY = "0.25 0.25 0.25 1"
_BLACK = "0.05 0.05 0.05 1"


def _n(x: float) -> str:
    """A float as short, stable text."""
    s = f"{x:.6f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def _v(*xs: float) -> str:
    return " ".join(_n(x) for x in xs)


def _inertial(mass: float, ixx: float, iyy: float, izz: float, z: float = 0.0) -> str:
    return (
        f'    <inertial><origin xyz="0 0 {_n(z)}"/><mass value="{_n(mass)}"/>'
        f'<inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0" izz="{izz:.6g}"/>'
        "</inertial>\n"
    )


def _cyl_inertial(mass: float, r: float, length: float, z: float = 0.0) -> str:
    """Solid cylinder along z [kg, m]."""
    i_xy = mass * (3 * r * r + length * length) / 12.0
    return _inertial(mass, i_xy, i_xy, mass * r * r / 2.0, z)


def _visual(geom: str, rgba: str, xyz: tuple[float, ...] = (0, 0, 0),
            rpy: tuple[float, ...] = (0, 0, 0)) -> str:
    return (
        f'    <visual><origin xyz="{_v(*xyz)}" rpy="{_v(*rpy)}"/><geometry>{geom}</geometry>'
        f'<material name="c"><color rgba="{rgba}"/></material></visual>\n'
    )


def _box(x: float, y: float, z: float) -> str:
    return f'<box size="{_v(x, y, z)}"/>'


def _cyl(r: float, length: float) -> str:
    return f'<cylinder radius="{_n(r)}" length="{_n(length)}"/>'


def _link(name: str, body: str = "") -> str:
    return f'  <link name="{name}">\n{body}  </link>\n'


def _joint(name: str, kind: str, parent: str, child: str, xyz: tuple[float, ...],
           rpy: tuple[float, ...] = (0, 0, 0), axis: str = "", limit: str = "") -> str:
    extra = f'    <axis xyz="{axis}"/>\n' if axis else ""
    extra += f"    <limit {limit}/>\n" if limit else ""
    return (
        f'  <joint name="{name}" type="{kind}">\n    <parent link="{parent}"/>'
        f'<child link="{child}"/>\n    <origin xyz="{_v(*xyz)}" rpy="{_v(*rpy)}"/>\n{extra}'
        "  </joint>\n"
    )


def _base() -> str:
    """The planar joint chain, the base body and the wheels."""
    tiny = _inertial(0.01, 1e-5, 1e-5, 1e-5)
    lim_xy = f'lower="-50" upper="50" effort="500" velocity="{_n(BASE_SPEED)}"'
    out = _link("base_footprint", tiny)
    out += _joint("base_x", "prismatic", "base_footprint", "base_x_link", (0, 0, 0),
                  axis="1 0 0", limit=lim_xy)
    out += _link("base_x_link", tiny)
    out += _joint("base_y", "prismatic", "base_x_link", "base_y_link", (0, 0, 0),
                  axis="0 1 0", limit=lim_xy)
    out += _link("base_y_link", tiny)
    out += _joint("base_yaw", "continuous", "base_y_link", "base_link", (0, 0, BASE_HEIGHT),
                  axis="0 0 1", limit=f'effort="500" velocity="{_n(BASE_YAW_SPEED)}"')
    body = _inertial(20.0, 20.0 * (0.38**2 + 0.14**2) / 12, 20.0 * (0.58**2 + 0.14**2) / 12,
                     20.0 * (0.58**2 + 0.38**2) / 12, -0.024)
    out += _link("base_link", body + _visual(_box(0.58, 0.38, 0.14), _GREY, (0, 0, -0.024)))
    for tag, x, y in (("fl", 0.228, 0.158), ("fr", 0.228, -0.158),
                      ("bl", -0.228, 0.158), ("br", -0.228, -0.158)):
        wheel = _cyl_inertial(1.4, 0.05, 0.05) + _visual(
            _cyl(0.05, 0.05), _BLACK, rpy=(math.pi / 2, 0, 0))
        out += _joint(f"wheel_{tag}_joint", "fixed", "base_link", f"wheel_{tag}",
                      (x, y, -BASE_HEIGHT + 0.05))
        out += _link(f"wheel_{tag}", wheel)
    return out


def _arm() -> str:
    """Arm link 0 on the base, the five revolute joints and links 1-5."""
    out = _joint("arm_mount", "fixed", "base_link", "arm_link_0", (0.143, 0.0, 0.046))
    link0 = _cyl_inertial(0.845, 0.06, 0.096, 0.048)
    out += _link("arm_link_0", link0 + _visual(_cyl(0.06, 0.096), _ORANGE, (0, 0, 0.048)))
    parent = "arm_link_0"
    for i, (name, xyz, axis, (lo, hi), mass, length) in enumerate(_ARM, start=1):
        child = f"arm_link_{i}"
        limit = (f'lower="{_n(_D(lo))}" upper="{_n(_D(hi))}" effort="10" '
                 f'velocity="{_n(ARM_SPEED)}"')
        out += _joint(name, "revolute", parent, child, xyz, axis=axis, limit=limit)
        r = 0.035 if i < 5 else 0.03
        geom = _cyl(r, length) if i < 5 else _box(0.06, 0.08, length)
        body = _cyl_inertial(mass, r, length, length / 2) + _visual(
            geom, _ORANGE if i < 5 else _GREY, (0, 0, length / 2))
        out += _link(child, body)
        parent = child
    return out


def _gripper_and_camera() -> str:
    """Two fixed fingers on link 5 and the camera optical frame."""
    out = ""
    for tag, y in (("l", 0.02), ("r", -0.02)):
        finger = _inertial(0.01, 1e-6, 1e-6, 1e-6, 0.065) + _visual(
            _box(0.01, 0.01, 0.05), _BLACK, (0, 0, 0.065))
        out += _joint(f"finger_{tag}_joint", "fixed", "arm_link_5", f"finger_{tag}", (0, y, 0))
        out += _link(f"finger_{tag}", finger)
    # Optical frame in link 5: x_c = -y_5, y_c = x_5, z_c = z_5, i.e. Rz(-90 deg).
    out += _joint("camera_joint", "fixed", "arm_link_5", "camera_link", (-0.04, 0.0, 0.09),
                  rpy=(0.0, 0.0, -math.pi / 2))
    cam = _inertial(0.01, 1e-6, 1e-6, 1e-6) + _visual(
        _box(0.05, 0.03, 0.03), _BLACK, (0, 0, -0.02))
    out += _link("camera_link", cam)
    return out


def urdf_text() -> str:
    """The YouBot URDF as text (deterministic: the committed file must equal it)."""
    return (
        '<?xml version="1.0"?>\n'
        "<!-- Generated by sim_recorder/urdf.py (urdf_text); do not edit by hand. -->\n"
        f'<robot name="{ROBOT_NAME}">\n'
        + _base()
        + _arm()
        + _gripper_and_camera()
        + "</robot>\n"
    )


def write_urdf(path: str | Path = URDF_PATH) -> Path:
    """Write :func:`urdf_text` to ``path`` and return the path."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(urdf_text(), encoding="utf-8")
    return out
