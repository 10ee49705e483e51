"""OpenLock FSM core, rewards, gymnasium env and batched core (spec ch3, room to rewards)."""

import itertools
import re

import gymnasium
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import howwhy.sims.openlock  # noqa: F401  (registers howwhy/OpenLock-v1)
from howwhy.sims.openlock import ROOMS, OpenLockCore, OpenLockEnv, compile_room
from howwhy.sims.openlock.batched import BatchedOpenLock, OpenLockVectorEnv
from howwhy.sims.openlock.names import PUSH_DOOR
from howwhy.sims.openlock.rewards import RewardValues, reward_table

THREE = range(1, 7)
FOUR = range(7, 12)
CASES = [(s, r) for s in ("CC3", "CE3") for r in THREE] + [
    (s, r) for s in ("CC4", "CE4") for r in FOUR
]


def expected_solutions(schema, room):
    """The spec's solutions, written out from the role table (figure 3.2)."""
    pos = {role: i for i, role in enumerate(ROOMS[room].roles) if role}
    followers = sorted(r for r in pos if r != "l0")
    if schema.startswith("CC"):
        return {(pos["l0"], pos[f], PUSH_DOOR) for f in followers}
    return {(pos[f], pos["l0"], PUSH_DOOR) for f in followers}


def opening_sequences(schema, room):
    """Every one of the 15**3 action sequences of an attempt that opens the door."""
    core = OpenLockCore(schema, room, attempt_limit=10**6)
    found = set()
    for actions in itertools.product(range(15), repeat=3):
        core.start_trial()
        for action in actions:
            outcome = core.step(action)
            if outcome.attempt_done:
                break
        if outcome.opened:
            found.add(actions[: len(core.attempts[-1].actions)])
    return found


@pytest.mark.parametrize("schema,room", CASES)
def test_enumerating_all_attempts_finds_exactly_the_spec_solutions(schema, room):
    assert opening_sequences(schema, room) == expected_solutions(schema, room)
    assert set(compile_room(schema, room).solutions) == expected_solutions(schema, room)


@pytest.mark.parametrize("schema,room", CASES)
def test_inactive_levers_never_move_and_pulling_is_never_needed(schema, room):
    tables = compile_room(schema, room)
    inactive = [i for i, r in enumerate(ROOMS[room].roles) if r is None]
    for i in inactive:
        assert not tables.changed[:, i].any() and not tables.changed[:, 7 + i].any()
    pull_actions = set(range(7, 14))
    assert all(not pull_actions & set(s) for s in tables.solutions)


def test_other_schemas_are_one_definition_away():
    from howwhy.sims.openlock import Node, Room, Schema

    assert compile_room("CH3", 1).solutions == ((0, 4, 2, 14),)
    room = Room("five", ("l0", "l1", "l2", "l3", "l4", None, None))
    assert len(compile_room("CC5", room).solutions) == 4
    both = Schema("AND", {"l0": Node(), "l1": Node(), "door": Node(("l0", "l1"), "all")})
    two = Room("two", ("l0", None, "l1", None, None, None, None))
    assert set(compile_room(both, two).solutions) == {(0, 2, 14), (2, 0, 14)}


def test_schema_names_say_the_structure():
    from howwhy.sims.openlock.names import SCHEMA_NAMES
    from howwhy.sims.openlock.schemas import SCHEMAS, common_effect, schema_from_name

    assert tuple(SCHEMAS) == SCHEMA_NAMES
    assert SCHEMAS["CE4"] == common_effect("CE4", 3)  # l0 and three leaders
    assert len(SCHEMAS["CC3"].roles) == 3 and len(SCHEMAS["CH3"].roles) == 3
    with pytest.raises(ValueError, match="schema name 'XY3'"):
        schema_from_name("XY3")


def test_trial_ends_after_all_solutions_or_attempt_limit():
    core = OpenLockCore("CC3", 1, attempt_limit=30)
    for solution in compile_room("CC3", 1).solutions:
        for action in solution:
            outcome = core.step(action)
    assert outcome.new_solution and outcome.room_finished and len(core.attempts) == 2
    core = OpenLockCore("CE4", 7, attempt_limit=4)
    for _ in range(4 * 3):
        outcome = core.step(5)  # an inactive lever: nothing happens
    assert outcome.room_finished and core.found == []
    with pytest.raises(RuntimeError, match="finished"):
        core.step(5)


