"""The Mitsubishi PA-10 7-DOF arm with a BioTac fingertip, from its DH table (docs/design.md §5).

The URDF is generated from primitives (cylinders, spheres, a capsule), no meshes. URDF link i
(pybullet joint index i-1) is DH frame i-1 turned by q_i about its z axis; the fixed part
Tz(d_i) Rx(alpha_i) of the standard DH transform becomes the origin of the next joint. A short
mount on the flange carries the fingertip link, whose frame IS the BioTac sensor frame: +x
toward the tip, pad on -z, the centre of the tip cap at the origin (constants.py,
docs/design.md §6).
"""

from __future__ import annotations

import numpy as np

from slipguard.constants import TIP_CYLINDER_M, TIP_RADIUS_M

# Standard DH of the PA-10 (ARTE robots/MITSUBISHI/PA-10_7DOF; docs/design.md §5), a = 0,
# theta = q + DH_THETA_OFFSET. With these alphas and theta2 = q2 the upper arm hangs down at
# q = 0 and the S2 limit (91 deg) would keep it below the shoulder; ARTE adds pi/2 (zero pose
# horizontal). The offset pi makes q = 0 the upright pose of the real arm and of pa10_moveit,
# about which the joint limits are given, so elbow-up postures sit far from the S2 limit.
DH_THETA_OFFSET = np.array([0.0, np.pi, 0.0, 0.0, 0.0, 0.0, 0.0])
DH_D = np.array([0.315, 0.0, 0.45, 0.0, 0.5, 0.0, 0.08])
DH_ALPHA = np.array([np.pi / 2, np.pi / 2, -np.pi / 2, np.pi / 2, -np.pi / 2, np.pi / 2, 0.0])
JOINT_NAMES = ("S1", "S2", "S3", "E1", "E2", "W1", "W2")
JOINT_LIMITS = np.deg2rad([177.0, 91.0, 174.0, 137.0, 255.0, 165.0, 255.0])
N_JOINTS = 7

# Primitive geometry: (radius m, mass kg) of each moving link, plausible for a ~40 kg arm.
_LINK_RADIUS = (0.07, 0.08, 0.06, 0.065, 0.05, 0.045, 0.035)
_LINK_MASS = (8.0, 6.0, 5.0, 3.5, 3.0, 1.5, 0.5)
_BASE_HEIGHT = 0.05
MOUNT_LENGTH_M = 0.10  # flange to the back of the BioTac: keeps the flange clear of surfaces
MOUNT_RADIUS_M = 0.006  # thinner than the tip, so a pad-down finger touches with the tip only
MOUNT_MASS_KG = 0.15
TIP_MASS_KG = 0.03
MOUNT_LINK = 7  # pybullet link index of the mount (its frame is DH frame 7, the flange)
TIP_LINK = 8  # pybullet link index of the fingertip (the sensor frame)

# Sensor axes in the flange frame: the finger continues the tool axis (x_s = z_f), pad -z_s.
_R_FLANGE_SENSOR = np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])
_SENSOR_OFFSET_M = MOUNT_LENGTH_M + TIP_CYLINDER_M + TIP_RADIUS_M  # flange to tip-cap centre


def dh_transform(theta: float, d: float, alpha: float) -> np.ndarray:
    """4x4 standard DH transform Rz(theta) Tz(d) Rx(alpha) (a = 0)."""
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, 0.0],
            [st, ct * ca, -ct * sa, 0.0],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def flange_to_sensor() -> np.ndarray:
    """4x4 pose of the sensor frame in the flange frame (DH frame 7)."""
    t = np.eye(4)
    t[:3, :3] = _R_FLANGE_SENSOR
    t[2, 3] = _SENSOR_OFFSET_M
    return t


def dh_frames(q: np.ndarray) -> np.ndarray:
    """(8, 4, 4) poses of DH frames 0..7 in the base frame for joint angles q (rad)."""
    q = np.asarray(q, dtype=float)
    if q.shape != (N_JOINTS,):
        raise ValueError(f"joint vector has shape {q.shape}, expected ({N_JOINTS},)")
    frames = np.empty((N_JOINTS + 1, 4, 4))
    frames[0] = np.eye(4)
    for i in range(N_JOINTS):
        theta = q[i] + DH_THETA_OFFSET[i]
        frames[i + 1] = frames[i] @ dh_transform(theta, DH_D[i], DH_ALPHA[i])
    return frames


def forward_kinematics(q: np.ndarray) -> np.ndarray:
    """4x4 pose of the BioTac sensor frame in the base frame, from the DH table."""
    return dh_frames(q)[-1] @ flange_to_sensor()


def _rot_x(a: float) -> np.ndarray:
    """3x3 rotation about x."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_z(a: float) -> np.ndarray:
    """3x3 rotation about z."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rpy(r: np.ndarray) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw of a rotation matrix (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    pitch = float(np.arcsin(-np.clip(r[2, 0], -1.0, 1.0)))
    if abs(np.cos(pitch)) > 1e-9:
        return float(np.arctan2(r[2, 1], r[2, 2])), pitch, float(np.arctan2(r[1, 0], r[0, 0]))
    return float(np.arctan2(-r[1, 2], r[1, 1])), pitch, 0.0


