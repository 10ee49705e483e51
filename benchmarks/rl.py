"""RL throughput on OpenLock: PPO steps/s (single vs vector env) and paper-scale cost estimates.

Prints, each against a baseline timed in the same run:
- PPO training with 8 envs in SB3's DummyVecEnv vs one env (environment steps per second);
- each algorithm's training cost per environment step at table 3.2 settings vs a bare env step;
- the resulting wall time of one paper-scale run and of the full paper matrix on 2 cores and
  on a Ray cluster of N workers. A paper run's step count is bounded above by every trial
  using all 700 attempts of 3 actions; solved rooms end sooner, so these are upper bounds.

``--dqn-trace ITERATIONS`` instead traces DQN both ways (table 3.2 / the reference script):
epsilon, Q-values at each room's start state, the entropy of the actions played, solutions.
``--trace-from UNIT_JSON ...`` prints the same trace from a sweep's DQN unit files.
``--dqn-drift STEPS`` instead times one long DQN run (table 3.2 settings) in windows, with
subnormal floats flushed to zero (as `studies.openlock.rl_protocol` trains) and without, to show
whether the cost per step grows with the length of the run.
"""

from __future__ import annotations

import argparse
import os
import time

import harness
import numpy as np
import torch

torch.set_num_threads(1)

from howwhy.sims.openlock import OpenLockEnv  # noqa: E402
from howwhy.sims.openlock.names import FOUR_LEVER_ROOMS, THREE_LEVER_ROOMS  # noqa: E402
from howwhy.studies.openlock.rl import MATRICES  # noqa: E402

PAPER = MATRICES["paper"]


def bare_env_step_s(steps: int = 20_000) -> float:
    env = OpenLockEnv(schema="CE4", room=7, attempt_limit=700)
    actions = np.random.default_rng(0).integers(0, 15, steps)

    def play():
        env.reset(seed=0)
        for action in actions:
            _, _, terminated, _, _ = env.step(int(action))
            if terminated:
                env.reset()

    return harness.best_time(play, repeat=3) / steps


def training_step_s(algo: str, n_envs: int, steps: int, **overrides) -> float:
    """Seconds per environment step of ``algo``.learn() (after a warm-up of one update)."""
    from stable_baselines3.common.env_util import make_vec_env

    from howwhy.inference.rl.agents import Hyperparameters, make_agent

    env = make_vec_env(
        OpenLockEnv,
        n_envs=n_envs,
        seed=0,
        env_kwargs={"schema": "CE4", "room": 7, "attempt_limit": 700},
    )
    hyper = Hyperparameters().with_overrides(**overrides)
    model = make_agent(algo, env, seed=0, h=hyper)
    model.learn(max(hyper.batch_size, hyper.learning_starts) + 64)  # warm-up: first update
    started = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    return (time.perf_counter() - started) / steps


def maml_step_s(iterations: int = 2) -> float:
    from howwhy.studies.openlock.rl_protocol import ProtocolConfig, run_protocol

    config = ProtocolConfig(algo="maml", schema="CE4", iterations=iterations, attempt_limit=700)
    result = run_protocol(config)
    return result["seconds"] / result["env_steps"]


def dqn_window_ms(steps: int, windows: int, flush: bool) -> list[float]:
    """ms per env step of each of ``windows`` consecutive windows of one DQN training run."""
    from howwhy.inference.rl.agents import make_agent

    env = OpenLockEnv(schema="CC4", room=7, attempt_limit=700)
    model = make_agent("dqn", env, seed=0)
    torch.set_flush_denormal(flush)
    try:
        model.learn(model.learning_starts + 64)  # warm-up: random play, then the first updates
        per_window = steps // windows
        times = []
        for _ in range(windows):
            started = time.perf_counter()
            model.learn(per_window, reset_num_timesteps=False)
            times.append((time.perf_counter() - started) / per_window * 1000)
        return times
    finally:
        torch.set_flush_denormal(False)  # the process default


