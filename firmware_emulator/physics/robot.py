"""RobuROC6 as a URDF, written from the parameter file.

Three chassis boxes; middle is the base.  Between neighbours a roll joint (x) then a pitch
joint (y) through a small yoke link, at half the axle spacing.  Each module carries a left
(+y) and right (-y) wheel on a continuous joint about +y, so positive wheel speed drives
forward.  Pitch sign: positive front pitch lowers the front module's nose; the hydraulic
coupling keeps rear pitch = -front pitch (symmetric about the middle module).
"""

from __future__ import annotations

from roburoc_driver.model.params import Params

WHEEL_LINKS = ("wheel_FL", "wheel_FR", "wheel_ML", "wheel_MR", "wheel_RL", "wheel_RR")


def _inertial(mass: float, ixx: float, iyy: float, izz: float, xyz: str = "0 0 0") -> str:
    return (
        f'<inertial><origin xyz="{xyz}"/><mass value="{mass}"/>'
        f'<inertia ixx="{ixx}" iyy="{iyy}" izz="{izz}" ixy="0" ixz="0" iyz="0"/></inertial>'
    )


def _box_link(name: str, p: Params, x: float) -> str:
    g, m = p.geometry, p.mass
    size = f"{g.module_length} {g.module_width} {g.module_height}"
    geo = f'<origin xyz="{x} 0 0"/><geometry><box size="{size}"/></geometry>'
    ixx, iyy, izz = m.module_inertia
    return (
        f'<link name="{name}">{_inertial(m.module, ixx, iyy, izz, f"{x} 0 0")}'
        f"<visual>{geo}</visual><collision>{geo}</collision></link>"
    )


def _wheel(name: str, parent: str, p: Params, x: float, left: bool) -> str:
    g, m = p.geometry, p.mass
    y = g.track / 2 if left else -g.track / 2
    r, w = g.wheel_radius, g.wheel_width
    # The about-axle inertia includes the reflected rotor, which a solid cylinder cannot
    # carry; raise the side inertia just enough for a physical tensor (iyy <= ixx + izz).
    i_side = max(m.wheel * (3 * r * r + w * w) / 12, 0.51 * m.wheel_inertia)
    geo = (
        f'<origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>'
        f'<geometry><cylinder radius="{r}" length="{w}"/></geometry>'
    )
    # Collision as a sphere of the wheel radius: one well-defined contact point per wheel
    # (a cylinder's line contact makes Bullet's contact forces jump step to step).
    col = f'<geometry><sphere radius="{r}"/></geometry>'
    return (
        f'<link name="{name}">{_inertial(m.wheel, i_side, m.wheel_inertia, i_side)}'
        f"<visual>{geo}</visual><collision>{col}</collision></link>"
        f'<joint name="j_{name}" type="continuous"><parent link="{parent}"/><child link="{name}"/>'
        f'<origin xyz="{x} {y} {g.axle_height}"/><axis xyz="0 1 0"/></joint>'
    )


def robot_urdf(p: Params) -> str:
    g, j = p.geometry, p.joints
    a = g.axle_spacing / 2
    parts = ['<?xml version="1.0"?><robot name="roburoc6">', _box_link("middle", p, 0.0)]
    for side, sign in (("front", 1.0), ("rear", -1.0)):
        yoke = f"{side}_yoke"
        module = f"{side}_module"
        parts.append(f'<link name="{yoke}">{_inertial(p.mass.joint_link, 0.01, 0.01, 0.01)}</link>')
        parts.append(
            f'<joint name="{side}_roll" type="revolute"><parent link="middle"/>'
            f'<child link="{yoke}"/>'
            f'<origin xyz="{sign * a} 0 0"/><axis xyz="1 0 0"/>'
            f'<limit lower="{-j.roll_limit}" upper="{j.roll_limit}" effort="0" velocity="10"/>'
            "</joint>"
        )
        parts.append(_box_link(module, p, sign * a))
        parts.append(
            f'<joint name="{side}_pitch" type="revolute"><parent link="{yoke}"/>'
            f'<child link="{module}"/>'
            f'<origin xyz="0 0 0"/><axis xyz="0 1 0"/>'
            f'<limit lower="{-j.pitch_limit}" upper="{j.pitch_limit}" effort="0" velocity="10"/>'
            "</joint>"
        )
        # Bumper plate beyond the wheels and above the highest climbable step: it touches
        # walls and tall obstacles, never the steps the robot is meant to climb.
        # Its lower edge (params Geometry.bumper_cap) caps the clearance.
        bx = sign * (a + g.wheel_radius + g.bumper_lead)
        size = f"0.02 {g.track} {g.bumper_plate_height}"
        geo = f'<origin xyz="0 0 0"/><geometry><box size="{size}"/></geometry>'
        bz = g.axle_height + g.bumper_centre_height
        parts.append(
            f'<link name="{side}_bumper">{_inertial(0.5, 0.002, 0.002, 0.002)}'
            f"<visual>{geo}</visual><collision>{geo}</collision></link>"
            f'<joint name="{side}_bumper_mount" type="fixed"><parent link="{module}"/>'
            f'<child link="{side}_bumper"/><origin xyz="{bx} 0 {bz}"/></joint>'
        )
        tag = "F" if side == "front" else "R"
        parts.append(_wheel(f"wheel_{tag}L", module, p, sign * a, True))
        parts.append(_wheel(f"wheel_{tag}R", module, p, sign * a, False))
    parts.append(_wheel("wheel_ML", "middle", p, 0.0, True))
    parts.append(_wheel("wheel_MR", "middle", p, 0.0, False))
    parts.append("</robot>")
    return "".join(parts)
