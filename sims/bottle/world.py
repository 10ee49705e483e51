"""The pybullet bottle world: a gantry gripper, one bottle with a real lock, 10 action controllers.

The world knows nothing of planners. A caller picks an action; ``BottleWorld.execute`` (or
``BottleWorld.frames``, one physics frame at a time) drives the gripper's motors through that
action's controller and records the robot's sensors every frame. Whether the action achieves
anything is up to the physics: twisting a locked pinch cap stalls the wrist (or the fingers
slip), twisting an unpushed push cap turns its shell over the ratchet without the thread,
pulling a cap whose thread still holds lifts nothing.

Sensors per frame: gripper opening (1, m) and the gripper force vector (3, N) in the palm frame:
``[squeeze, tangential, axial]`` = the fingers' mean closing force, the wrist's twist torque over
a fixed 3 cm lever arm, and the z motor's force minus the carried weight (negative = pushing
down, positive = pulling up). The robot's 4-d post-condition of an action is the mean of its
last ``post_frames`` (10, section 2.2.1) frames of ``[opening, squeeze, tangential, axial]``.

The grasp feels the lock (the cap's "haptic signature"). The hand closes on the cap through two
set-points: first gently, the fingers at ``contact_force`` until they touch and the palm down to
the cap's top; then the fingers ``grasp_closure`` further and the palm as far down, each with at
most ``grasp_force``. A rigid cap stops both, so the motors saturate: the squeeze reads
``grasp_force`` and the axial channel the palm's full press. A pinch cap's sprung tabs give
under the fingers (the squeeze reads only the tabs' spring force); a push cap's shell gives
under the palm (the axial channel reads only its spring's force at the shell's travel). So the
squeeze and axial channels of a grasp's post-condition carry the lock's give, whatever the
cap's diameter. The push cap's mechanism (spring, drive lugs, ratchet) and
its sources are in ``howwhy.sims.bottle.bottles``.
"""

from __future__ import annotations

import atexit
import os
import shutil
import sys
import tempfile
import zlib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from howwhy.sims.bottle import gripper as g
from howwhy.sims.bottle.bottles import LINK_INERTIA, BottleSpec, bottle_urdf, get_bottle
from howwhy.sims.bottle.names import ACTIONS


@contextmanager
def _quiet_c_output():
    """Keep pybullet's import and connect off fds 1 and 2, where a command's JSON and progress go.

    pybullet's C code writes past Python's streams (its build banner, to fd 2, on import); a
    failure still arrives as a Python exception.
    """
    sys.stdout.flush()
    sys.stderr.flush()
    saved = {fd: os.dup(fd) for fd in (1, 2)}
    try:
        with open(os.devnull, "w") as devnull:
            for fd in saved:
                os.dup2(devnull.fileno(), fd)
            yield
    finally:
        for fd, copy in saved.items():
            os.dup2(copy, fd)
            os.close(copy)


with _quiet_c_output():
    import pybullet
    from pybullet_utils import bullet_client

TWIST, LIFT, PRESS, RATCHET, TAB_LEFT, TAB_RIGHT = range(6)  # bottles.bottle_urdf's joints
CAP_LINK = RATCHET  # the link the hand touches: a push cap's shell, any other cap whole
DRIVE_TORQUE = 50.0  # N m the meshed drive lugs of a pushed-in shell transmit
RATCHET_DAMPING = 1e-3  # N m s/rad on the shell's ramps (stable at the shell's inertia)
GRIPPER_JOINTS = [g.X, g.Y, g.Z, g.YAW, g.FINGER_LEFT, g.FINGER_RIGHT]
TIME_STEP = 1.0 / 240.0
LEVER_ARM = 0.03  # m: converts the wrist's twist torque into a tangential force
HOME_HEIGHT = 0.06  # m above the cap top where an episode starts
PALM_GAP = 0.003  # m between the palm and the cap top after approach
# Frames per action (at 240 Hz): long enough for the motors to settle.
ACTION_FRAMES = {
    "approach": 120,
    "grasp": 125,
    "push": 70,
    "pinch": 60,
    "twist": 130,
    "unpush": 50,
    "unpinch": 40,
    "ungrasp": 40,
    "move": 80,
    "pull": 90,
}
TWIST_TURN = 1.5  # rad the wrist turns per twist action
PUSH_DEPTH = 0.014  # m below the approach height the push controller aims for
PULL_HEIGHT = 0.06  # m the pull controller lifts
# The grasp's frames: the palm comes down first (25 frames: fingers sliding down a cap's side
# would drag a push cap's shell down, or hold the palm off a rigid top, by friction), then the
# fingers close at the first (contact) set-point (60), then both hold the second set-point (40).
GRASP_SEAT_SHARE = 0.2
GRASP_CONTACT_SHARE = 0.68