def _cylinder_inertia(m: float, r: float, h: float) -> tuple[float, float, float]:
    """Principal moments of a solid cylinder along z."""
    side = m * (3.0 * r * r + h * h) / 12.0
    return side, side, 0.5 * m * r * r


def _link_xml(name: str, mass: float, geom: str, z0: float, length: float, r: float) -> str:
    """A URDF link whose geometry (cylinder or sphere) spans z0..z0+length on its z axis."""
    zc = z0 + 0.5 * length
    if geom == "sphere":
        i = (0.4 * mass * r * r,) * 3
        shape = f'<sphere radius="{r}"/>'
    else:
        i = _cylinder_inertia(mass, r, length)
        shape = f'<cylinder radius="{r}" length="{length}"/>'
    body = f'<origin xyz="0 0 {zc}"/><geometry>{shape}</geometry>'
    return (
        f'<link name="{name}"><inertial><origin xyz="0 0 {zc}"/><mass value="{mass}"/>'
        f'<inertia ixx="{i[0]}" iyy="{i[1]}" izz="{i[2]}" ixy="0" ixz="0" iyz="0"/></inertial>'
        f"<visual>{body}</visual><collision>{body}</collision></link>"
    )


def _tip_xml() -> str:
    """The BioTac link: a capsule along sensor +x, tip-cap centre at the origin (docs/design.md §6).

    Its inertial frame is the link frame, so pybullet's link position, velocity and IK target
    all refer to the sensor frame itself.
    """
    r, c = TIP_RADIUS_M, TIP_CYLINDER_M
    shape = (
        f'<origin xyz="{-0.5 * c} 0 0" rpy="0 {np.pi / 2} 0"/>'
        f'<geometry><capsule radius="{r}" length="{c}"/></geometry>'
    )
    i = 0.4 * TIP_MASS_KG * r * r
    return (
        f'<link name="biotac"><inertial><origin xyz="0 0 0"/><mass value="{TIP_MASS_KG}"/>'
        f'<inertia ixx="{i}" iyy="{i}" izz="{i}" ixy="0" ixz="0" iyz="0"/></inertial>'
        f"<visual>{shape}</visual><collision>{shape}</collision></link>"
    )


def _joint_xml(name: str, kind: str, parent: str, child: str, xyz, rpy, limit: float) -> str:
    """A URDF joint; revolute joints turn about their local z."""
    x = " ".join(f"{v:.12g}" for v in xyz)
    a = " ".join(f"{v:.12g}" for v in rpy)
    extra = (
        f'<axis xyz="0 0 1"/><limit lower="{-limit}" upper="{limit}" effort="1000" velocity="3.0"/>'
        if kind == "revolute"
        else ""
    )
    return (
        f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{x}" rpy="{a}"/>{extra}</joint>'
    )


def pa10_urdf() -> str:
    """URDF text of the PA-10 with its mount and BioTac fingertip, built from the DH table."""
    parts = ['<?xml version="1.0"?><robot name="pa10_biotac">']
    parts.append(_link_xml("base", 10.0, "cylinder", 0.0, _BASE_HEIGHT, 0.1))
    parent = "base"
    for i in range(N_JOINTS):
        link = f"link{i + 1}"
        d = DH_D[i]
        if d > 0:
            z0 = _BASE_HEIGHT if i == 0 else 0.0
            parts.append(_link_xml(link, _LINK_MASS[i], "cylinder", z0, d - z0, _LINK_RADIUS[i]))
        else:
            parts.append(_link_xml(link, _LINK_MASS[i], "sphere", 0.0, 0.0, _LINK_RADIUS[i]))
        xyz = (0.0, 0.0, DH_D[i - 1] if i > 0 else 0.0)
        origin = _rot_x(DH_ALPHA[i - 1] if i > 0 else 0.0) @ _rot_z(DH_THETA_OFFSET[i])
        parts.append(
            _joint_xml(JOINT_NAMES[i], "revolute", parent, link, xyz, _rpy(origin), JOINT_LIMITS[i])
        )
        parent = link
    parts.append(_link_xml("mount", MOUNT_MASS_KG, "cylinder", 0.0, MOUNT_LENGTH_M, MOUNT_RADIUS_M))
    parts.append(
        _joint_xml(
            "flange", "fixed", parent, "mount", (0.0, 0.0, DH_D[-1]), (DH_ALPHA[-1], 0.0, 0.0), 0.0
        )
    )
    parts.append(_tip_xml())
    offset = flange_to_sensor()
    parts.append(
        _joint_xml(
            "tip_mount", "fixed", "mount", "biotac", offset[:3, 3], _rpy(offset[:3, :3]), 0.0
        )
    )
    parts.append("</robot>")
    return "".join(parts)
