"""Layout and bodies of the two scenes (paper §3.2 table, §3.6 vertical plane).

World frame, metres: the table top is the plane z = 0, spanning x >= TABLE_NEAR_X in front of
the arm; the PA-10 stands on a pedestal beside the table with its base at BASE_POSITION (below
the table top, so the elbow stays well inside its limits when the finger reaches the objects
~0.7 m out). Objects sit at OBJECT_XY. In the plane scene a rigid wall faces the arm at
x = WALL_X and the object is pinned against it at PIN_HEIGHT.

Nominal fingertip orientations: on the table the pad faces down and the finger points +y
(sideways: the wrist then bends ~90 deg, far from its W1 = 0 singularity, which a finger
pointing straight out would sit next to); at the wall the pad faces +x and the finger points
down. Both lean the tip by APPROACH_TILT toward the surface so the pad, not the mount, touches.
The IK seeds are elbow-up postures found once for this layout (joint margins >= 0.75 rad).
"""

from __future__ import annotations

import numpy as np

from slipguard.arm.bullet import p
from slipguard.arm.objects import TABLE, WALL, ObjectSpec
from slipguard.constants import TIP_RADIUS_M
from slipguard.geometry import quat_from_matrix, rot_y

BASE_POSITION = np.array([0.0, 0.0, -0.30])
TABLE_NEAR_X, TABLE_FAR_X, TABLE_HALF_Y, TABLE_THICKNESS = 0.30, 1.30, 0.60, 0.05
OBJECT_XY = np.array([0.70, 0.0])
WALL_X = 0.78  # the wall's face (normal -x)
WALL_HALF = np.array([0.02, 0.40, 0.40])
PIN_HEIGHT = 0.25  # centre of a pinned object above the table
APPROACH_TILT_RAD = np.deg2rad(30.0)
APPROACH_CLEARANCE_M = 0.02
SCENES = ("table", "plane")
IK_SEEDS = {
    "table": np.array([-0.14, -0.71, -0.17, -1.4, 1.16, -1.61, -2.18]),
    "plane": np.array([0.0, -0.26, 0.0, -1.35, 0.0, -1.1, np.pi]),
}

# Collision groups: arm links touch only objects; the tip touches everything but the arm.
GROUP_ENV, GROUP_OBJECT, GROUP_TIP, GROUP_ARM = 1, 2, 4, 8
MASKS = {
    GROUP_ENV: GROUP_OBJECT | GROUP_TIP,
    GROUP_OBJECT: GROUP_ENV | GROUP_TIP | GROUP_ARM,
    GROUP_TIP: GROUP_ENV | GROUP_OBJECT,
    GROUP_ARM: GROUP_OBJECT,
}

_ROT_Z90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
_Q_LYING = quat_from_matrix(np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]]))  # z -> y
_Q_BOX_ON_WALL = quat_from_matrix(rot_y(-np.pi / 2))  # table-top face (local +z) -> -x


def set_surface(client: int, body: int, link: int, spec: ObjectSpec) -> None:
    """Friction and contact stiffness of a body, undamped (pybullet combines them per contact;
    the World damps each body for its pair with the object, compliance.py)."""
    p.changeDynamics(
        body,
        link,
        lateralFriction=spec.friction,
        spinningFriction=0.0,
        rollingFriction=0.0,
        restitution=0.0,
        contactStiffness=spec.stiffness_n_per_m,
        contactDamping=0.0,
        linearDamping=0.0,
        angularDamping=0.0,
        physicsClientId=client,
    )


def set_group(client: int, body: int, link: int, group: int) -> None:
    """Put a body/link in a collision group with that group's mask."""
    p.setCollisionFilterGroupMask(body, link, group, MASKS[group], physicsClientId=client)


def _static_box(client: int, half: np.ndarray, centre: np.ndarray, spec: ObjectSpec) -> int:
    shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=half.tolist(), physicsClientId=client)
    body = p.createMultiBody(0.0, shape, -1, centre.tolist(), physicsClientId=client)
    set_surface(client, body, -1, spec)
    set_group(client, body, -1, GROUP_ENV)
    return body


def add_table(client: int) -> int:
    """The table: a static box whose top face is z = 0."""
    half = np.array([(TABLE_FAR_X - TABLE_NEAR_X) / 2, TABLE_HALF_Y, TABLE_THICKNESS / 2])
    centre = np.array([(TABLE_FAR_X + TABLE_NEAR_X) / 2, 0.0, -TABLE_THICKNESS / 2])
    return _static_box(client, half, centre, TABLE)


def add_wall(client: int) -> int:
    """The fixed vertical plane of §3.6: a static slab whose face is x = WALL_X."""
    centre = np.array([WALL_X + WALL_HALF[0], 0.0, WALL_HALF[2]])
    return _static_box(client, WALL_HALF, centre, WALL)