def dqn_drift(steps: int, windows: int = 8) -> None:
    flushed = dqn_window_ms(steps, windows, flush=True)
    plain = dqn_window_ms(steps, windows, flush=False)
    print(f"DQN, table 3.2, {steps:,} steps in {windows} windows (ms per env step):")
    print("  flushed:    " + " ".join(f"{t:.2f}" for t in flushed))
    print("  subnormals: " + " ".join(f"{t:.2f}" for t in plain))
    harness.report(
        "last window, subnormals flushed",
        flushed[-1] / 1000,
        plain[-1] / 1000,
        "not flushed",
        "per env step",
    )
    print(
        f"growth first -> last window: flushed {flushed[-1] / flushed[0]:.2f}x, "
        f"not flushed {plain[-1] / plain[0]:.2f}x"
    )


def paper_run_steps(phase: str) -> int:
    # both transfer phases (congruent and incongruent) play the six 3-lever rooms first
    rooms = len(FOUR_LEVER_ROOMS) + (len(THREE_LEVER_ROOMS) if phase != "baseline" else 0)
    return PAPER.iterations * rooms * PAPER.attempt_limit * 3


def dqn_trace(iterations: int, attempt_limit: int, schema: str = "CC4") -> None:
    """Why table-3.2 DQN does worse than random: its epsilon, Q-values and action entropy.

    Runs the DQN baseline both ways (table 3.2's decaying epsilon; the reference script's fixed
    0.9 with one update per trial) and prints, per iteration, the means over its rooms of the
    traced quantities (`rl_protocol.dqn_trace_point`): a uniformly random policy plays 15
    actions with entropy log2(15) = 3.91 bits and finds a 4-lever solution about once per
    1,100 attempts.
    """
    from howwhy.studies.openlock.rl_protocol import ProtocolConfig, run_protocol

    for mode in ("table", "authors"):
        config = ProtocolConfig(
            algo="dqn",
            schema=schema,
            iterations=iterations,
            attempt_limit=attempt_limit,
            hyperparameters={"dqn_exploration": mode},
        )
        result = run_protocol(config)
        print(
            f"DQN {schema} baseline, exploration {mode}: {iterations} iterations x "
            f"{attempt_limit} attempts, {result['env_steps']:,} steps, {result['seconds']:.0f} s"
        )
        print_trace(result)


def print_trace(result: dict, every: int = 1) -> None:
    """The per-iteration means of a DQN run's trace (every ``every``-th iteration and the last)."""
    iterations = len(result["attempts"])
    print("iteration  epsilon  q_max    q_spread  greedy actions  played entropy  found")
    for iteration in range(iterations):
        if iteration % every and iteration != iterations - 1:
            continue
        points = [p for p in result["dqn_trace"] if p["iteration"] == iteration]
        greedy = sorted({p["greedy_action"] for p in points})
        print(
            f"{iteration:9d}  {np.mean([p['epsilon'] for p in points]):7.3f}  "
            f"{np.mean([p['q_max'] for p in points]):7.3f}  "
            f"{np.mean([p['q_spread'] for p in points]):8.4f}  "
            f"{','.join(map(str, greedy)):>14}  "
            f"{np.mean([p['played_entropy_bits'] for p in points]):14.2f}  "
            f"{np.mean([p['solutions_found'] for p in points]):5.3f}"
        )


def trace_from(paths) -> None:
    """Print the DQN trace kept in finished sweep unit files (``units/dqn_*.json``), every 5th
    iteration, with the solutions opened over all trials (a 4-lever room has 3)."""
    import json

    for path in paths:
        result = json.loads(open(path).read())["result"]
        if "dqn_trace" not in result:
            raise SystemExit(f"--trace-from: {path} holds no dqn_trace (not a DQN unit)")
        rooms = len(FOUR_LEVER_ROOMS)
        attempts = rooms * sum(result["attempts"])
        per_iteration = [3 * rooms * found for found in result["solutions_found"]]
        third = len(per_iteration) // 3
        early, late = round(sum(per_iteration[:third])), round(sum(per_iteration[third:]))
        print(
            f"{path}: {result['hyperparameters'].get('dqn_exploration', 'table')} exploration, "
            f"{len(result['attempts'])} iterations, {early + late} solutions in "
            f"{attempts:,.0f} attempts ({early} in the first {third} iterations, {late} after), "
            f"{result['env_steps']:,} steps, {result['seconds']:.0f} s"
        )
        print_trace(result, every=5)


