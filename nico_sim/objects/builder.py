"""Builds a catalog object as a PyBullet body from primitive shapes and small generated meshes.

- ball: a sphere; die, cube, sponge, tissues: a box; apple, tomato: an ellipsoid with a stem;
  banana: a curved chain of capsules; car: a body and cabin on four wheels on real
  revolute joints; duck, fish, seal: a few ellipsoids (convex hulls of generated meshes).
- Softness is physical: soft objects get a low contact stiffness with matching damping, so
  fingers that squeeze them close further (``contact_stiffness``).
- Textures are procedural images (``textures.py``) on the main visual shape.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .catalog import BANANA_ARC, ObjectSpec
from .textures import texture_file

RIGID_SOFTNESS = 0.05  # at or below this an object uses the engine's rigid contact
STIFFNESS_RIGID = 3.0e4  # N/m at softness 0 (log-interpolated)
STIFFNESS_SOFTEST = 250.0  # N/m at softness 1
DAMPING_RATIO = 0.8
WHEEL_ROLL_RESISTANCE = 0.0002  # N m of friction torque in each wheel axle


def contact_stiffness(spec: ObjectSpec) -> tuple[float, float] | None:
    """(stiffness N/m, damping N s/m) for a soft object; None for a rigid one."""
    if spec.softness <= RIGID_SOFTNESS:
        return None
    k = 10 ** (math.log10(STIFFNESS_RIGID) + spec.softness * (math.log10(STIFFNESS_SOFTEST) - math.log10(STIFFNESS_RIGID)))
    d = 2.0 * DAMPING_RATIO * math.sqrt(k * spec.mass)
    return k, d


def ellipsoid_mesh(a: float, b: float, c: float, n_lat: int = 8, n_lon: int = 12):
    """Vertices and triangle indices of an ellipsoid with semi-axes a, b, c."""
    verts = [(0.0, 0.0, c)]
    for i in range(1, n_lat):
        th = math.pi * i / n_lat
        for j in range(n_lon):
            ph = 2 * math.pi * j / n_lon
            verts.append((a * math.sin(th) * math.cos(ph), b * math.sin(th) * math.sin(ph), c * math.cos(th)))
    verts.append((0.0, 0.0, -c))
    idx = []
    ring = lambda i, j: 1 + (i - 1) * n_lon + (j % n_lon)
    for j in range(n_lon):
        idx += [0, ring(1, j), ring(1, j + 1)]
    for i in range(1, n_lat - 1):
        for j in range(n_lon):
            a0, a1, b0, b1 = ring(i, j), ring(i, j + 1), ring(i + 1, j), ring(i + 1, j + 1)
            idx += [a0, b0, a1, a1, b0, b1]
    last = len(verts) - 1
    for j in range(n_lon):
        idx += [last, ring(n_lat - 1, j + 1), ring(n_lat - 1, j)]
    return [list(v) for v in verts], idx


@dataclass(frozen=True)
class Part:
    """One primitive of a compound object, in the object's frame."""

    kind: str  # sphere, box, capsule, cylinder, ellipsoid
    dims: tuple[float, ...]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    orn: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    color: tuple[float, float, float, float] | None = None  # None: the object's colour


def _quat_zy(yaw: float, pitch: float) -> tuple[float, float, float, float]:
    """Rotation turning local z onto the horizontal direction at `yaw` (pitch pi/2 about y first)."""
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    # q = qz(yaw) * qy(pitch)
    return (-sy * sp, cy * sp, sy * cp, cy * cp)


