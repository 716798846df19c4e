"""Generates the NICO-like robot and the child's table as URDF from primitive shapes.

The files in ``assets/urdf/`` are the output of this module (``python -m nico_sim.urdf_builder``
rewrites them; a test checks that the committed files equal what this module builds).
Every link's inertia is computed from its main shape and mass, never zero.

World frame: x points from the robot towards the table, y to the robot's left, z up.
The arm's zero pose points straight forward (+x), palm vertical, fingers forward; the
joint names, axes (the letter in the name), order and limits follow the real NICO URDF
(see ../shared/DESIGN.md). Positive ``r_shoulder_y`` pitches the arm down, negative
``r_elbow_y`` flexes the forearm up, ``r_wrist_z`` rolls the hand about the forearm and
positive ``r_wrist_x`` bends the hand up. Finger segments curl (negative angle) towards
the opposite finger in the horizontal plane, so the hand pinches objects like a gripper.

The hand's joint names are NICO's own, as in its URDF (knowledgetechnologyuhh/NICO-software,
``urdf/complete.urdf``) and its ROS joint states (``api/src/nicoros/scripts/
JointStatePublisher.py``, which publishes every finger joint but the two motors' as a
joint without a motor). NICO's right hand has three fingers of three segments each: the
index finger (joints ``r_indexfingers_x`` at the palm, then ``r_indexfinger_1st_x``,
``r_indexfinger_2nd_x``), the ring finger beside it (``r_ringfingers_x``,
``r_ringfinger_1st_x``, ``r_ringfinger_2nd_x``) and the thumb opposite them (``r_thumb_x``,
``r_thumb_1st_x``, ``r_thumb_2nd_x``). Only ``r_indexfingers_x`` and ``r_thumb_x`` are
motors; the index-finger motor drives the two linked fingers (DESIGN.md's "two linked index
fingers" are NICO's index and ring finger). This hand maps onto those names as follows
(``FINGER_SEGMENTS``):

    this hand                              NICO joint              motor
    upper index finger, at the palm        r_indexfingers_x        r_indexfingers_x
    upper index finger, fingertip segment  r_indexfinger_1st_x     r_indexfingers_x
    lower index finger, at the palm        r_ringfingers_x         r_indexfingers_x
    lower index finger, fingertip segment  r_ringfinger_1st_x      r_indexfingers_x
    thumb, at the palm                     r_thumb_x               r_thumb_x
    thumb, fingertip segment               r_thumb_1st_x           r_thumb_x

Where it differs from NICO's hand: its fingers have two segments, not three, so the
fingertip segment stands for NICO's middle segment and fingertip together and the joints
``r_*_2nd_x`` do not exist here; the two linked fingers are identical cylinders
2 * INDEX_HEIGHT_OFFSET apart, which of them is called the index and which the ring finger
is this model's choice (the touch sensor sits on ``r_indexfinger_distal``); the segments
are primitives with made-up masses, and the joints' axes are the palm's, not NICO's
slightly tilted ones. As in NICO's URDF a motor's name is also the name of the joint it
drives at the palm; a motor's reading here is its tendon's mean over all the joints it
drives (``motors.py``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
from scipy.spatial.transform import Rotation

ASSET_DIR = Path(__file__).resolve().parent.parent / "assets" / "urdf"
ROBOT_URDF = ASSET_DIR / "nico_upper.urdf"
TABLE_URDF = ASSET_DIR / "child_table.urdf"

# --- dimensions (metres, kilograms) ------------------------------------------------------
SEAT_HEIGHT = 0.30
TORSO_SIZE = (0.14, 0.20, 0.30)
SHOULDER_XYZ_IN_TORSO = (0.0, -0.11, 0.27)  # torso frame sits on the seat top
NECK_XYZ_IN_TORSO = (0.0, 0.0, 0.32)
HEAD_RADIUS = 0.075
HEAD_CENTER_ABOVE_NECK = 0.08
EYE_XYZ_IN_HEAD = (0.066, 0.032, 0.012)  # +-y for left/right eye
EAR_XYZ_IN_HEAD = (0.0, 0.078, 0.0)
UPPER_ARM = 0.175  # r_arm_x -> r_elbow_y
FOREARM = 0.126  # r_elbow_y -> r_wrist_z
WRIST = 0.074  # r_wrist_z -> r_wrist_x
PALM_LENGTH = 0.040
PALM_WIDTH = 0.105  # across the hand, the gap between fingers is this minus finger width
PALM_HEIGHT = 0.036
FINGER_PROXIMAL = 0.028
FINGER_DISTAL = 0.022  # PALM_LENGTH + proximal + distal = 0.09, wrist_x to fingertip
FINGER_RADIUS = 0.0065
INDEX_HEIGHT_OFFSET = 0.016  # the two index fingers sit above and below the thumb
THUMB_RADIUS = FINGER_RADIUS + 0.001
HAND_OPENING = PALM_WIDTH - 3 * FINGER_RADIUS - THUMB_RADIUS
"""Clear gap between the open index fingers and the thumb (m)."""
ARM_REACH = UPPER_ARM + FOREARM + WRIST + math.hypot(
    PALM_LENGTH + FINGER_PROXIMAL + FINGER_DISTAL, PALM_WIDTH / 2, PALM_HEIGHT / 2) + FINGER_RADIUS
"""The farthest any point of the right arm gets from its shoulder joint (m): the links' lengths
and the hand's half-diagonal to its fingertips."""