@dataclass(frozen=True)
class Variation:
    """Per-run variation, all drawn from the episode seed (0 turns a source off).

    Attributes
    ----------
    position_noise : float
        The std of the bottle's xy placement (m).
    yaw_noise : float
        The std of the bottle's yaw (rad).
    perception_noise : float
        The std of the robot's estimate of the cap position (m).
    perception_yaw_noise : float
        The std of its estimate of the cap's yaw (rad).
    friction_spread : float
        Finger and cap friction are scaled by U(1 - s, 1 + s).
    force_noise : float
        The std of the force sensor's noise (N).
    opening_noise : float
        The std of the opening sensor's noise (m).
    """

    position_noise: float = 0.002  # std of the bottle's xy placement (m)
    yaw_noise: float = 0.05  # std of the bottle's yaw (rad)
    perception_noise: float = 0.001  # std of the robot's estimate of the cap position (m)
    perception_yaw_noise: float = 0.04  # std of its estimate of the cap's yaw (rad)
    friction_spread: float = 0.15  # finger and cap friction scaled by U(1 - s, 1 + s)
    force_noise: float = 0.3  # std of force sensor noise (N)
    opening_noise: float = 0.0003  # std of opening sensor noise (m)


@dataclass
class Frame:
    """One physics frame of sensor readings.

    Attributes
    ----------
    index : int
        The frame number within the episode.
    action : str
        The action being executed.
    opening : float
        The gripper opening (m).
    force : numpy.ndarray
        (3,) squeeze, tangential, axial (N).
    """

    index: int  # frame number within the episode
    action: str
    opening: float
    force: np.ndarray  # (3,) squeeze, tangential, axial (N)


@dataclass
class ActionRecord:
    """What one executed action left behind (its sensor trace and post-condition).

    Attributes
    ----------
    action : str
        The action.
    opening : numpy.ndarray
        The opening per frame, (frames,).
    force : numpy.ndarray
        The force vector per frame, (frames, 3).
    post_condition : numpy.ndarray
        (4,) the mean of the last ``post_frames`` frames of [opening, squeeze, tangential,
        axial].
    cap_turn : float
        The cap's twist angle after the action (rad).
    cap_lift : float
        The cap's lift after the action (m).
    """

    action: str
    opening: np.ndarray  # (frames,)
    force: np.ndarray  # (frames, 3)
    post_condition: np.ndarray  # (4,) mean of the last post_frames frames
    cap_turn: float  # the cap's twist angle after the action (rad)
    cap_lift: float  # the cap's lift after the action (m)


@dataclass
class _Targets:
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    yaw: float = 0.0
    finger: float = g.FINGER_OPEN  # finger joint target
    finger_pair: tuple[float, float] | None = None  # per-finger targets (the grasp's closure)
    finger_force: float = 20.0
    z_force: float = 80.0


_URDF_DIR: Path | None = None


def _urdf_file(text: str) -> str:
    """Write a generated URDF to a file once per process (pybullet loads URDF from files)."""
    global _URDF_DIR
    if _URDF_DIR is None:
        _URDF_DIR = Path(tempfile.mkdtemp(prefix="howwhy-bottle-"))
        atexit.register(shutil.rmtree, _URDF_DIR, True)
    path = _URDF_DIR / f"{zlib.crc32(text.encode()):08x}.urdf"
    if not path.exists():
        path.write_text(text)
    return str(path)


