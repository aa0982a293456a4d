"""Messages in the Foxglove SDK's well-known schemas (``foxglove.messages``, protobuf) for the
logs and the live view: pose, frame transforms, the scene, joint states, log lines."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from typing import Any

from foxglove import messages as fm

from roburoc_driver.logs.proto import sdk_schema

Vec = tuple[float, float, float]
POSE = sdk_schema(fm.PoseInFrame)
TRANSFORMS = sdk_schema(fm.FrameTransforms)
SCENE = sdk_schema(fm.SceneUpdate)
JOINTS = sdk_schema(fm.JointStates)
LOG = sdk_schema(fm.Log)
LEVELS = {"info": fm.LogLevel.Info, "warning": fm.LogLevel.Warning, "error": fm.LogLevel.Error}


def stamp(t_ns: int) -> fm.Timestamp:
    return fm.Timestamp(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000)


def quat(roll: float, pitch: float, yaw: float) -> fm.Quaternion:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return fm.Quaternion(
        x=sr * cp * cy - cr * sp * sy,
        y=cr * sp * cy + sr * cp * sy,
        z=cr * cp * sy - sr * sp * cy,
        w=cr * cp * cy + sr * sp * sy,
    )


def _v(p: Vec) -> fm.Vector3:
    return fm.Vector3(x=p[0], y=p[1], z=p[2])


def pose_in_frame(t_ns: int, frame: str, p: Vec, rpy: Vec) -> bytes:
    pose = fm.Pose(position=_v(p), orientation=quat(*rpy))
    return fm.PoseInFrame(timestamp=stamp(t_ns), frame_id=frame, pose=pose).encode()


def frame_transforms(t_ns: int, links: Iterable[tuple[str, str, Vec, Vec]]) -> bytes:
    """(parent, child, translation, roll-pitch-yaw) links as one FrameTransforms."""
    ts = stamp(t_ns)
    return fm.FrameTransforms(
        transforms=[
            fm.FrameTransform(
                timestamp=ts,
                parent_frame_id=parent,
                child_frame_id=child,
                translation=_v(p),
                rotation=quat(*rpy),
            )
            for parent, child, p, rpy in links
        ]
    ).encode()


def joint_states(
    t_ns: int, joints: Sequence[tuple[str, float | None, float | None, float]]
) -> bytes:
    """(name, position, velocity, effort) per joint."""
    return fm.JointStates(
        timestamp=stamp(t_ns),
        joints=[fm.JointState(name=n, position=p, velocity=v, effort=e) for n, p, v, e in joints],
    ).encode()


def log_line(t_ns: int, level: str, name: str, text: str) -> bytes:
    return fm.Log(
        timestamp=stamp(t_ns), level=LEVELS.get(level, fm.LogLevel.Info), name=name, message=text
    ).encode()


def _color(r: float, g: float, b: float, a: float = 1.0) -> fm.Color:
    return fm.Color(r=r, g=g, b=b, a=a)


def cube(frame: str, ident: str, centre: Vec, size: Vec, rgb: Vec) -> fm.SceneEntity:
    return fm.SceneEntity(
        frame_id=frame,
        id=ident,
        frame_locked=True,
        cubes=[
            fm.CubePrimitive(
                pose=fm.Pose(position=_v(centre), orientation=quat(0, 0, 0)),
                size=_v(size),
                color=_color(*rgb),
            )
        ],
    )


def wheel(frame: str, ident: str, centre: Vec, radius: float, width: float) -> fm.SceneEntity:
    """A wheel: a cylinder whose axis is the frame's y axis."""
    return fm.SceneEntity(
        frame_id=frame,
        id=ident,
        frame_locked=True,
        cylinders=[
            fm.CylinderPrimitive(
                pose=fm.Pose(position=_v(centre), orientation=quat(math.pi / 2, 0, 0)),
                size=fm.Vector3(x=2 * radius, y=2 * radius, z=width),
                bottom_scale=1.0,
                top_scale=1.0,
                color=_color(0.1, 0.1, 0.1),
            )
        ],
    )


