"""SIMULATED human demonstrations and paired robot executions in the pybullet bottle world.

No human is simulated here in any deep sense. A "demonstrator" is the same gantry hand driven
with a human's motor limits (firmer grasp, harder push), executing the action sentences of the
real OpenBottle corpus on bottles 1-3; a fixed sensor model turns its physical state into a
tactile-glove vector of 26 force readings plus ``glove_size - 26`` pose values (80-d by default,
the dissertation's 26 + 54). Every record carries ``simulated=True``.

Which corpus sentence belongs to which bottle is not in the data. The assignment used here is
a stated choice: the 12 pinch sentences go to bottle 3 (pinch-twist); bottle 1 (no lock) gets the
12 sentences without push or pinch and the first 17 push sentences (pushing an unlocked cap is
harmless, and the dissertation counts 29 bottle-1 demonstrations); bottle 2 (push-twist) gets
the next 23 push sentences. That makes the dissertation's 29 / 23 / 12 (one sentence unused).
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field

import numpy as np

from howwhy.sims.bottle.gripper import GripperGains
from howwhy.sims.bottle.names import ACTIONS
from howwhy.sims.bottle.openbottle import load_sentences
from howwhy.sims.bottle.world import BottleWorld, Variation

DEMONSTRATION_COUNTS = {"1": 29, "2": 23, "3": 12}
FORCE_SENSORS = 26
GLOVE_SIZE = 80
GLOVE_POST_FRAMES = 2  # N for the glove (section 2.2.1)
# A human hand grips and pushes harder than the robot's defaults: the embodiment gap.
HUMAN_GAINS = GripperGains(
    push_force=40.0, yaw_torque=4.0, grasp_force=22.0, pinch_force=55.0, xy_force=40.0
)
RAW_FORCE_SCALE = 25.0  # glove force units per newton (the real glove reads 0 to about 1400)


def assign_sentences(
    sentences: list[tuple[str, ...]], counts: dict[str, int] | None = None
) -> dict[str, list[tuple[str, ...]]]:
    """Assign corpus sentences to each demonstration bottle (the module docstring gives the rule).

    A count larger than the sentences available for that bottle cycles through them.

    Parameters
    ----------
    sentences : list of tuple of str
        The corpus.
    counts : dict of str to int, optional
        Demonstrations per bottle ("1", "2", "3"); None: ``DEMONSTRATION_COUNTS``.

    Returns
    -------
    dict of str to list of tuple of str
        The sentences of each bottle's demonstrations.

    Raises
    ------
    ValueError
        When a bottle is unknown, a count negative, or no sentence fits a bottle.
    """
    counts = dict(DEMONSTRATION_COUNTS if counts is None else counts)
    unknown = set(counts) - set(DEMONSTRATION_COUNTS)
    if unknown:
        raise ValueError(f"demonstration counts for unknown bottles {sorted(unknown)} (1, 2, 3)")
    pinch = [s for s in sentences if "pinch" in s]
    push = [s for s in sentences if "push" in s and "pinch" not in s]
    plain = [s for s in sentences if "push" not in s and "pinch" not in s]
    bottle_1_push = max(0, DEMONSTRATION_COUNTS["1"] - len(plain))
    pools = {
        "1": plain + push[:bottle_1_push],
        "2": push[bottle_1_push:] or push,
        "3": pinch,
    }
    chosen = {}
    for bottle, count in counts.items():
        if count < 0:
            raise ValueError(f"demonstration count for bottle {bottle} is negative: {count}")
        pool = pools[bottle]
        if count and not pool:
            raise ValueError(f"no corpus sentences fit bottle {bottle}")
        chosen[bottle] = [pool[i % len(pool)] for i in range(count)]
    return chosen


@dataclass(frozen=True)
class GloveModel:
    """Fixed map from the hand's physical state to a simulated tactile-glove vector.

    Force sensors respond (rectified, with per-sensor gains) to the squeeze, twist and push/pull
    forces on the hand, grouped like finger-tip, palm and side sensors; the pose values are
    smooth functions of aperture, wrist turn and hand height.

    Attributes
    ----------
    size : int
        The glove vector's length, more than the ``FORCE_SENSORS`` force sensors.
    seed : int
        Fixes the sensor layout.
    noise : float
        The relative std of the sensors' noise.
    weights : dict
        The sensor layout drawn from ``seed`` (made, not given).

    Raises
    ------
    ValueError
        When ``size`` does not exceed ``FORCE_SENSORS``.
    """

    size: int = GLOVE_SIZE
    seed: int = 2017
    noise: float = 0.02
    weights: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        """Refuse a glove too small for its force sensors; draw the sensor layout."""
        if self.size <= FORCE_SENSORS:
            raise ValueError(f"glove size must exceed the {FORCE_SENSORS} force sensors")
        rng = np.random.default_rng(self.seed)
        force = rng.uniform(0.0, 0.3, (FORCE_SENSORS, 4))
        groups = np.array_split(np.arange(FORCE_SENSORS), 4)
        for column, rows in enumerate(groups):  # each group mainly feels one force
            force[rows, column] += rng.uniform(0.7, 1.3, len(rows))
        pose = rng.normal(0.0, 1.0, (self.size - FORCE_SENSORS, 6))
        object.__setattr__(self, "weights", {"force": force, "pose": pose})

    def reading(self, hand: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Read glove vectors from hand states.

        Parameters
        ----------
        hand : numpy.ndarray
            Hand states (n, 6): opening, squeeze, tangential, axial, wrist turn, height
            above the cap.
        rng : numpy.random.Generator
            Draws the sensor noise.

        Returns
        -------
        numpy.ndarray
            Glove vectors (n, size).
        """
        hand = np.atleast_2d(hand)
        loads = np.stack(
            [
                np.maximum(hand[:, 1], 0.0),
                np.abs(hand[:, 2]),
                np.maximum(-hand[:, 3], 0.0),
                np.maximum(hand[:, 3], 0.0),
            ],
            axis=1,
        )
        force = RAW_FORCE_SCALE * loads @ self.weights["force"].T
        force *= 1.0 + self.noise * rng.standard_normal(force.shape)
        features = np.stack(
            [
                hand[:, 0] / 0.1,
                np.cos(hand[:, 4]),
                np.sin(hand[:, 4]),
                hand[:, 5] / 0.06,
                np.ones(len(hand)),
                np.tanh(hand[:, 1] / 20.0),  # the hand's shape changes under a hard squeeze
            ],
            axis=1,
        )
        pose = np.tanh(features @ self.weights["pose"].T)
        pose += self.noise * rng.standard_normal(pose.shape)
        return np.concatenate([np.maximum(force, 0.0), pose], axis=1)


