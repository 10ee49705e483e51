"""OpenLock pymunk world: every action agrees with the FSM; rendering; the play command."""

import json

import numpy as np
import pytest

from howwhy.sims.openlock import OpenLockEnv, compile_room
from howwhy.sims.openlock.physics import PhysicsWorld
from howwhy.sims.openlock.render import render_rgb

CASES = [(s, r) for s in ("CC3", "CE3") for r in range(1, 7)] + [
    (s, r) for s in ("CC4", "CE4") for r in range(7, 12)
]


def reachable_states(tables):
    """The start state and every state on the way along a solution (where locks change)."""
    states = {0}
    for solution in tables.solutions:
        state = 0
        for action in solution[:-1]:
            state = int(tables.next_state[state, action])
            states.add(state)
    return sorted(states)


@pytest.mark.parametrize("schema,room", CASES)
def test_every_action_in_every_room_agrees_with_the_fsm(schema, room):
    tables = compile_room(schema, room)
    world = PhysicsWorld(tables)
    for state in reachable_states(tables):
        for action in range(15):
            world.reset(state)
            assert world.act(state, action) == tables.next_state[state, action], (state, action)


@pytest.mark.slow
@pytest.mark.parametrize("schema,room", [("CE4", 7), ("CC3", 2)])
def test_every_action_from_every_state_agrees_with_the_fsm(schema, room):
    tables = compile_room(schema, room)
    world = PhysicsWorld(tables)
    for state in range(256):
        for action in range(15):
            world.reset(state)
            assert world.act(state, action) == tables.next_state[state, action], (state, action)


def test_physics_env_solves_a_room_like_the_symbolic_env():
    traces = []
    for physics in (False, True):
        env = OpenLockEnv("CC4", 10, physics=physics)
        env.reset(seed=0)
        trace = []
        for solution in compile_room("CC4", 10).solutions:
            for action in (13, *solution):  # a useless pull first: the attempt ends at the door
                obs, reward, terminated, _, info = env.step(action)
                trace.append((obs.tolist(), reward, terminated))
                if terminated:
                    break
            env.reset()
        traces.append((trace, info["solutions_found"]))
    assert traces[0] == traces[1]


def test_rgb_render_shows_levers_and_lock_indicator():
    env = OpenLockEnv("CE3", 1, render_mode="rgb_array", physics=True)
    env.reset()
    locked = env.render()
    assert locked.shape == (256, 256, 3) and locked.dtype == np.uint8
    black = lambda image: int((image.sum(axis=2) == 0).sum())  # noqa: E731
    grey = (np.abs(locked.astype(int) - 153).sum(axis=2) == 0).sum()
    assert black(locked) > 0 and grey > 0
    env.step(2)
    env.step(0)  # CE3 room 1: l1 then l0 unlocks the door: the lock indicator disappears
    assert black(env.render()) == 0
    tables = compile_room("CE3", 1)
    assert render_rgb(tables, env.world.scene()).shape == (256, 256, 3)


def test_play_command_logs_every_action(tmp_path, monkeypatch, capsys):
    from howwhy.studies.cli.main import main

    log = tmp_path / "play.jsonl"
    moves = iter(["0", "2", "14", "20", "0", "4", "14"])
    monkeypatch.setattr("builtins.input", lambda prompt="": next(moves))
    assert main(["openlock", "play", "--schema", "CC3", "--room", "1", "--log", str(log)]) == 0
    records = [json.loads(line) for line in log.read_text().splitlines()]
    assert [r["action"] for r in records] == [0, 2, 14, 0, 4, 14]
    assert records[-1]["room_finished"] and records[2]["new_solution"]
    assert "out of range" in capsys.readouterr().out
    with pytest.raises(SystemExit) as refused:  # refused when parsed
        main(["openlock", "play", "--room", "17"])
    assert refused.value.code == 2


def test_physics_disagreeing_with_the_fsm_is_an_error(monkeypatch):
    env = OpenLockEnv("CC3", 1, physics=True)
    env.reset()
    monkeypatch.setattr(env.world, "act", lambda state, action: state)  # a lever that sticks
    with pytest.raises(RuntimeError, match="physics disagrees with the FSM on push UPPERRIGHT"):
        env.step(0)
