"""The OpenLock room in pymunk: a 5-link arm, levers on tracks, a hinged door and its push button.

The FSM decides *what may move* (locks); the physics decides *what did move*: every action
drives the arm's end effector to a target by inverse kinematics (damped least squares,
resolved-rate control of the joint velocities), grasps the lever handle with a force-limited
pivot and slides it along its track, or presses the green button, which drives the door's
hinge motor. Locked levers are pinned to the wall by an unbounded pivot and a locked door has
a zero-width rotary limit, so a locked part does not move however the arm pulls. The state
read back from the bodies (lever past half its track, door past 45 degrees) must equal the
FSM's next state; `OpenLockEnv(physics=True)` checks it on every action.

Deviation from the authors' Box2D world (REF): the arm links are kinematic (driven by the
joint controller) rather than torque-driven through PID at 500 Hz, and only the end effector
takes part in the simulation (the links do not collide); control runs at ``rate_hz`` (120).
"""

from __future__ import annotations

import math

import numpy as np
import pymunk

from howwhy.sims.openlock.core import OPEN_BIT, RoomTables
from howwhy.sims.openlock.names import NUM_POSITIONS, PUSH_DOOR
from howwhy.sims.openlock.rooms import DOOR_LENGTH, DOOR_POSE, LEVER_POSES

LINK_LENGTH = 5.0
INITIAL_JOINTS = (math.pi, math.pi / 2, math.pi / 2, 0.0, math.pi / 2)
LEVER_TRAVEL = 2.0  # track length between pulled (the spec's pose) and pushed (outwards)
BUTTON = (12.0, -3.0)  # the green button that pushes the door
DOOR_HINGE = (DOOR_POSE[0], DOOR_POSE[1] - DOOR_LENGTH / 2)
DOOR_OPEN_ANGLE = -math.pi / 2  # the door swings outwards, clockwise about its lower hinge


def forward_kinematics(joints: np.ndarray) -> np.ndarray:
    """The 6 joint points (base .. end effector) of the arm for relative joint angles."""
    absolute = np.cumsum(joints)
    steps = LINK_LENGTH * np.stack([np.cos(absolute), np.sin(absolute)], axis=1)
    return np.vstack([np.zeros(2), np.cumsum(steps, axis=0)])


def jacobian(joints: np.ndarray) -> np.ndarray:
    """d(end effector)/d(joints), shape (2, 5)."""
    absolute = np.cumsum(joints)
    dx = -LINK_LENGTH * np.sin(absolute)
    dy = LINK_LENGTH * np.cos(absolute)
    # joint j moves every link from j on: reverse cumulative sums
    return np.stack([np.cumsum(dx[::-1])[::-1], np.cumsum(dy[::-1])[::-1]])


def radial(position: int) -> np.ndarray:
    x, y, _ = LEVER_POSES[position]
    return np.array([x, y]) / math.hypot(x, y)