def test_repeating_a_solution_gains_nothing_under_U():
    env = OpenLockEnv("CC3", 1, reward_strategy="U")
    env.reset(seed=0)
    rewards = []
    for _ in range(2):
        total = 0.0
        for action in (0, 2, 14):
            _, r, terminated, _, info = env.step(action)
            total += r
        assert terminated
        rewards.append(total)
        env.reset()
    assert rewards == [60.0, 0.0] and info["solutions_found"] == [(0, 2, 14)]


def test_reward_strategies_match_section_3_3_3_1():
    v = RewardValues()
    idx = {"nothing": 0, "unlock_new": 1 + 2 + 16 + 32, "open_new": 1 + 4 + 8, "open_old": 1 + 4}
    table = {s: reward_table(s, v) for s in ("B", "U", "B+N", "U+N", "N+M", "N+M+P")}
    assert table["B"][idx["open_old"]] == 50 and table["U"][idx["open_old"]] == 0
    assert table["B"][idx["nothing"]] == 0 and table["B+N"][idx["nothing"]] == -0.5
    assert table["N+M"][idx["open_new"]] == 500 and table["N+M"][idx["open_old"]] == 50
    assert table["N+M+P"][idx["unlock_new"]] == 11 and table["U"][idx["unlock_new"]] == 10
    assert reward_table("N+M", RewardValues(solution_multiplier=1.5))[idx["open_new"]] == 75


def test_gymnasium_make_and_check_env():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gymnasium.make("howwhy/OpenLock-v1", schema="CC4", room=8)
    check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(OpenLockEnv(), warn=True)
    obs, info = env.reset(seed=1, options={"schema": "CE3", "room": 2})
    assert obs.shape == (16,) and info["num_solutions"] == 2
    assert obs[7:14].tolist() == [0, 1, 0, 1, 0, 1, 0]


def test_seeded_random_agents_are_reproducible():
    def run(seed):
        env = OpenLockEnv("CE4", 9, attempt_limit=50)
        env.reset(seed=seed)
        env.action_space.seed(seed)
        trace = []
        while True:
            _, r, terminated, _, info = env.step(env.action_space.sample())
            trace.append(r)
            if terminated:
                if info["room_finished"]:
                    return trace, info["solutions_found"]
                env.reset()

    assert run(3) == run(3)


def test_bad_input_gives_clear_errors():
    with pytest.raises(ValueError, match="unknown schema 'XX4'"):
        OpenLockEnv(schema="XX4")
    with pytest.raises(ValueError, match="unknown room 17"):
        OpenLockEnv(room=17)
    with pytest.raises(ValueError, match="roles"):
        OpenLockEnv(schema="CC3", room=7)
    with pytest.raises(ValueError, match="unknown reward strategy 'Q'"):
        OpenLockEnv(reward_strategy="Q")
    env = OpenLockEnv()
    env.reset()
    for bad in (15, -1, 2.5, "push"):
        with pytest.raises(ValueError, match="action"):
            env.step(bad)
    with pytest.raises(ValueError, match="unknown keys"):
        env.reset(options={"rooom": 3})


@settings(max_examples=30, deadline=None)
@given(st.lists(st.integers(0, 14), min_size=1, max_size=200), st.sampled_from(CASES))
def test_batched_core_agrees_with_single_core(actions, case):
    schema, room = case
    core = OpenLockCore(schema, room, attempt_limit=7)
    env = OpenLockEnv(schema, room, attempt_limit=7, reward_strategy="N+M+P")
    env.reset()
    batch = BatchedOpenLock([case], num_envs=2, attempt_limit=7, reward_strategy="N+M+P")
    for action in actions:
        outcome = core.step(action)
        obs, reward, terminated, _, info = env.step(action)
        final_obs, b_reward, done, finished, solution = batch.step(np.array([action, action]))
        assert (final_obs[0] == obs).all() and b_reward[0] == reward
        assert done[0] == terminated and finished[0] == info["room_finished"]
        assert solution[0] == outcome.solution
        if outcome.room_finished:
            core.start_trial()
        if terminated:
            env.reset()


def test_vector_env_mixes_rooms():
    configs = [("CC4", r) for r in FOUR]
    venv = OpenLockVectorEnv(num_envs=5, configs=configs, room_of=np.arange(5))
    obs, _ = venv.reset(seed=0)
    assert obs.shape == (5, 16)
    solutions = [compile_room(*c).solutions[0] for c in configs]
    for k in range(3):
        obs, reward, terminated, truncated, info = venv.step(np.array([s[k] for s in solutions]))
    assert terminated.all() and (reward == 50).all() and (info["final_obs"][:, 15] == 1).all()
    assert (obs[:, 15] == 0).all()