def main():
    bare = bare_env_step_s()
    print(f"bare OpenLockEnv: {1 / bare:,.0f} steps/s")

    quick = {"batch_size": 256}
    single = training_step_s("ppo", 1, 4096, **quick)
    vector = training_step_s("ppo", 8, 4096, **quick)
    harness.report(
        "PPO training, DummyVecEnv of 8 envs",
        vector,
        single,
        "1 env",
        f"per env step; {1 / vector:,.0f} vs {1 / single:,.0f} steps/s, batch 256",
    )

    per_step = {}
    for algo in ("ppo", "a2c", "trpo", "dqn", "dqn-per"):
        per_step[algo] = training_step_s(algo, 1, 4096)  # table 3.2: batch 2048
    per_step["maml"] = maml_step_s()
    for algo, seconds in per_step.items():
        # ratio = how many times a training step costs more than a bare env step
        harness.report(
            "bare env",
            bare * 1000,
            seconds * 1000,
            f"{algo} training (table 3.2)",
            f"1000 env steps; {algo} trains at {1 / seconds:,.0f} steps/s",
        )

    baseline_h = paper_run_steps("baseline") * per_step["ppo"] / 3600
    transfer_h = paper_run_steps("transfer") * per_step["ppo"] / 3600
    print(
        f"one paper-scale PPO run: <= {baseline_h:.1f} h baseline "
        f"({paper_run_steps('baseline'):,} steps), <= {transfer_h:.1f} h transfer "
        f"({paper_run_steps('transfer'):,} steps)"
    )
    cells = PAPER.cells()
    units = len(cells) * PAPER.seeds
    cell_h = sum(paper_run_steps(phase) * per_step[algo] for algo, _, _, phase in cells) / 3600
    total_h = cell_h * PAPER.seeds
    longest_h = max(paper_run_steps(phase) * per_step[algo] for algo, _, _, phase in cells) / 3600
    print(
        f"full paper matrix: {len(cells)} cells x {PAPER.seeds} seeds = {units} units "
        f"(Ray tasks), <= {total_h:.0f} CPU-hours"
    )
    for workers in (2, 16, 64, 124):
        wall = max(total_h / workers, longest_h)
        label = "this machine (2 cores)" if workers == 2 else f"Ray cluster of {workers} workers"
        print(f"  on {label}: <= {wall:.1f} h")
    print(f"(measured on {os.cpu_count()} cores, torch threads 1)")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--dqn-drift",
        type=int,
        metavar="STEPS",
        help="time one long DQN run in windows instead (e.g. 40000)",
    )
    parser.add_argument(
        "--dqn-trace",
        type=int,
        metavar="ITERATIONS",
        help="trace DQN's epsilon, Q-values and action entropy both ways instead (e.g. 2)",
    )
    parser.add_argument(
        "--attempt-limit", type=int, default=700, help="attempts per room for --dqn-trace"
    )
    parser.add_argument(
        "--trace-from",
        nargs="+",
        metavar="UNIT_JSON",
        help="print the DQN trace kept in sweep unit files instead (units/dqn_*.json)",
    )
    arguments = parser.parse_args()
    if arguments.trace_from:
        trace_from(arguments.trace_from)
    elif arguments.dqn_trace:
        dqn_trace(arguments.dqn_trace, arguments.attempt_limit)
    elif arguments.dqn_drift:
        dqn_drift(arguments.dqn_drift)
    else:
        main()