@dataclass
class DemonstrationStep:
    """One action of a SIMULATED human demonstration, as the glove recorded it.

    Attributes
    ----------
    action : str
        The action.
    pre : numpy.ndarray
        The glove vector before the action.
    post : numpy.ndarray
        The glove vector: the mean of the action's last ``GLOVE_POST_FRAMES`` frames.
    """

    action: str
    pre: np.ndarray  # glove vector before the action
    post: np.ndarray  # glove vector: mean of the action's last GLOVE_POST_FRAMES frames


@dataclass
class Demonstration:
    """One SIMULATED human demonstration: a sentence on a bottle, glove records per action.

    Attributes
    ----------
    bottle : str
        The bottle.
    sentence : tuple of str
        The actions performed.
    steps : list of DemonstrationStep
        The glove records, one per action.
    success : bool
        Whether the bottle opened.
    simulated : bool
        Always True: these are not recordings.
    """

    bottle: str
    sentence: tuple[str, ...]
    steps: list[DemonstrationStep]
    success: bool
    simulated: bool = True


@dataclass
class RobotExecution:
    """The robot's 4-d post-condition after each action of one successful SIMULATED run.

    Attributes
    ----------
    bottle : str
        The bottle.
    sentence : tuple of str
        The actions replayed.
    post_conditions : numpy.ndarray
        (len(sentence), 4), one post-condition per action.
    success : bool
        Whether the bottle opened.
    rest : numpy.ndarray
        (4,) the reading before the first action.
    simulated : bool
        Always True.
    """

    bottle: str
    sentence: tuple[str, ...]
    post_conditions: np.ndarray  # (len(sentence), 4)
    success: bool
    rest: np.ndarray  # (4,) the reading before the first action
    simulated: bool = True


