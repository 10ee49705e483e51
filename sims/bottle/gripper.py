"""The project's two-finger gripper on a gantry (x, y, z, wrist yaw) as URDF text.

Joint order (pybullet indices): 0 x, 1 y, 2 z, 3 wrist yaw, 4 left finger, 5 right finger.
A finger joint's value is the distance of that finger's inner face from the palm axis, so the
gripper opening is the sum of the two. The palm's underside sits at the z joint's value.
"""

from __future__ import annotations

from dataclasses import dataclass

X, Y, Z, YAW, FINGER_LEFT, FINGER_RIGHT = range(6)
FINGERS = (FINGER_LEFT, FINGER_RIGHT)
CARRIAGE_MASS = 0.3
PALM_MASS = 0.2
FINGER_MASS = 0.05
FINGER_THICKNESS = 0.010
FINGER_WIDTH = 0.022
FINGER_LENGTH = 0.016
FINGER_OPEN = 0.055  # each finger's inner face at full opening (m)
PALM_SIZE = (0.14, 0.04, 0.010)
# Everything the z joint carries; its motor force minus this weight is the axial force.
Z_CARRIED_MASS = CARRIAGE_MASS / 3 + PALM_MASS + 2 * FINGER_MASS


@dataclass(frozen=True)
class GripperGains:
    """Motor force limits of one embodiment (N, N m): they decide what each action can do."""

    xy_force: float = 40.0
    z_force: float = 80.0
    push_force: float = 45.0  # z force limit while pushing down
    yaw_torque: float = 3.0
    grasp_force: float = 15.0  # the grasp's second set-point: most squeeze (and palm press)
    contact_force: float = 4.0  # the grasp's first set-point: close gently until contact
    grasp_closure: float = 0.001  # m fingers and palm close past contact at the second set-point
    pinch_force: float = 45.0
    open_force: float = 20.0


def _inertial(mass: float) -> str:
    i = mass * 1e-3
    return (
        f'<inertial><mass value="{mass}"/>'
        f'<inertia ixx="{i}" iyy="{i}" izz="{i}" ixy="0" ixz="0" iyz="0"/></inertial>'
    )


def _box(size, xyz, rgba) -> str:
    geometry = f'<geometry><box size="{size[0]} {size[1]} {size[2]}"/></geometry>'
    origin = f'<origin xyz="{xyz[0]} {xyz[1]} {xyz[2]}"/>'
    return (
        f'<visual>{origin}{geometry}<material name="c{rgba}"><color rgba="{rgba}"/></material>'
        f"</visual><collision>{origin}{geometry}</collision>"
    )


def _joint(name, kind, parent, child, axis, low, high):
    return (
        f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="0 0 0"/><axis xyz="{axis}"/>'
        f'<limit lower="{low}" upper="{high}" effort="1000" velocity="5"/></joint>'
    )


def gripper_urdf() -> str:
    """Write the URDF of the gantry gripper (load with useFixedBase=True).

    Returns
    -------
    str
        The URDF text.
    """
    palm_z = PALM_SIZE[2] / 2
    finger_x = FINGER_THICKNESS / 2
    finger_z = -FINGER_LENGTH / 2
    links = [
        f'<link name="frame">{_inertial(0.0)}</link>',
        f'<link name="x_carriage">{_inertial(CARRIAGE_MASS / 3)}</link>',
        f'<link name="y_carriage">{_inertial(CARRIAGE_MASS / 3)}</link>',
        f'<link name="z_carriage">{_inertial(CARRIAGE_MASS / 3)}</link>',
        f'<link name="palm">{_inertial(PALM_MASS)}'
        f"{_box(PALM_SIZE, (0, 0, palm_z), '0.3 0.3 0.3 1')}</link>",
        f'<link name="finger_left">{_inertial(FINGER_MASS)}'
        f"{_box((FINGER_THICKNESS, FINGER_WIDTH, FINGER_LENGTH), (finger_x, 0, finger_z), '0.2 0.8 0.2 1')}"  # noqa: E501
        "</link>",
        f'<link name="finger_right">{_inertial(FINGER_MASS)}'
        f"{_box((FINGER_THICKNESS, FINGER_WIDTH, FINGER_LENGTH), (-finger_x, 0, finger_z), '0.2 0.8 0.2 1')}"  # noqa: E501
        "</link>",
    ]
    joints = [
        _joint("x", "prismatic", "frame", "x_carriage", "1 0 0", -1, 1),
        _joint("y", "prismatic", "x_carriage", "y_carriage", "0 1 0", -1, 1),
        _joint("z", "prismatic", "y_carriage", "z_carriage", "0 0 1", 0, 1),
        _joint("yaw", "revolute", "z_carriage", "palm", "0 0 1", -20, 20),
        _joint("finger_left", "prismatic", "palm", "finger_left", "1 0 0", 0, FINGER_OPEN),
        _joint("finger_right", "prismatic", "palm", "finger_right", "-1 0 0", 0, FINGER_OPEN),
    ]
    return f'<robot name="gripper">{"".join(links)}{"".join(joints)}</robot>'