def parts(spec: ObjectSpec) -> list[Part]:
    """The object's body as primitives (for a car, the body only: wheels are links)."""
    d = spec.dims
    stem = (0.25, 0.18, 0.08, 1.0)
    if spec.shape == "sphere":
        return [Part("sphere", (d[0],))]
    if spec.shape == "box":
        return [Part("box", (d[0] / 2, d[1] / 2, d[2] / 2))]
    if spec.shape == "ellipsoid":
        return [Part("ellipsoid", d)]
    if spec.shape == "fruit":
        return [Part("ellipsoid", d), Part("cylinder", (0.0035, 0.014), (0.0, 0.0, d[2] + 0.004), color=stem)]
    if spec.shape == "banana":
        length, thick = d
        n = 4
        arc = BANANA_ARC  # the banana curves in the horizontal plane
        radius = length / arc
        out = []
        for i in range(n):
            a0 = -arc / 2 + arc * i / n
            a1 = a0 + arc / n
            am = (a0 + a1) / 2
            seg = 2 * radius * math.sin(arc / n / 2)
            cx, cy = radius * math.sin(am), radius * (1 - math.cos(am)) - radius * (1 - math.cos(arc / 2)) / 2
            taper = 0.75 if i in (0, n - 1) else 1.0
            out.append(Part("capsule", (thick / 2 * taper, seg), (cx, cy, 0.0), _quat_zy(am, math.pi / 2)))
        return out
    if spec.shape == "car":
        length, width, body_h, wheel_r = d
        body_z = car_axle_z(spec) - 0.3 * wheel_r + body_h / 2
        return [
            Part("box", (length / 2, width / 2 - 0.004, body_h / 2), (0.0, 0.0, body_z)),
            Part("box", (length * 0.25, width / 2 - 0.008, body_h * 0.35), (-length * 0.08, 0.0, body_z + body_h * 0.8),
                 color=(0.75, 0.85, 0.95, 1.0)),
        ]
    if spec.shape == "duck":
        L, W, H = d
        return [
            Part("ellipsoid", (L * 0.42, W / 2, H * 0.30), (-L * 0.06, 0.0, -H * 0.20)),
            Part("ellipsoid", (L * 0.17, W * 0.32, H * 0.22), (L * 0.20, 0.0, H * 0.25)),
            Part("ellipsoid", (L * 0.10, W * 0.14, H * 0.06), (L * 0.40, 0.0, H * 0.22), color=(0.95, 0.45, 0.05, 1.0)),
        ]
    if spec.shape == "fish":
        L, W, H = d
        return [
            Part("ellipsoid", (L * 0.36, W / 2, H * 0.42), (L * 0.10, 0.0, 0.0)),
            Part("ellipsoid", (L * 0.12, W * 0.18, H * 0.48), (-L * 0.34, 0.0, 0.0)),
        ]
    if spec.shape == "seal":
        L, W, H = d
        return [
            Part("ellipsoid", (L * 0.40, W / 2, H * 0.38), (-L * 0.06, 0.0, -H * 0.12)),
            Part("ellipsoid", (L * 0.16, W * 0.36, H * 0.30), (L * 0.30, 0.0, H * 0.12)),
        ]
    raise ValueError(f"unknown shape {spec.shape!r} for {spec.name!r}")


def car_axle_z(spec: ObjectSpec) -> float:
    """Height of a car's axles in its frame (the frame sits at its bounding box's centre)."""
    _, _, body_h, wheel_r = spec.dims
    return -(wheel_r * 1.2 + body_h) / 2 + wheel_r


def _shape_args(bc, part: Part):
    """Keyword arguments for createCollisionShape and createVisualShape of one part."""
    if part.kind == "sphere":
        return dict(shapeType=bc.GEOM_SPHERE, radius=part.dims[0]), dict(shapeType=bc.GEOM_SPHERE, radius=part.dims[0])
    if part.kind == "box":
        return (dict(shapeType=bc.GEOM_BOX, halfExtents=list(part.dims)),
                dict(shapeType=bc.GEOM_BOX, halfExtents=list(part.dims)))
    if part.kind == "capsule":
        r, h = part.dims
        return (dict(shapeType=bc.GEOM_CAPSULE, radius=r, height=h),
                dict(shapeType=bc.GEOM_CAPSULE, radius=r, length=h))
    if part.kind == "cylinder":
        r, h = part.dims
        return (dict(shapeType=bc.GEOM_CYLINDER, radius=r, height=h),
                dict(shapeType=bc.GEOM_CYLINDER, radius=r, length=h))
    if part.kind == "ellipsoid":
        v, idx = ellipsoid_mesh(*part.dims)
        return dict(shapeType=bc.GEOM_MESH, vertices=v), dict(shapeType=bc.GEOM_MESH, vertices=v, indices=idx)
    raise ValueError(f"unknown part kind {part.kind!r}")


def _volume(part: Part) -> float:
    d = part.dims
    if part.kind == "sphere":
        return 4 / 3 * math.pi * d[0] ** 3
    if part.kind == "box":
        return 8 * d[0] * d[1] * d[2]
    if part.kind == "capsule":
        return math.pi * d[0] ** 2 * d[1] + 4 / 3 * math.pi * d[0] ** 3
    if part.kind == "cylinder":
        return math.pi * d[0] ** 2 * d[1]
    return 4 / 3 * math.pi * d[0] * d[1] * d[2]


def _shapes(bc, part: Part, rgba) -> tuple[int, int]:
    c, v = _shape_args(bc, part)
    col = bc.createCollisionShape(**c, collisionFramePosition=part.pos, collisionFrameOrientation=part.orn)
    vis = bc.createVisualShape(**v, rgbaColor=rgba, visualFramePosition=part.pos, visualFrameOrientation=part.orn)
    return col, vis