def _hand_states(world: BottleWorld, frames, turn0: float, cap_top: float) -> np.ndarray:
    rows = []
    for frame in frames:
        pose = world.gripper_pose()
        rows.append([frame.opening, *frame.force, pose[3] - turn0, pose[2] - cap_top])
    return np.asarray(rows)


def demonstrate(
    bottle: str,
    sentence: tuple[str, ...],
    seed: int,
    glove: GloveModel,
    variation: Variation | None = None,
) -> Demonstration:
    """Have a simulated demonstrator perform ``sentence`` on ``bottle``, wearing ``glove``.

    Parameters
    ----------
    bottle : str
        The bottle.
    sentence : tuple of str
        The actions to perform.
    seed : int
        The episode seed.
    glove : GloveModel
        The glove that records the hand.
    variation : Variation, optional
        The per-run variation; None: the default.

    Returns
    -------
    Demonstration
        The glove records and whether the bottle opened.
    """
    rng = np.random.default_rng(seed)
    with BottleWorld(bottle, variation or Variation(), HUMAN_GAINS, seed=seed) as world:
        cap_top = world.bottle.body_height + world.bottle.cap_height
        turn0 = world.gripper_pose()[3]
        rest = np.concatenate([world.rest_condition(), [0.0, 0.06]])
        previous = glove.reading(rest[None, :].repeat(GLOVE_POST_FRAMES, 0), rng).mean(axis=0)
        steps = []
        for action in sentence:
            frames = list(world.frames(action))
            hand = _hand_states(world, frames[-GLOVE_POST_FRAMES:], turn0, cap_top)
            post = glove.reading(hand, rng).mean(axis=0)
            steps.append(DemonstrationStep(action, previous, post))
            previous = post
            if world.success:
                break
        return Demonstration(str(bottle), tuple(sentence), steps, world.success)


def simulate_demonstrations(
    counts: dict[str, int] | None = None,
    glove_size: int = GLOVE_SIZE,
    seed: int = 0,
    variation: Variation | None = None,
) -> list[Demonstration]:
    """Simulate human demonstrations per bottle (29 / 23 / 12 by default).

    Parameters
    ----------
    counts : dict of str to int, optional
        Demonstrations per bottle; None: ``DEMONSTRATION_COUNTS``.
    glove_size : int
        The glove vector's length.
    seed : int
        The seed of the demonstrations' episodes (the glove's layout has its own).
    variation : Variation, optional
        The per-run variation.

    Returns
    -------
    list of Demonstration
        The SIMULATED demonstrations.
    """
    glove = GloveModel(size=glove_size)
    plan = assign_sentences(load_sentences(), counts)
    seeds = np.random.SeedSequence(seed).generate_state(sum(len(v) for v in plan.values()))
    demos, index = [], 0
    for bottle, sentences in plan.items():
        for sentence in sentences:
            demos.append(demonstrate(bottle, sentence, int(seeds[index]), glove, variation))
            index += 1
    return demos


def robot_executions(
    demonstrations: list[Demonstration], seed: int = 1, variation: Variation | None = None
) -> list[RobotExecution]:
    """Replay each demonstration's sentence with the robot on the same bottle (its own gains).

    Only runs that open the bottle are kept: the embodiment mapping pairs robot and human
    post-conditions of actions that produced the correct end state (section 2.2.1).

    Parameters
    ----------
    demonstrations : list of Demonstration
        The demonstrations to replay.
    seed : int
        The seed of the robot's runs.
    variation : Variation, optional
        The per-run variation.

    Returns
    -------
    list of RobotExecution
        The successful runs.
    """
    seeds = np.random.SeedSequence(seed).generate_state(len(demonstrations))
    runs = []
    for demo, run_seed in zip(demonstrations, seeds, strict=True):
        with BottleWorld(demo.bottle, variation or Variation(), seed=int(run_seed)) as world:
            rest = world.rest_condition()
            posts = []
            for action in demo.sentence:
                posts.append(world.execute(action).post_condition)
                if world.success:
                    break
            if world.success:
                runs.append(
                    RobotExecution(
                        demo.bottle, demo.sentence[: len(posts)], np.array(posts), True, rest
                    )
                )
    return runs