TABLE_HEIGHT = 0.43
TABLE_TOP_SIZE = (0.60, 0.80, 0.03)
TABLE_CENTER_XY = (0.44, -0.05)
MARKED_SPOT_XY = (0.375, -0.20)  # in world coordinates, on the table top
MARKED_SPOT_RADIUS = 0.035

FINGER_LIMIT = (-1.309, 0.0)
ARM_JOINT_LIMITS = {  # rad, the real NICO URDF
    "r_shoulder_z": (-1.309, 0.960),
    "r_shoulder_y": (-0.524, 1.745),
    "r_arm_x": (-2.059, 1.518),
    "r_elbow_y": (-1.745, 0.0),
    "r_wrist_z": (-1.396, 1.396),
    "r_wrist_x": (0.0, 0.873),
}
HEAD_JOINT_LIMITS = {"head_z": (-1.57, 1.57), "head_y": (-0.9, 1.0)}
# Effort (N m) and speed (rad/s) limits: MX-64 stall torque about 6 N m at 12 V and 63 rpm
# no-load (6.6 rad/s); the small hand servos much less.
MX64_EFFORT, MX64_SPEED = 6.0, 6.6
HAND_EFFORT, HAND_SPEED = 1.0, 4.0



@dataclass(frozen=True)
class FingerSegment:
    """One finger joint and the segment it moves (see the module docstring for the names)."""

    motor: str  # the motor whose tendon drives it
    finger: str  # NICO's name of the finger: r_indexfinger, r_ringfinger or r_thumb
    side: int  # side of the palm: +1 the linked fingers', -1 the thumb's
    height: float  # offset from the thumb's height (m)
    segment: str  # "proximal" (jointed to the palm) or "distal" (the fingertip segment)

    @property
    def link(self) -> str:
        """The segment's link, e.g. ``r_indexfinger_distal``."""
        return f"{self.finger}_{self.segment}"


FINGER_SEGMENTS = {  # URDF joint name: its segment, in the URDF's (and the motors') joint order
    "r_indexfingers_x": FingerSegment("r_indexfingers_x", "r_indexfinger", +1, +INDEX_HEIGHT_OFFSET, "proximal"),
    "r_indexfinger_1st_x": FingerSegment("r_indexfingers_x", "r_indexfinger", +1, +INDEX_HEIGHT_OFFSET, "distal"),
    "r_ringfingers_x": FingerSegment("r_indexfingers_x", "r_ringfinger", +1, -INDEX_HEIGHT_OFFSET, "proximal"),
    "r_ringfinger_1st_x": FingerSegment("r_indexfingers_x", "r_ringfinger", +1, -INDEX_HEIGHT_OFFSET, "distal"),
    "r_thumb_x": FingerSegment("r_thumb_x", "r_thumb", -1, 0.0, "proximal"),
    "r_thumb_1st_x": FingerSegment("r_thumb_x", "r_thumb", -1, 0.0, "distal"),
}