@dataclass
class BuiltObject:
    """A catalog object in the world: its body id and which of its links are wheels."""

    spec: ObjectSpec
    body: int
    wheel_links: tuple[int, ...]
    n_links: int

    @property
    def links(self) -> tuple[int, ...]:
        """All link indices of the body, base (-1) included."""
        return (-1,) + tuple(range(self.n_links))


def build(bc, spec: ObjectSpec, position, yaw: float) -> BuiltObject:
    """Create the object's body at ``position`` (its frame origin) turned by ``yaw`` about z.

    Extra parts are links on fixed joints (PyBullet cannot put generated meshes into one
    compound shape); a car's four wheels are links on revolute joints about the axle.
    """
    tex = texture_file(spec)
    rgb = list(spec.color) + [1.0]
    white = [1.0, 1.0, 1.0, 1.0]
    ps = parts(spec)
    total = sum(_volume(p) for p in ps)
    wheel_mass = 0.0
    links = []  # (mass, col, vis, pos, joint_type, axis)
    if spec.shape == "car":
        length, width, body_h, wheel_r = spec.dims
        wheel_mass = 0.05 * spec.mass
        axle_z = car_axle_z(spec)
        for sx in (1, -1):
            for sy in (1, -1):
                c = bc.createCollisionShape(bc.GEOM_CYLINDER, radius=wheel_r, height=0.008,
                                            collisionFrameOrientation=(math.sin(math.pi / 4), 0, 0, math.cos(math.pi / 4)))
                v = bc.createVisualShape(bc.GEOM_CYLINDER, radius=wheel_r, length=0.008, rgbaColor=[0.1, 0.1, 0.1, 1],
                                         visualFrameOrientation=(math.sin(math.pi / 4), 0, 0, math.cos(math.pi / 4)))
                links.append((wheel_mass, c, v, (sx * length * 0.32, sy * (width / 2 - 0.004), axle_z),
                              bc.JOINT_REVOLUTE, (0, 1, 0)))
    body_mass = spec.mass - wheel_mass * len(links)
    base_col, base_vis = _shapes(bc, ps[0], white if ps[0].color is None else list(ps[0].color))
    for part in ps[1:]:
        c, v = _shapes(bc, Part(part.kind, part.dims, (0, 0, 0), part.orn),
                       list(part.color) if part.color is not None else rgb)
        links.append((body_mass * _volume(part) / total, c, v, part.pos, bc.JOINT_FIXED, (0, 0, 1)))
    base_mass = body_mass * _volume(ps[0]) / total
    orn = bc.getQuaternionFromEuler((0.0, 0.0, yaw))
    body = bc.createMultiBody(
        baseMass=base_mass, baseCollisionShapeIndex=base_col, baseVisualShapeIndex=base_vis,
        basePosition=list(position), baseOrientation=orn,
        linkMasses=[l[0] for l in links], linkCollisionShapeIndices=[l[1] for l in links],
        linkVisualShapeIndices=[l[2] for l in links], linkPositions=[l[3] for l in links],
        linkOrientations=[(0, 0, 0, 1)] * len(links), linkInertialFramePositions=[(0, 0, 0)] * len(links),
        linkInertialFrameOrientations=[(0, 0, 0, 1)] * len(links), linkParentIndices=[0] * len(links),
        linkJointTypes=[l[4] for l in links], linkJointAxis=[l[5] for l in links],
    )
    n_wheels = 4 if spec.shape == "car" else 0
    stiff = contact_stiffness(spec)
    for link in range(-1, len(links)):
        kw = dict(lateralFriction=spec.lateral_friction, rollingFriction=spec.rolling_friction,
                  spinningFriction=spec.spinning_friction, restitution=spec.restitution)
        if stiff is not None:
            kw.update(contactStiffness=stiff[0], contactDamping=stiff[1])
        if 0 <= link < n_wheels:
            kw.update(lateralFriction=0.9, rollingFriction=0.0002, spinningFriction=0.0002)  # tyres grip and roll
        bc.changeDynamics(body, link, **kw)
    for w in range(n_wheels):  # axle friction: a velocity motor with a small torque limit
        bc.setJointMotorControl2(body, w, bc.VELOCITY_CONTROL, targetVelocity=0.0, force=WHEEL_ROLL_RESISTANCE)
    tex_id = bc.loadTexture(str(tex))
    bc.changeVisualShape(body, -1, textureUniqueId=tex_id, rgbaColor=white if ps[0].color is None else list(ps[0].color))
    return BuiltObject(spec, body, tuple(range(n_wheels)), len(links))