def training_arrays(
    demonstrations: list[Demonstration], executions: list[RobotExecution]
) -> dict[str, np.ndarray]:
    """Flatten SIMULATED records into the haptic model's training arrays.

    Human side: every action's post-condition with its action and the next action (-1 after
    the last action: no next action to predict); the first action also appears with its
    pre-condition and action -1 ("nothing done yet").
    Robot side: each action's 4-d post-condition with its action and the next action of the
    sentence, and the rest reading with action -1. Indices are into ACTIONS.
    Keys pair a robot step with human post-conditions of the same step of the same sentence on
    the same bottle (the states the dissertation calls equivalent).

    Parameters
    ----------
    demonstrations : list of Demonstration
        The human side.
    executions : list of RobotExecution
        The robot side.

    Returns
    -------
    dict of str to numpy.ndarray
        ``human_post``, ``human_action``, ``human_next``, ``robot_post``, ``robot_action``,
        ``human_key``, ``robot_key`` and ``robot_next``.

    Raises
    ------
    ValueError
        When there is no successful demonstration or robot execution to train on.
    """
    index = {a: i for i, a in enumerate(ACTIONS)}
    human_post, human_action, human_next, human_key = [], [], [], []
    for demo in demonstrations:
        if not demo.success:
            continue
        steps = demo.steps
        human_post.append(steps[0].pre)
        human_action.append(-1)
        human_next.append(index[steps[0].action])
        human_key.append(_pair_key(demo.bottle, demo.sentence, -1))
        for position, step in enumerate(steps):
            human_post.append(step.post)
            human_action.append(index[step.action])
            last = position + 1 == len(steps)
            human_next.append(-1 if last else index[steps[position + 1].action])
            human_key.append(_pair_key(demo.bottle, demo.sentence, position))
    robot_post, robot_action, robot_key, robot_next = [], [], [], []
    for run in executions:
        codes = [index[a] for a in run.sentence]
        robot_post.append(run.rest)
        robot_action.append(-1)
        robot_key.append(_pair_key(run.bottle, run.sentence, -1))
        robot_next.append(codes[0])
        for position, post in enumerate(run.post_conditions):
            robot_post.append(post)
            robot_action.append(codes[position])
            robot_key.append(_pair_key(run.bottle, run.sentence, position))
            robot_next.append(codes[position + 1] if position + 1 < len(codes) else -1)
    if not human_post or not robot_post:
        raise ValueError("no successful demonstrations or robot executions to train on")
    return {
        "human_post": np.asarray(human_post),
        "human_action": np.asarray(human_action),
        "human_next": np.asarray(human_next),
        "robot_post": np.asarray(robot_post),
        "robot_action": np.asarray(robot_action),
        "human_key": np.asarray(human_key),
        "robot_key": np.asarray(robot_key),
        "robot_next": np.asarray(robot_next),
    }


def row_bottles(
    demonstrations: list[Demonstration], executions: list[RobotExecution]
) -> tuple[np.ndarray, np.ndarray]:
    """Return the bottle of every human and robot row of ``training_arrays`` (same order).

    Parameters
    ----------
    demonstrations : list of Demonstration
        The human side.
    executions : list of RobotExecution
        The robot side.

    Returns
    -------
    human : numpy.ndarray
        The bottle of each human row.
    robot : numpy.ndarray
        The bottle of each robot row.
    """
    human = [d.bottle for d in demonstrations if d.success for _ in range(len(d.steps) + 1)]
    robot = [run.bottle for run in executions for _ in range(len(run.post_conditions) + 1)]
    return np.asarray(human), np.asarray(robot)


def _pair_key(bottle: str, sentence: tuple[str, ...], position: int) -> int:
    """Equivalent states: the same step of the same sentence on the same bottle."""
    return zlib.crc32(f"{bottle}|{' '.join(sentence)}|{position}".encode())