COLORS = {
    "white": (0.92, 0.92, 0.90, 1.0),
    "grey": (0.35, 0.36, 0.38, 1.0),
    "dark": (0.12, 0.12, 0.13, 1.0),
    "skin": (0.95, 0.93, 0.88, 1.0),
    "wood": (0.80, 0.64, 0.44, 1.0),
    "chair": (0.25, 0.45, 0.70, 1.0),
    "mark": (0.85, 0.15, 0.15, 1.0),
}


# --- shapes and inertia -------------------------------------------------------------------
@dataclass(frozen=True)
class Shape:
    """A primitive: kind is box (size), cylinder (radius, length along local z) or sphere."""

    kind: str
    dims: tuple[float, ...]
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    color: str = "white"
    collide: bool = True

    def inertia(self, mass: float) -> np.ndarray:
        """Inertia tensor about the shape's own centre, in the shape's frame."""
        if self.kind == "box":
            a, b, c = self.dims
            d = np.array([b * b + c * c, a * a + c * c, a * a + b * b]) * mass / 12.0
        elif self.kind == "cylinder":
            r, h = self.dims
            side = mass * (3 * r * r + h * h) / 12.0
            d = np.array([side, side, mass * r * r / 2.0])
        elif self.kind == "sphere":
            (r,) = self.dims
            d = np.full(3, 0.4 * mass * r * r)
        else:
            raise ValueError(f"unknown shape kind {self.kind!r}; allowed: box, cylinder, sphere")
        return np.diag(d)

    def geometry_xml(self) -> str:
        if self.kind == "box":
            return '<box size="{:.6g} {:.6g} {:.6g}"/>'.format(*self.dims)
        if self.kind == "cylinder":
            return '<cylinder radius="{:.6g}" length="{:.6g}"/>'.format(*self.dims)
        return '<sphere radius="{:.6g}"/>'.format(*self.dims)


@dataclass
class Link:
    name: str
    mass: float
    shapes: list[Shape] = field(default_factory=list)

    def inertial_xml(self) -> str:
        """Mass at the main (first) shape's centre, inertia from that shape, rotated to the link."""
        if not self.shapes:
            main = Shape("sphere", (0.005,), collide=False)
        else:
            main = self.shapes[0]
        rot = Rotation.from_euler("xyz", main.rpy).as_matrix()
        inertia = rot @ main.inertia(self.mass) @ rot.T
        i = inertia
        return (
            f'    <inertial>\n      <origin xyz="{_fmt(main.xyz)}" rpy="0 0 0"/>\n'
            f'      <mass value="{self.mass:.6g}"/>\n'
            f'      <inertia ixx="{i[0, 0]:.6g}" ixy="{i[0, 1]:.6g}" ixz="{i[0, 2]:.6g}" '
            f'iyy="{i[1, 1]:.6g}" iyz="{i[1, 2]:.6g}" izz="{i[2, 2]:.6g}"/>\n    </inertial>\n'
        )

    def xml(self) -> str:
        out = [f"  <link name={quoteattr(self.name)}>\n", self.inertial_xml()]
        for s in self.shapes:
            origin = f'<origin xyz="{_fmt(s.xyz)}" rpy="{_fmt(s.rpy)}"/>'
            out.append(
                f"    <visual>\n      {origin}\n      <geometry>{s.geometry_xml()}</geometry>\n"
                f'      <material name="{s.color}"/>\n    </visual>\n'
            )
            if s.collide:
                out.append(
                    f"    <collision>\n      {origin}\n      <geometry>{s.geometry_xml()}</geometry>\n"
                    "    </collision>\n"
                )
        out.append("  </link>\n")
        return "".join(out)