def _shape(client: int, spec: ObjectSpec) -> int:
    match spec.shape:
        case "sphere":
            kw = {"shapeType": p.GEOM_SPHERE, "radius": spec.size[0]}
        case "box":
            kw = {"shapeType": p.GEOM_BOX, "halfExtents": [s / 2 for s in spec.size]}
        case "cylinder":
            kw = {"shapeType": p.GEOM_CYLINDER, "radius": spec.size[0], "height": spec.size[1]}
        case _:
            kw = {"shapeType": p.GEOM_CAPSULE, "radius": spec.size[0], "height": spec.size[1]}
    return p.createCollisionShape(physicsClientId=client, **kw)


def object_orientation(spec: ObjectSpec, scene: str) -> np.ndarray:
    """Resting orientation: capsules lie along y; on the wall a box shows its top to the arm."""
    if spec.shape == "capsule":
        return _Q_LYING.copy()
    if spec.shape == "box" and scene == "plane":
        return _Q_BOX_ON_WALL.copy()
    return np.array([0.0, 0.0, 0.0, 1.0])


def object_home(spec: ObjectSpec, scene: str) -> np.ndarray:
    """Centre of the object resting on the table, or touching the wall at PIN_HEIGHT."""
    if scene == "plane":
        return np.array([WALL_X - spec.wall_depth / 2, OBJECT_XY[1], PIN_HEIGHT])
    return np.array([OBJECT_XY[0], OBJECT_XY[1], spec.height / 2])


def add_object(client: int, spec: ObjectSpec, scene: str, fixed: bool) -> int:
    """The object as one primitive; mass 0 (static) when fixed to the table (§3.2)."""
    body = p.createMultiBody(
        0.0 if fixed else spec.mass_kg,
        _shape(client, spec),
        -1,
        object_home(spec, scene).tolist(),
        object_orientation(spec, scene).tolist(),
        physicsClientId=client,
    )
    set_surface(client, body, -1, spec)
    set_group(client, body, -1, GROUP_OBJECT)
    if not fixed:  # a sleeping body ignores gravity: a pinned object must be free to fall
        p.changeDynamics(
            body, -1, activationState=p.ACTIVATION_STATE_DISABLE_SLEEPING, physicsClientId=client
        )
    return body


def add_finger(
    client: int, spec: ObjectSpec, centre: np.ndarray, inertia: float, spinning_m: float = 0.0
) -> int:
    """A free capsule lying along y (a human fingertip, §3.7) at `centre`, base orientation
    the identity (the capsule is turned by its collision frame), rotational inertia `inertia`
    (kg m^2) about every axis, torsional friction `spinning_m` (pybullet spinningFriction:
    torque limit per N of normal force and unit friction); it touches the object and the
    tip, never the table or the arm."""
    shape = p.createCollisionShape(
        p.GEOM_CAPSULE,
        radius=spec.size[0],
        height=spec.size[1],
        collisionFrameOrientation=_Q_LYING.tolist(),
        physicsClientId=client,
    )
    body = p.createMultiBody(spec.mass_kg, shape, -1, centre.tolist(), physicsClientId=client)
    set_surface(client, body, -1, spec)
    set_group(client, body, -1, GROUP_ENV)
    p.changeDynamics(
        body,
        -1,
        localInertiaDiagonal=[inertia] * 3,
        spinningFriction=spinning_m,
        activationState=p.ACTIVATION_STATE_DISABLE_SLEEPING,
        physicsClientId=client,
    )
    return body


def table_orientation(tilt: float = APPROACH_TILT_RAD) -> np.ndarray:
    """Sensor frame pad down, finger pointing +y, tip lowered by `tilt` (rad)."""
    return quat_from_matrix(_ROT_Z90 @ rot_y(tilt))


def wall_orientation(tilt: float = APPROACH_TILT_RAD) -> np.ndarray:
    """Sensor frame pad facing +x (the wall), finger pointing down, tip leaning `tilt` in."""
    s, c = np.sin(tilt), np.cos(tilt)
    return quat_from_matrix(np.column_stack([[s, 0.0, -c], [0.0, -1.0, 0.0], [-c, 0.0, -s]]))


def approach_pose(
    spec: ObjectSpec, scene: str, centre: np.ndarray, clearance: float = APPROACH_CLEARANCE_M
) -> tuple[np.ndarray, np.ndarray]:
    """Nominal start pose of the sensor frame with the pad `clearance` m off the object.

    Table: above the top of the object centred at `centre`. Plane: beside it, level with its
    centre, on the side facing the arm. A negative clearance presses the pad in that deep.
    """
    if scene == "plane":
        x_face = centre[0] - spec.wall_depth / 2
        pos = np.array([x_face - TIP_RADIUS_M - clearance, centre[1], centre[2]])
        return pos, wall_orientation()
    top = centre[2] + spec.height / 2
    return np.array([centre[0], centre[1], top + TIP_RADIUS_M + clearance]), table_orientation()