def test_make_vec_builds_the_batched_env():
    mode = "vector_entry_point"
    venv = gymnasium.make_vec("howwhy/OpenLock-v1", 3, mode, schema="CC3", room=2)
    obs, _ = venv.reset(seed=0)
    assert isinstance(venv, OpenLockVectorEnv) and obs.shape == (3, 16)
    for action in (3, 1, 14):
        obs, reward, terminated, _, info = venv.step(np.full(3, action))
    assert terminated.all() and (reward == 50).all() and (info["solution"] >= 0).all()


def test_environment_arguments_of_the_wrong_kind_are_refused_naming_them():
    """Issue 14 item 11: no silent truncation, no NaN rewards, no misleading messages."""
    with pytest.raises(ValueError, match=r"^room: 7\.5 is not a room number"):
        gymnasium.make("howwhy/OpenLock-v1", room=7.5)
    with pytest.raises(ValueError, match="^room: True is not a room number"):
        OpenLockEnv(room=True)
    assert OpenLockEnv(room=np.int64(8)).core.tables.room.name == "8"
    for value in (float("nan"), float("inf"), -float("inf")):
        with pytest.raises(ValueError, match=r"^reward_values\['open'\]: .* is not a finite"):
            OpenLockEnv(reward_values={"open": value})
        with pytest.raises(ValueError, match="^RewardValues.unlock: .* is not a finite"):
            RewardValues(unlock=value)
    with pytest.raises(TypeError, match=r"^reward_values\['open'\]: '5' is not a number"):
        OpenLockEnv(reward_values={"open": "5"})
    with pytest.raises(TypeError, match=r"^reward_values: \[1, 2\] is not a dict"):
        OpenLockEnv(reward_values=[1, 2])
    with pytest.raises(ValueError, match="^reward_values"):
        BatchedOpenLock(reward_values={"open": float("nan")})
    with pytest.raises(TypeError, match="^physics: 'no' is not a bool"):
        OpenLockEnv(physics="no")
    env = OpenLockEnv()
    with pytest.raises(TypeError, match=r"^options\['physics'\]: 'no' is not a bool"):
        env.reset(options={"physics": "no"})
    assert env.physics is False
    with pytest.raises(TypeError, match="^options: 'notadict' is not a dict"):
        env.reset(options="notadict")
    with pytest.raises(ValueError, match=r"^options\['attempt_limit'\]: 2\.5 is not a whole"):
        env.reset(options={"attempt_limit": 2.5})
    env.reset()
    with pytest.raises(ValueError, match="^OpenLockEnv.step action: '3' is a str, not an action"):
        env.step("3")
    with pytest.raises(ValueError, match=r"^OpenLockEnv.step action: 3\.0 is a float, not an"):
        env.step(3.0)
    for good in (3, np.int64(3), np.int8(3), np.uint16(3), np.array(3)):
        env.reset()
        assert env.step(good)[4]["state_changed"] is False  # position 3 holds no lever in room 7


def test_vector_env_arguments_are_checked_naming_them():
    for bad in (0, -2, 2.5, True, "3"):
        with pytest.raises(ValueError, match=f"^num_envs: {re.escape(repr(bad))} is (below|not)"):
            OpenLockVectorEnv(bad)
    with pytest.raises(ValueError, match="^num_envs: 0 is below the minimum 1"):
        gymnasium.make_vec("howwhy/OpenLock-v1", 0, vectorization_mode="vector_entry_point")
    with pytest.raises(ValueError, match=r"^room: 7\.5 is not a room number"):
        gymnasium.make_vec("howwhy/OpenLock-v1", 2, "vector_entry_point", room=7.5)
    venv = OpenLockVectorEnv(2)
    venv.reset()
    for bad in (np.array([1.5, 2.0]), np.array([1.0, 2.0]), np.array(["1", "2"]), [True, False]):
        with pytest.raises(ValueError, match=r"^actions: dtype \S+, expected integers \(0-14\)"):
            venv.step(bad)
    with pytest.raises(ValueError, match=r"^actions\[1\] = 15 is out of range \(0-14\)"):
        venv.step(np.array([0, 15]))
    for good in ([1, 2], np.array([1, 2], np.int8), np.array([1, 2], np.uint64)):
        _, reward, done, _, _ = venv.step(good)
        assert reward.dtype == np.float64 and not done.any()
        venv.reset()
    with pytest.raises(ValueError, match="^options: OpenLockVectorEnv.reset takes no options"):
        venv.reset(options="notadict")