@dataclass
class Joint:
    name: str
    kind: str  # revolute or fixed
    parent: str
    child: str
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    limits: tuple[float, float] = (0.0, 0.0)
    effort: float = 0.0
    velocity: float = 0.0
    damping: float = 0.05

    def xml(self) -> str:
        s = (
            f"  <joint name={quoteattr(self.name)} type=\"{self.kind}\">\n"
            f"    <parent link={quoteattr(self.parent)}/>\n    <child link={quoteattr(self.child)}/>\n"
            f'    <origin xyz="{_fmt(self.xyz)}" rpy="{_fmt(self.rpy)}"/>\n'
        )
        if self.kind == "revolute":
            s += (
                f'    <axis xyz="{_fmt(self.axis)}"/>\n'
                f'    <limit lower="{self.limits[0]:.6g}" upper="{self.limits[1]:.6g}" '
                f'effort="{self.effort:.6g}" velocity="{self.velocity:.6g}"/>\n'
                f'    <dynamics damping="{self.damping:.6g}" friction="0"/>\n'
            )
        return s + "  </joint>\n"


def _fmt(v) -> str:
    return " ".join(f"{x:.6g}" if abs(x) > 1e-12 else "0" for x in v)


def _rpy_from_axes(x_axis, y_axis, z_axis) -> tuple[float, float, float]:
    """URDF rpy (extrinsic x-y-z) of the frame whose axes, in the parent, are the given ones."""
    m = np.column_stack([x_axis, y_axis, z_axis]).astype(float)
    return tuple(float(a) for a in Rotation.from_matrix(m).as_euler("xyz"))


ALONG_X = (0.0, math.pi / 2, 0.0)  # rpy that turns a cylinder's z axis onto x
ALONG_Y = (math.pi / 2, 0.0, 0.0)


def _materials_xml() -> str:
    return "".join(
        f'  <material name="{n}"><color rgba="{_fmt(c)}"/></material>\n' for n, c in COLORS.items()
    )


def _document(name: str, links: list[Link], joints: list[Joint]) -> str:
    body = "".join(l.xml() for l in links) + "".join(j.xml() for j in joints)
    return (
        '<?xml version="1.0"?>\n'
        "<!-- Generated by nico_sim/urdf_builder.py; edit that file, not this one. -->\n"
        f'<robot name="{name}">\n{_materials_xml()}{body}</robot>\n'
    )


# --- the robot ------------------------------------------------------------------------------
def _hand(links: list[Link], joints: list[Joint]) -> None:
    """Palm, two linked index fingers (two segments each) and a thumb (two segments).

    Hand frame (child of r_wrist_x): z forward along the fingers, x across the palm towards
    the index fingers, y completing the frame (down in the zero pose).
    """
    links.append(
        Link(
            "r_palm",
            0.035,
            [Shape("box", (PALM_WIDTH, PALM_HEIGHT, PALM_LENGTH), (0, 0, PALM_LENGTH / 2), color="skin")],
        )
    )
    half_gap = PALM_WIDTH / 2 - FINGER_RADIUS
    for joint_name, seg in FINGER_SEGMENTS.items():
        proximal = seg.segment == "proximal"
        length = FINGER_PROXIMAL if proximal else FINGER_DISTAL
        radius = THUMB_RADIUS if seg.motor == "r_thumb_x" else FINGER_RADIUS
        if proximal:
            parent, xyz = "r_palm", (seg.side * half_gap, seg.height, PALM_LENGTH)
        else:
            parent, xyz = f"{seg.finger}_proximal", (0.0, 0.0, FINGER_PROXIMAL)
        shapes = [Shape("cylinder", (radius, length), (0, 0, length / 2), color="skin")]
        if not proximal:
            shapes.append(Shape("sphere", (radius,), (0, 0, length), color="skin"))
        links.append(Link(seg.link, 0.020 if proximal else 0.015, shapes))
        joints.append(
            Joint(
                joint_name, "revolute", parent, seg.link, xyz,
                axis=(0.0, float(seg.side), 0.0), limits=FINGER_LIMIT,
                effort=HAND_EFFORT, velocity=HAND_SPEED, damping=0.002,
            )
        )
    # tool centre point between the fingers' middles, used for inverse kinematics
    links.append(Link("r_grasp_point", 0.001, []))
    joints.append(
        Joint("r_grasp_point_joint", "fixed", "r_palm", "r_grasp_point",
              (0.0, 0.0, PALM_LENGTH + FINGER_PROXIMAL * 0.9))
    )