@dataclass
class BottleWorld:
    """One bottle and the gripper in a headless (DIRECT) pybullet world.

    Attributes
    ----------
    bottle : BottleSpec or str or int
        The bottle, or its name or index (``get_bottle``); a ``BottleSpec`` after construction.
    variation : Variation
        The per-run variation.
    gains : GripperGains
        The embodiment's motor limits (the robot's by default; the demonstration generator
        uses a human hand's).
    post_frames : int
        N of the post-condition mean, at least 1.
    seed : int
        The episode seed (``reset`` changes it).

    Raises
    ------
    ValueError
        When ``post_frames`` is below 1.
    KeyError
        When the bottle is unknown.
    """

    bottle: BottleSpec | str | int
    variation: Variation = field(default_factory=Variation)
    gains: g.GripperGains = field(default_factory=g.GripperGains)
    post_frames: int = 10
    seed: int = 0

    def __post_init__(self):
        """Resolve the bottle, connect a DIRECT pybullet client and build the scene."""
        if not isinstance(self.bottle, BottleSpec):
            self.bottle = get_bottle(self.bottle)
        if self.post_frames < 1:
            raise ValueError(f"post_frames must be at least 1, got {self.post_frames}")
        with _quiet_c_output():
            self._client = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
        self.reset(self.seed)

    # ----------------------------------------------------------------- episode
    def reset(self, seed: int | None = None) -> None:
        """Rebuild the scene with this seed's bottle pose, friction and sensor noise.

        Parameters
        ----------
        seed : int, optional
            The new episode seed; None: keep ``seed``.
        """
        if seed is not None:
            self.seed = int(seed)
        spec, v = self.bottle, self.variation
        self._rng = np.random.default_rng(self.seed)
        rng = self._rng
        c = self._client
        c.resetSimulation()
        c.setGravity(0, 0, -9.81)
        c.setTimeStep(TIME_STEP)
        self._bottle_xy = rng.normal(0.0, v.position_noise, 2) if v.position_noise else np.zeros(2)
        self._bottle_yaw = spec.tab_angle + (rng.normal(0, v.yaw_noise) if v.yaw_noise else 0.0)
        orientation = c.getQuaternionFromEuler((0, 0, self._bottle_yaw))
        self.bottle_id = c.loadURDF(
            _urdf_file(bottle_urdf(spec)),
            basePosition=(*self._bottle_xy, 0.0),
            baseOrientation=orientation,
            useFixedBase=True,
        )
        self.gripper_id = c.loadURDF(_urdf_file(g.gripper_urdf()), useFixedBase=True)
        spread = v.friction_spread
        finger_mu, cap_mu = (1.0 + rng.uniform(-spread, spread, 2)) if spread else (1.0, 1.0)
        for finger in g.FINGERS:
            c.changeDynamics(self.gripper_id, finger, lateralFriction=float(finger_mu))
        cap_links = [CAP_LINK] + ([TAB_LEFT, TAB_RIGHT] if spec.lock == "pinch" else [])
        for link in cap_links:
            c.changeDynamics(
                self.bottle_id, link, lateralFriction=float(cap_mu * spec.cap_friction)
            )
        for link in (TWIST, LIFT, PRESS):  # bottles.LINK_INERTIA says why
            c.changeDynamics(self.bottle_id, link, localInertiaDiagonal=(LINK_INERTIA,) * 3)
        # Joint motors default to a velocity motor; turn them off so torque control acts.
        bottle_joints = list(range(c.getNumJoints(self.bottle_id)))
        c.setJointMotorControlArray(
            self.bottle_id,
            bottle_joints,
            pybullet.VELOCITY_CONTROL,
            forces=[0.0] * len(bottle_joints),
        )
        self._bottle_joints = bottle_joints
        cap_top = spec.body_height + spec.cap_height
        # The robot perceives the cap slightly off (vision is not part of this study).
        seen_xy = self._bottle_xy + (
            rng.normal(0, v.perception_noise, 2) if v.perception_noise else 0.0
        )
        seen_yaw = self._bottle_yaw + (
            rng.normal(0, v.perception_yaw_noise) if v.perception_yaw_noise else 0.0
        )
        self._reference = _Targets(
            float(seen_xy[0]), float(seen_xy[1]), cap_top + PALM_GAP, float(seen_yaw)
        )
        self._targets = _Targets(
            self._reference.x, self._reference.y, cap_top + HOME_HEIGHT, self._reference.yaw
        )
        for joint, value in zip(
            (g.X, g.Y, g.Z, g.YAW, g.FINGER_LEFT, g.FINGER_RIGHT),
            (
                self._targets.x,
                self._targets.y,
                self._targets.z,
                self._targets.yaw,
                g.FINGER_OPEN,
                g.FINGER_OPEN,
            ),
            strict=True,
        ):
            c.resetJointState(self.gripper_id, joint, value)
        self._hold_angle = 0.0
        self._unpushed = (self._reference.z, self.gains.z_force)  # hold before the last push
        self._notch = 0.0  # ratchet angle of the notch the shell's spring members sit in
        self._drive_angle = 0.0  # ratchet angle at which the drive lugs last meshed
        self.ratchet_clicks = 0  # ramps the shell's spring members have snapped over
        self.frame_count = 0
        self.history: list[ActionRecord] = []
        self._last_sensors = (2 * g.FINGER_OPEN, np.zeros(3))
        for _ in range(20):  # let the springs settle before the first action
            self._physics_step()

    def close(self) -> None:
        """Disconnect the pybullet client."""
        self._client.disconnect()

    def __enter__(self):
        """Return the world, for ``with BottleWorld(...) as world``."""
        return self

    def __exit__(self, *exc):
        """Close the world."""
        self.close()

    # ----------------------------------------------------------------- state
    @property
    def cap_turn(self) -> float:
        """How far the cap has been unscrewed (rad)."""
        return float(self._client.getJointState(self.bottle_id, TWIST)[0])

    @property
    def cap_lift(self) -> float:
        """How far the cap has been lifted (m)."""
        return float(self._client.getJointState(self.bottle_id, LIFT)[0])

    @property
    def press_travel(self) -> float:
        """How far a push cap's shell is pressed down (m; 0 on a one-piece cap)."""
        return float(-self._client.getJointState(self.bottle_id, PRESS)[0])

    @property
    def ratchet_turn(self) -> float:
        """How far a push cap's shell has turned on its inner cap (rad; 0 on a one-piece cap)."""
        return float(self._client.getJointState(self.bottle_id, RATCHET)[0])

    def tab_travel(self) -> tuple[float, float]:
        """Return how far each pinch tab is pressed in.

        Returns
        -------
        tuple of (float, float)
            The left and right tabs' travel (m); (0, 0) on a bottle without tabs.
        """
        if self.bottle.lock != "pinch":
            return (0.0, 0.0)
        states = self._client.getJointStates(self.bottle_id, [TAB_LEFT, TAB_RIGHT])
        return (float(states[0][0]), float(states[1][0]))

    def lugs_engaged(self) -> bool:
        """Tell whether the lock's lugs hold the twist joint right now (from the joint positions).

        Returns
        -------
        bool
            True while the lock holds.
        """
        return self._engaged(self.press_travel, self.cap_turn, self.tab_travel())

    def _engaged(self, press_travel: float, turn: float, tabs: tuple[float, float]) -> bool:
        spec = self.bottle
        if spec.lock == "push":
            return press_travel < spec.press_threshold
        if spec.lock == "pinch":
            return turn < spec.pinch_span and min(tabs) < spec.tab_threshold
        return False

    @property
    def success(self) -> bool:
        """The task's goal: the cap is off the bottle."""
        return self.cap_lift >= self.bottle.off_height

    def gripper_force(self) -> np.ndarray:
        """Return the latest force vector, as the sensor reads it.

        Returns
        -------
        numpy.ndarray
            [squeeze, tangential, axial] (N).
        """
        return self._last_sensors[1].copy()

    def gripper_pose(self) -> np.ndarray:
        """Return the palm's pose.

        Returns
        -------
        numpy.ndarray
            [x, y, z, yaw] (z = the palm's underside).
        """
        states = self._client.getJointStates(self.gripper_id, [g.X, g.Y, g.Z, g.YAW])
        return np.array([s[0] for s in states])

    # ----------------------------------------------------------------- physics
    def _apply_mechanism(self) -> None:
        """Apply the lock's mechanism for one frame.

        The push cap's spring and ratchet, the pinch tabs' springs, the lugs' hold on the
        thread, the thread's hold on the lift.
        """
        c, spec, bid = self._client, self.bottle, self.bottle_id
        state = c.getJointStates(self.bottle_id, self._bottle_joints)
        press = state[PRESS][0]
        tabs = (0.0, 0.0)
        if spec.lock == "push":
            force = spec.press_preload + spec.press_stiffness * (-press) - 5.0 * state[PRESS][1]
            c.setJointMotorControl2(bid, PRESS, pybullet.TORQUE_CONTROL, force=force)
        if spec.lock == "pinch":
            tabs = (state[TAB_LEFT][0], state[TAB_RIGHT][0])
            forces = [-(0.5 + spec.tab_stiffness * s[0]) - 2.0 * s[1] for s in state[TAB_LEFT:]]
            c.setJointMotorControlArray(
                bid, [TAB_LEFT, TAB_RIGHT], pybullet.TORQUE_CONTROL, forces=forces
            )
        turn = state[TWIST][0]
        engaged = self._engaged(-press, turn, tabs)
        if spec.lock == "push":
            self._work_ratchet(*state[RATCHET][:2], driven=not engaged)
        if engaged:
            # Pinch lugs against the teeth, or a push cap's seated inner cap (which the ratchet
            # cannot turn): the thread holds its angle up to lock_torque.
            self._hold_joint(TWIST, self._hold_angle, spec.lock_torque)
        else:
            self._hold_angle = turn
            c.setJointMotorControl2(
                bid, TWIST, pybullet.VELOCITY_CONTROL, targetVelocity=0.0, force=spec.thread_torque
            )
        if turn < spec.unscrew_angle:
            c.setJointMotorControl2(
                bid, LIFT, pybullet.POSITION_CONTROL, targetPosition=0.0, force=500.0
            )
        else:
            c.setJointMotorControl2(
                bid, LIFT, pybullet.VELOCITY_CONTROL, targetVelocity=0.0, force=0.05
            )

    def _hold_joint(self, joint: int, angle: float, torque: float, gain: float = 1.0) -> None:
        """Hold a bottle joint at ``angle`` with a position motor of at most ``torque``."""
        self._client.setJointMotorControl2(
            self.bottle_id,
            joint,
            pybullet.POSITION_CONTROL,
            targetPosition=angle,
            force=torque,
            positionGain=gain,
            velocityGain=1.0,
        )

    def _work_ratchet(self, angle: float, velocity: float, driven: bool) -> None:
        """Work a push cap's shell on its inner cap.

        Meshed drive lugs while pushed in; otherwise spring members on ramps, resisting the
        opening turn in proportion to how far up the ramp they are (up to ``ratchet_torque``
        at the crest), snapping into the next notch past it (a click: the torque drops to
        nothing), and blocking the closing turn.
        """
        c, spec, bid = self._client, self.bottle, self.bottle_id
        pitch = 2.0 * np.pi / spec.ratchet_teeth
        if driven:
            self._hold_joint(RATCHET, self._drive_angle, DRIVE_TORQUE)
            return
        self._drive_angle = angle
        rise = angle - self._notch
        if rise >= pitch:
            clicks = int(rise // pitch)
            self._notch += clicks * pitch
            self.ratchet_clicks += clicks
            rise -= clicks * pitch
        if rise < 0:  # the closing turn: the shell drives the seated inner cap
            self._hold_joint(RATCHET, self._notch, spec.lock_torque, gain=0.1)
            return
        # On the ramp: an explicit spring (a motor whose limit follows the rise chatters), off
        # the motor first so the torque acts alone.
        torque = -spec.ratchet_torque * rise / pitch - RATCHET_DAMPING * velocity
        c.setJointMotorControl2(bid, RATCHET, pybullet.VELOCITY_CONTROL, force=0.0)
        c.setJointMotorControl2(bid, RATCHET, pybullet.TORQUE_CONTROL, force=torque)

    def _drive_gripper(self, t: _Targets) -> None:
        gains = self.gains
        self._client.setJointMotorControlArray(
            self.gripper_id,
            GRIPPER_JOINTS,
            pybullet.POSITION_CONTROL,
            targetPositions=[t.x, t.y, t.z, t.yaw, *(t.finger_pair or (t.finger, t.finger))],
            forces=[
                gains.xy_force,
                gains.xy_force,
                t.z_force,
                gains.yaw_torque,
                t.finger_force,
                t.finger_force,
            ],
            positionGains=[0.3] * 6,
            velocityGains=[1.0] * 6,
        )

    def _read_sensors(self) -> tuple[float, np.ndarray]:
        c, gid, v = self._client, self.gripper_id, self.variation
        states = c.getJointStates(gid, [g.Z, g.YAW, g.FINGER_LEFT, g.FINGER_RIGHT])
        opening = states[2][0] + states[3][0]
        squeeze = -0.5 * (states[2][3] + states[3][3])
        tangential = states[1][3] / LEVER_ARM
        axial = states[0][3] - g.Z_CARRIED_MASS * 9.81
        force = np.array([squeeze, tangential, axial])
        if v.force_noise:
            force = force + self._rng.normal(0, v.force_noise, 3)
        if v.opening_noise:
            opening += self._rng.normal(0, v.opening_noise)
        return float(opening), force

    def _physics_step(self) -> tuple[float, np.ndarray]:
        self._apply_mechanism()
        self._drive_gripper(self._targets)
        self._client.stepSimulation()
        self.frame_count += 1
        self._last_sensors = self._read_sensors()
        return self._last_sensors

    # ----------------------------------------------------------------- actions
    def _controller(self, action: str) -> Callable[[float], None]:
        """Make the target schedule of one action primitive: fn(progress in [0, 1]) sets targets."""
        ref, gains, t = self._reference, self.gains, self._targets
        if action in ("approach", "pinch", "unpinch", "ungrasp"):
            t.finger_pair = None  # the grasp's per-finger closure holds until the hand changes
        start = _Targets(**vars(t))

        def towards(**goal):
            def schedule(s: float) -> None:
                ease = min(1.0, 1.5 * s)  # reach the goal early, then hold while settling
                for name, value in goal.items():
                    setattr(t, name, getattr(start, name) + (value - getattr(start, name)) * ease)

            return schedule

        def hold(**settings):
            def schedule(s: float) -> None:
                for name, value in settings.items():
                    setattr(t, name, value)

            return schedule

        if action == "approach":
            t.finger, t.finger_force, t.z_force = g.FINGER_OPEN, gains.open_force, gains.z_force
            return towards(x=ref.x, y=ref.y, z=ref.z, yaw=ref.yaw)
        if action == "grasp":
            return self._two_set_point_grasp()
        if action == "pinch":
            return hold(finger=0.0, finger_force=gains.pinch_force)
        if action == "unpinch":
            return hold(finger=0.0, finger_force=gains.grasp_force)
        if action == "ungrasp":
            t.finger, t.finger_force = g.FINGER_OPEN, gains.open_force
            if t.z_force == gains.push_force:  # still pushing: the palm stays down
                return hold()
            # Letting go lifts the palm the grasp seated back to the approach height, so a
            # later move does not drag the cap round by the palm's friction.
            t.z_force = gains.z_force
            return towards(z=max(start.z, ref.z))
        if action == "push":
            if t.z_force != gains.push_force:  # not already pushing: remember the hand's hold
                self._unpushed = (start.z, start.z_force)
            t.z_force = gains.push_force
            return towards(z=ref.z - PUSH_DEPTH)
        if action == "unpush":
            # Back to the hold the push started from (never down): the shell springs back.
            z, t.z_force = self._unpushed
            return towards(z=max(start.z, z))
        if action == "twist":
            return towards(yaw=start.yaw + TWIST_TURN)
        if action == "move":
            # Re-position the open hand: rewind the wrist to where it started.
            t.z_force = gains.z_force
            return towards(yaw=ref.yaw, z=ref.z)
        if action == "pull":
            t.z_force = gains.z_force
            return towards(z=start.z + PULL_HEIGHT)
        raise ValueError(f"unknown action {action!r} (known: {', '.join(ACTIONS)})")

    def _two_set_point_grasp(self) -> Callable[[float], None]:
        """Schedule the grasp's two set-points.

        Fingers at ``contact_force`` until touching and the palm down to the cap's top at
        that force, then the fingers ``grasp_closure`` past contact and the palm as far into
        the top, each with at most ``grasp_force`` (the module docstring says what the squeeze
        and axial channels then read).
        """
        t, gains = self._targets, self.gains
        # The palm comes down by at most the approach's gap: away from the cap it closes on air.
        above = t.z
        seat = min(above, max(self._reference.z - PALM_GAP, above - PALM_GAP))

        def schedule(s: float) -> None:
            if s <= GRASP_SEAT_SHARE:
                t.z = above + (seat - above) * min(1.0, 1.5 * s / GRASP_SEAT_SHARE)
                t.z_force, t.finger_pair = gains.contact_force, None
            elif s <= GRASP_CONTACT_SHARE:
                t.finger, t.finger_force = 0.0, gains.contact_force
            elif t.finger_pair is None:
                joints = [g.Z, *g.FINGERS]
                palm, left, right = (
                    j[0] for j in self._client.getJointStates(self.gripper_id, joints)
                )
                half = gains.grasp_closure / 2
                t.finger_pair = (max(0.0, left - half), max(0.0, right - half))
                t.finger_force = gains.grasp_force
                # Past where the palm stopped, as for the fingers: contact sits a collision
                # margin above the geometric top.
                t.z, t.z_force = palm - gains.grasp_closure, gains.grasp_force

        return schedule

    def frames(self, action: str) -> Iterator[Frame]:
        """Run ``action``'s controller one physics frame at a time, yielding the sensors.

        Exhausting the iterator finishes the action and appends its record to ``history``.

        Parameters
        ----------
        action : str
            One of ``ACTIONS``.

        Yields
        ------
        Frame
            Each frame's sensor readings.

        Raises
        ------
        ValueError
            When the action is unknown.
        """
        schedule = self._controller(action)
        count = ACTION_FRAMES[action]
        openings = np.empty(count)
        forces = np.empty((count, 3))
        for i in range(count):
            schedule((i + 1) / count)
            opening, force = self._physics_step()
            openings[i], forces[i] = opening, force
            yield Frame(self.frame_count, action, opening, force)
        tail = slice(count - min(self.post_frames, count), None)
        post = np.concatenate([[openings[tail].mean()], forces[tail].mean(axis=0)])
        self.history.append(
            ActionRecord(action, openings, forces, post, self.cap_turn, self.cap_lift)
        )

    def execute(self, action: str) -> ActionRecord:
        """Run one action to its end.

        Parameters
        ----------
        action : str
            One of ``ACTIONS``.

        Returns
        -------
        ActionRecord
            Its record (also kept in ``history``).

        Raises
        ------
        ValueError
            When the action is unknown.
        """
        for _ in self.frames(action):
            pass
        return self.history[-1]

    def rest_condition(self) -> np.ndarray:
        """Return the 4-d sensor vector before any action (what a planner sees at t = 0).

        Returns
        -------
        numpy.ndarray
            [opening, squeeze, tangential, axial].
        """
        opening, force = self._last_sensors
        return np.concatenate([[opening], force])

    # ----------------------------------------------------------------- camera
    def camera_image(
        self,
        width: int = 160,
        height: int = 120,
        distance: float = 0.35,
        yaw: float = 35.0,
        pitch: float = -25.0,
    ) -> np.ndarray:
        """Render an RGB frame with pybullet's software TinyRenderer.

        Parameters
        ----------
        width : int
            The image width (pixels).
        height : int
            The image height (pixels).
        distance : float
            The camera's distance from the bottle's shoulder (m).
        yaw : float
            The camera's yaw (degrees).
        pitch : float
            The camera's pitch (degrees).

        Returns
        -------
        numpy.ndarray
            (height, width, 3) uint8.
        """
        c = self._client
        target = (*self._bottle_xy, self.bottle.body_height)
        view = c.computeViewMatrixFromYawPitchRoll(target, distance, yaw, pitch, 0, 2)
        projection = c.computeProjectionMatrixFOV(50, width / height, 0.01, 2.0)
        _, _, rgba, _, _ = c.getCameraImage(
            width, height, view, projection, renderer=pybullet.ER_TINY_RENDERER
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[..., :3].copy()
