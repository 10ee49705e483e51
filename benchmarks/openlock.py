"""OpenLock throughput: single-core symbolic steps/s, batched steps/s, physics ms per action.

Baselines, timed in the same run:
- a naive dict-of-strings state machine (lever names -> "pushed"/"pulled", lock conditions
  re-evaluated from the schema on every action) for the single core and, looped over 1,000 of
  the batch's rooms, for the batched core (the two timings did different amounts of work: both
  are printed as timed, with the ratio of their per-step costs);
- the physics world stepped at the authors' 500 Hz control rate for the physics figure.

Targets (issue 6): single >= 100,000 steps/s, batched >= 5,000,000 steps/s, physics <= 10 ms.
"""

from __future__ import annotations

import harness  # noqa: F401  (puts the project on sys.path)
import numpy as np
from harness import best_time, report

from howwhy.sims.openlock import OpenLockCore, OpenLockEnv, compile_room
from howwhy.sims.openlock.batched import BatchedOpenLock
from howwhy.sims.openlock.names import POSITIONS
from howwhy.sims.openlock.physics import PhysicsWorld
from howwhy.sims.openlock.rooms import get_room
from howwhy.sims.openlock.schemas import DOOR, get_schema


class NaiveOpenLock:
    """The obvious implementation: string-keyed dicts, conditions checked per action.

    It reports what the core reports (state change, prefix of a solution, new solution, the
    attempt history and the solutions found), so both do the same work per step.
    """

    def __init__(self, schema: str, room: int):
        self.schema = get_schema(schema)
        self.roles = dict(zip(POSITIONS, get_room(room).roles, strict=True))
        self.solutions = [list(s) for s in compile_room(schema, room).solutions]
        self.found, self.attempts = [], []
        self.reset()

    def reset(self):
        self.levers = {name: "pulled" for name in POSITIONS}
        self.door = "closed"
        self.history = []

    def _free(self, role):
        node = self.schema.nodes[role]
        pushed = {self.roles[n] for n, s in self.levers.items() if s == "pushed" and self.roles[n]}
        hits = [p in pushed for p in node.parents]
        return not node.parents or (any(hits) if node.gate == "any" else all(hits))

    def step(self, action: int):
        changed = False
        if action == 14:
            if self.door == "closed" and self._free(DOOR):
                self.door, changed = "open", True
        else:
            name = POSITIONS[action % 7]
            role = self.roles[name]
            want = "pushed" if action < 7 else "pulled"
            if role and self.door == "closed" and self.levers[name] != want and self._free(role):
                self.levers[name], changed = want, True
        self.history.append(action)
        n = len(self.history)
        prefix = any(s[:n] == self.history for s in self.solutions if n < len(s))
        new = self.door == "open" and self.history in self.solutions
        new = new and self.history not in self.found
        if new:
            self.found.append(list(self.history))
        if self.door == "open" or n == 3:
            self.attempts.append(self.history)
            self.reset()
        if len(self.found) == len(self.solutions):
            self.found, self.attempts = [], []
        return changed, prefix, new


def per_step_report(
    name: str,
    candidate_s: float,
    candidate_steps: int,
    baseline_s: float,
    baseline_steps: int,
    baseline_name: str,
) -> str:
    """Print (and return) one line for a candidate and a baseline timed on different amounts of
    work: each measured time beside the work it did, and the ratio of the per-step costs. No
    time is extrapolated: the baseline's line is what was timed."""
    fast, slow = candidate_s / candidate_steps, baseline_s / baseline_steps
    ratio = slow / fast if fast > 0 else float("inf")
    line = (
        f"{name} ({candidate_steps:,} env-steps): {candidate_s * 1e3:.2f} ms vs {baseline_name} "
        f"({baseline_steps:,} env-steps) {baseline_s * 1e3:.2f} ms; per env-step "
        f"{fast * 1e9:,.1f} ns vs {slow * 1e9:,.1f} ns -> {ratio:.2f}x"
    )
    print(line)
    return line


def main():
    rng = np.random.default_rng(0)
    steps = 200_000
    actions = rng.integers(0, 15, size=steps).tolist()

    core = OpenLockCore("CE4", 7, attempt_limit=10**9)

    def run_core():
        step = core.step
        for action in actions:
            if step(action).room_finished:
                core.start_trial()

    naive = NaiveOpenLock("CE4", 7)

    def run_naive():
        step = naive.step
        for action in actions:
            step(action)

    fast, slow = best_time(run_core, 3), best_time(run_naive, 3)
    print(f"single core: {steps / fast:,.0f} steps/s (target >= 100,000)")
    report("single core", fast, slow, "dict-of-strings FSM", f"{steps:,} steps")

    env = OpenLockEnv("CE4", 7, attempt_limit=10**9)
    env.reset()

    def run_env():
        for action in actions[:50_000]:
            *_, terminated, _, _ = env.step(action)
            if terminated:
                env.reset()

    env_time = best_time(run_env, 3)
    print(
        f"gymnasium OpenLockEnv.step (observation, reward, info dict): "
        f"{50_000 / env_time:,.0f} steps/s"
    )

    num_envs, batch_steps = 100_000, 50
    configs = [("CE4", r) for r in range(7, 12)] + [("CC4", r) for r in range(7, 12)]
    batch = BatchedOpenLock(
        configs, num_envs, attempt_limit=10**9, room_of=rng.integers(0, len(configs), num_envs)
    )
    batch_actions = rng.integers(0, 15, size=(batch_steps, num_envs))

    def run_batch():
        for row in batch_actions:
            batch.step(row)

    naive_envs = [NaiveOpenLock("CE4", 7) for _ in range(1000)]
    naive_actions = batch_actions[:, :1000].tolist()

    def run_naive_batch():
        for row in naive_actions:
            for env_, action in zip(naive_envs, row, strict=True):
                env_.step(action)

    fast = best_time(run_batch, 3)
    slow = best_time(run_naive_batch, 3)
    total = batch_steps * num_envs
    print(
        f"batched core: {total / fast:,.0f} steps/s over {num_envs:,} rooms (target >= 5,000,000)"
    )
    per_step_report(
        "batched core",
        fast,
        total,
        slow,
        batch_steps * len(naive_envs),
        f"dict-of-strings FSM in a loop over {len(naive_envs):,} rooms",
    )

    tables = compile_room("CE4", 7)
    sequence = [s for solution in tables.solutions for s in solution] + [1, 8, 3, 14, 5, 12]

    def physics_at(rate_hz):
        world = PhysicsWorld(tables, rate_hz=rate_hz)

        def run():
            state = 0
            world.reset()
            for k, action in enumerate(sequence):
                state = world.act(state, action)
                if state & 128 or k % 3 == 2:
                    state = 0
                    world.reset()

        return run

    fast = best_time(physics_at(120.0), 3) / len(sequence)
    slow = best_time(physics_at(500.0), 3) / len(sequence)
    print(f"physics: {fast * 1e3:.2f} ms per action at 120 Hz control (target <= 10 ms)")
    report("physics per action", fast, slow, "500 Hz control (the authors' rate)")


if __name__ == "__main__":
    main()