def robot_model() -> tuple[list[Link], list[Joint]]:
    """Links and joints of the NICO-like upper body on its chair."""
    seat = SEAT_HEIGHT
    links = [
        Link(
            "chair",
            2.0,
            [
                Shape("box", (0.30, 0.30, 0.03), (0, 0, seat - 0.015), color="chair"),
                Shape("box", (0.03, 0.30, 0.35), (-0.165, 0, seat + 0.16), color="chair"),
            ]
            + [
                Shape("cylinder", (0.015, seat - 0.03), (sx * 0.13, sy * 0.13, (seat - 0.03) / 2), color="grey")
                for sx in (-1, 1)
                for sy in (-1, 1)
            ],
        ),
        Link("torso", 3.2, [Shape("box", TORSO_SIZE, (0, 0, TORSO_SIZE[2] / 2), color="white")]),
        Link("neck", 0.10, [Shape("cylinder", (0.025, 0.04), (0, 0, -0.01), color="grey")]),
        Link(
            "head",
            0.60,
            [
                Shape("sphere", (HEAD_RADIUS,), (0, 0, HEAD_CENTER_ABOVE_NECK), color="white"),
                Shape("box", (0.01, 0.09, 0.03), (HEAD_RADIUS - 0.004, 0, HEAD_CENTER_ABOVE_NECK + 0.012),
                      color="dark", collide=False),
            ],
        ),
    ]
    joints = [
        Joint("chair_torso", "fixed", "chair", "torso", (0.0, 0.0, seat)),
        Joint("head_z", "revolute", "torso", "neck", NECK_XYZ_IN_TORSO, axis=(0, 0, 1),
              limits=HEAD_JOINT_LIMITS["head_z"], effort=MX64_EFFORT, velocity=MX64_SPEED),
        Joint("head_y", "revolute", "neck", "head", (0, 0, 0.0), axis=(0, 1, 0),
              limits=HEAD_JOINT_LIMITS["head_y"], effort=MX64_EFFORT, velocity=MX64_SPEED),
    ]
    head_c = HEAD_CENTER_ABOVE_NECK
    for side, sign in (("left", 1), ("right", -1)):
        ex, ey, ez = EYE_XYZ_IN_HEAD
        links.append(Link(f"{side}_eye", 0.005, [Shape("sphere", (0.009,), color="dark", collide=False)]))
        joints.append(Joint(f"{side}_eye_joint", "fixed", "head", f"{side}_eye", (ex, sign * ey, head_c + ez)))
        links.append(Link(f"{side}_ear", 0.005, []))
        joints.append(Joint(f"{side}_ear_joint", "fixed", "head", f"{side}_ear",
                            (EAR_XYZ_IN_HEAD[0], sign * EAR_XYZ_IN_HEAD[1], head_c)))

    # right arm: three coincident shoulder joints, then elbow, wrist roll, wrist bend
    links += [
        Link("r_shoulder_z_link", 0.08, [Shape("sphere", (0.03,), color="grey")]),
        Link("r_shoulder_y_link", 0.05, [Shape("sphere", (0.026,), color="grey", collide=False)]),
        Link("r_upper_arm", 0.10, [Shape("cylinder", (0.024, UPPER_ARM - 0.03), (UPPER_ARM / 2, 0, 0), ALONG_X)]),
        Link(
            "r_forearm",
            0.075,
            [
                Shape("cylinder", (0.021, FOREARM), (FOREARM / 2, 0, 0), ALONG_X),
                Shape("sphere", (0.025,), color="grey"),
            ],
        ),
        Link("r_wrist", 0.04, [Shape("cylinder", (0.019, WRIST - 0.01), (0, 0, (WRIST - 0.01) / 2))]),
    ]
    arm = lambda n, parent, child, xyz, axis, rpy=(0.0, 0.0, 0.0): Joint(
        n, "revolute", parent, child, xyz, rpy, axis, ARM_JOINT_LIMITS[n],
        HAND_EFFORT * 2 if n.startswith("r_wrist") else MX64_EFFORT,
        HAND_SPEED if n.startswith("r_wrist") else MX64_SPEED,
        0.05,
    )
    # wrist roll frame: z along the forearm (+x of the elbow frame), x to the robot's right
    wrist_rpy = _rpy_from_axes((0, -1, 0), (0, 0, -1), (1, 0, 0))
    joints += [
        arm("r_shoulder_z", "torso", "r_shoulder_z_link", SHOULDER_XYZ_IN_TORSO, (0, 0, 1)),
        arm("r_shoulder_y", "r_shoulder_z_link", "r_shoulder_y_link", (0, 0, 0), (0, 1, 0)),
        arm("r_arm_x", "r_shoulder_y_link", "r_upper_arm", (0, 0, 0), (1, 0, 0)),
        arm("r_elbow_y", "r_upper_arm", "r_forearm", (UPPER_ARM, 0, 0), (0, 1, 0)),
        arm("r_wrist_z", "r_forearm", "r_wrist", (FOREARM, 0, 0), (0, 0, 1), wrist_rpy),
        # in the wrist frame x points to the robot's right: positive angles bend the hand up
        arm("r_wrist_x", "r_wrist", "r_palm", (0, 0, WRIST), (1, 0, 0)),
    ]
    _hand(links, joints)

    # left arm, resting along the body, not actuated
    sx, sy, sz = SHOULDER_XYZ_IN_TORSO
    links += [
        Link("l_upper_arm", 0.30, [Shape("cylinder", (0.024, UPPER_ARM), (0, 0, -UPPER_ARM / 2))]),
        Link("l_forearm", 0.30, [Shape("cylinder", (0.021, FOREARM + WRIST), (0.0, 0, -(FOREARM + WRIST) / 2)),
                                 Shape("box", (0.03, PALM_HEIGHT, 0.08), (0, 0, -(FOREARM + WRIST) - 0.04), color="skin")]),
    ]
    joints += [
        Joint("l_shoulder_fixed", "fixed", "torso", "l_upper_arm", (sx, -sy + 0.02, sz), (0.0, 0.0, 0.0)),
        Joint("l_elbow_fixed", "fixed", "l_upper_arm", "l_forearm", (0, 0, -UPPER_ARM), (0.0, -0.9, 0.0)),
    ]
    return links, joints