def line(frame: str, ident: str, points: Sequence[Vec], rgb: Vec) -> fm.SceneEntity:
    return fm.SceneEntity(
        frame_id=frame,
        id=ident,
        lines=[
            fm.LinePrimitive(
                type=fm.LinePrimitiveLineType.LineStrip,
                thickness=0.03,
                points=[fm.Point3(x=x, y=y, z=z) for x, y, z in points],
                color=_color(*rgb),
            )
        ],
    )


def surface(frame: str, ident: str, grid: Sequence[Sequence[Vec]]) -> fm.SceneEntity:
    """A height field (rows of points) as a triangle list."""
    pts: list[fm.Point3] = []
    for r0, r1 in zip(grid, grid[1:], strict=False):
        for a, b, c, d in zip(r0, r0[1:], r1, r1[1:], strict=False):
            for x, y, z in (a, b, c, b, d, c):
                pts.append(fm.Point3(x=x, y=y, z=z))
    return fm.SceneEntity(
        frame_id=frame,
        id=ident,
        triangles=[fm.TriangleListPrimitive(points=pts, color=_color(0.45, 0.55, 0.4, 0.8))],
    )


def scene_update(entities: list[fm.SceneEntity]) -> bytes:
    """The entities carry no stamp: frame-locked ones follow their frame, the rest stay."""
    return fm.SceneUpdate(entities=entities).encode()


MODULE_FRAMES = ("module_front", "base_link", "module_rear")


def robot_links(geometry: Any, pitch: Sequence[float]) -> list[tuple[str, str, Vec, Vec]]:
    """base_link (the middle module) -> the front and rear modules, turned by the pitch
    joints (front, rear), which sit halfway between the axles."""
    half = geometry.axle_spacing / 2
    out = []
    for name, sign, q in (("module_front", 1.0, pitch[0]), ("module_rear", -1.0, pitch[1])):
        # joint at sign*half, module centre another half beyond it, turned by q about y
        j = sign * half
        out.append(
            (
                "base_link",
                name,
                (j + sign * half * math.cos(q), 0.0, -sign * half * math.sin(q)),
                (0.0, q, 0.0),
            )
        )
    return out


def robot_scene(
    geometry: Any, path_xy: Any, height: Callable[[float, float], float], margin: float = 2.0
) -> list[fm.SceneEntity]:
    """The terrain around the path (a height field, 0.25 m cells), the planned path, the
    three modules and their wheels (frame-locked to the module frames)."""
    xs, ys = path_xy[:, 0], path_xy[:, 1]
    x0, x1 = float(xs.min()) - margin, float(xs.max()) + margin
    y0, y1 = float(ys.min()) - margin, float(ys.max()) + margin
    cell = 0.25
    nx, ny = int((x1 - x0) / cell) + 2, int((y1 - y0) / cell) + 2
    grid = [
        [(x0 + i * cell, y0 + j * cell, height(x0 + i * cell, y0 + j * cell)) for i in range(nx)]
        for j in range(ny)
    ]
    step = max(1, len(path_xy) // 400)
    pts = [(float(x), float(y), height(float(x), float(y)) + 0.01) for x, y in path_xy[::step]]
    g = geometry
    ents = [surface("odom", "terrain", grid), line("odom", "path", pts, (0.1, 0.4, 1.0))]
    for frame in MODULE_FRAMES:
        size = (g.module_length, g.module_width, g.module_height)
        body = (0.0, 0.0, -g.axle_height)
        ents.append(cube(frame, f"{frame}/body", body, size, (0.9, 0.5, 0.1)))
        for side, y in (("left", g.track / 2), ("right", -g.track / 2)):
            ents.append(
                wheel(frame, f"{frame}/{side}", (0.0, y, 0.0), g.wheel_radius, g.wheel_width)
            )
    return ents