class PhysicsWorld:
    """One room's pymunk space; `act(state, action)` runs an action and returns the new state."""

    def __init__(
        self,
        tables: RoomTables,
        rate_hz: float = 120.0,
        damping: float = 0.01,
        grasp_force: float = 5e3,
        speed: float = 60.0,
        tolerance: float = 0.05,
    ):
        self.tables = tables
        self.dt = 1.0 / rate_hz
        self.speed = speed  # end-effector speed limit, units/s
        self.tolerance = tolerance
        self.grasp_force = grasp_force
        self.space = pymunk.Space()
        self.space.damping = damping  # fraction of velocity kept per second: levers stop at once
        self.effector = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        self.space.add(self.effector)
        self.levers, self._pins = [], [None] * NUM_POSITIONS
        for x, y, angle in LEVER_POSES:
            lever = pymunk.Body(1.0, math.inf)  # infinite moment: levers slide, never turn
            lever.position = (x, y)
            lever.angle = angle
            start = pymunk.Vec2d(x, y)
            end = start + pymunk.Vec2d(*radial(len(self.levers))) * LEVER_TRAVEL
            track = pymunk.GrooveJoint(self.space.static_body, lever, start, end, (0, 0))
            self.space.add(lever, track)
            self.levers.append(lever)
        self.door = pymunk.Body(1.0, pymunk.moment_for_segment(1.0, (0, 0), (0, DOOR_LENGTH), 0.5))
        self.door.position = DOOR_HINGE
        hinge = pymunk.PivotJoint(self.space.static_body, self.door, DOOR_HINGE)
        self.door_limit = pymunk.RotaryLimitJoint(self.space.static_body, self.door, 0.0, 0.0)
        self.door_motor = pymunk.SimpleMotor(self.space.static_body, self.door, 0.0)
        self.door_motor.max_force = 0.0
        self.space.add(self.door, hinge, self.door_limit, self.door_motor)
        self.reset()

    def reset(self, state: int = 0) -> None:
        """Arm at its initial pose, levers and door as in FSM ``state`` (0: pulled, closed)."""
        for position, lever in enumerate(self.levers):
            pin = self._pins[position]
            if pin is not None:  # pins hold a lever where it was: release them before moving it
                self.space.remove(pin)
                self._pins[position] = None
            travel = LEVER_TRAVEL if state >> position & 1 else 0.0
            lever.position = tuple(np.array(LEVER_POSES[position][:2]) + radial(position) * travel)
            lever.velocity = (0, 0)
        self.door.angle = DOOR_OPEN_ANGLE if state & OPEN_BIT else 0.0
        self.door.angular_velocity = 0.0
        self.joints = np.array(INITIAL_JOINTS)
        self.effector.position = tuple(forward_kinematics(self.joints)[-1])
        self.effector.velocity = (0, 0)
        self._door_unlocked = bool(self.tables.door_unlocked[state])

    def lever_travel(self, position: int) -> float:
        """How far lever ``position`` is along its track (0 pulled .. LEVER_TRAVEL pushed)."""
        offset = np.array(self.levers[position].position) - LEVER_POSES[position][:2]
        return float(offset @ radial(position))

    def read_state(self) -> int:
        """The FSM state the bodies are in."""
        state = 0
        for position in range(NUM_POSITIONS):
            if self.lever_travel(position) > LEVER_TRAVEL / 2:
                state |= 1 << position
        if self.door.angle < DOOR_OPEN_ANGLE / 2:
            state |= OPEN_BIT
        return state

    def _apply_locks(self, state: int) -> None:
        """Pin every lever the FSM holds still at ``state``; set the door's lock."""
        free = self.tables.changed[state]
        for position, lever in enumerate(self.levers):
            movable = bool(free[position] or free[position + NUM_POSITIONS])
            pin = self._pins[position]
            if movable and pin is not None:
                self.space.remove(pin)
                self._pins[position] = None
            elif not movable and pin is None:
                pin = pymunk.PivotJoint(self.space.static_body, lever, lever.position)
                self.space.add(pin)
                self._pins[position] = pin
        self._door_unlocked = bool(self.tables.door_unlocked[state])
        self.door_limit.min = DOOR_OPEN_ANGLE if self._door_unlocked else 0.0

    def _move_effector(self, target, max_steps: int = 400) -> None:
        """Resolved-rate IK: joint velocities by damped least squares toward ``target``."""
        target = np.asarray(target, dtype=float)
        damping = 0.1**2 * np.eye(2)
        step = self.speed * self.dt
        effector = forward_kinematics(self.joints)[-1]
        for _ in range(max_steps):
            error = target - effector
            distance = math.hypot(*error)
            if distance < self.tolerance:
                break
            velocity = error * (min(1.0, step / distance) / self.dt)
            j = jacobian(self.joints)
            self.joints = (
                self.joints + (j.T @ np.linalg.solve(j @ j.T + damping, velocity)) * self.dt
            )
            reached = forward_kinematics(self.joints)[-1]
            self.effector.velocity = tuple((reached - effector) / self.dt)
            self.space.step(self.dt)
            self.effector.position = tuple(reached)
            effector = reached
        self.effector.velocity = (0, 0)

    def _settle(self, steps: int = 6) -> None:
        for _ in range(steps):
            self.space.step(self.dt)

    def act(self, state: int, action: int) -> int:
        """Run ``action`` from FSM ``state`` in the world; return the state the bodies reach."""
        self._apply_locks(state)
        if action == PUSH_DOOR:
            self._move_effector(BUTTON)
            if self._door_unlocked:  # the button drives the hinge motor; a locked door ignores it
                # pymunk's rate is the static body's spin minus the door's: > 0 turns it clockwise
                self.door_motor.rate, self.door_motor.max_force = 10.0, 1e5
                for _ in range(int(0.6 / self.dt)):
                    self.space.step(self.dt)
                    if self.door.angle <= DOOR_OPEN_ANGLE + 1e-3:
                        break
                self.door_motor.max_force = 0.0
            return self.read_state()
        position = action % NUM_POSITIONS
        lever = self.levers[position]
        self._move_effector(lever.position)
        grasp = pymunk.PivotJoint(self.effector, lever, (0, 0), (0, 0))
        grasp.max_force = self.grasp_force
        self.space.add(grasp)
        end = LEVER_TRAVEL if action < NUM_POSITIONS else 0.0
        self._move_effector(np.array(LEVER_POSES[position][:2]) + radial(position) * end)
        self._settle()  # the handle catches up with the stopped effector before release
        self.space.remove(grasp)
        lever.velocity = (0, 0)
        return self.read_state()

    def scene(self) -> dict:
        """What the renderer draws: lever, arm, door and lock positions."""
        hinge = np.array(DOOR_HINGE)
        tip = hinge + DOOR_LENGTH * np.array(
            [-math.sin(self.door.angle), math.cos(self.door.angle)]
        )
        return {
            "levers": [tuple(lever.position) for lever in self.levers],
            "arm": forward_kinematics(self.joints),
            "door": (hinge, tip),
            "door_locked": not bool(self.tables.door_unlocked[self.read_state()]),
        }


def resting_scene(tables: RoomTables, state: int) -> dict:
    """The scene of FSM ``state`` without simulation: levers at their ends, arm at rest."""
    levers = []
    for position in range(NUM_POSITIONS):
        travel = LEVER_TRAVEL if state >> position & 1 else 0.0
        levers.append(tuple(np.array(LEVER_POSES[position][:2]) + radial(position) * travel))
    angle = DOOR_OPEN_ANGLE if state & OPEN_BIT else 0.0
    hinge = np.array(DOOR_HINGE)
    tip = hinge + DOOR_LENGTH * np.array([-math.sin(angle), math.cos(angle)])
    return {
        "levers": levers,
        "arm": forward_kinematics(np.array(INITIAL_JOINTS)),
        "door": (hinge, tip),
        "door_locked": not bool(tables.door_unlocked[state]),
    }