def table_model() -> tuple[list[Link], list[Joint]]:
    """The child's table with the marked spot where a human places the object."""
    tx, ty = TABLE_CENTER_XY
    lx, ly, lz = TABLE_TOP_SIZE
    top = Shape("box", TABLE_TOP_SIZE, (tx, ty, TABLE_HEIGHT - lz / 2), color="wood")
    legs = [
        Shape("box", (0.04, 0.04, TABLE_HEIGHT - lz), (tx + sx * (lx / 2 - 0.04), ty + sy * (ly / 2 - 0.04),
                                                      (TABLE_HEIGHT - lz) / 2), color="wood")
        for sx in (-1, 1)
        for sy in (-1, 1)
    ]
    links = [
        Link("table_top", 8.0, [top] + legs),
        Link("marked_spot", 0.001, [Shape("cylinder", (MARKED_SPOT_RADIUS, 0.0005), color="mark", collide=False)]),
    ]
    joints = [Joint("marked_spot_joint", "fixed", "table_top", "marked_spot",
                    (MARKED_SPOT_XY[0], MARKED_SPOT_XY[1], TABLE_HEIGHT + 0.00025))]
    return links, joints


def robot_urdf() -> str:
    """The robot's URDF text."""
    return _document("nico_upper", *robot_model())


def table_urdf() -> str:
    """The table's URDF text."""
    return _document("child_table", *table_model())


def write_assets(directory: Path = ASSET_DIR) -> list[Path]:
    """Write both URDF files; returns their paths."""
    directory.mkdir(parents=True, exist_ok=True)
    out = []
    for path, text in ((directory / ROBOT_URDF.name, robot_urdf()), (directory / TABLE_URDF.name, table_urdf())):
        path.write_text(text)
        out.append(path)
    return out


if __name__ == "__main__":
    for p in write_assets():
        print(p)
