"""RL throughput on OpenLock: env steps per CPU-second on both backends, and the paper's cost.

Prints, each against SB3 timed in the same run:
- for PPO, A2C and TRPO: env steps per CPU-second and per wall-second of SB3's learner and of
  the jitted one (`howwhy.inference.rl.jax_learners`) at 1 and at 64 lockstep agents, and the
  ratio per CPU-second (CPU time, not wall time: a loaded machine moves wall time by 5x);
- DQN, DQN-PE and MAML on SB3 (no jitted version);
- the full paper matrix's cost in CPU-hours from those rates, all on SB3 and with the jitted
  learners. A paper run's step count is bounded above by every trial using all 700 attempts of
  3 actions; solved rooms end sooner, so these are upper bounds.

``--validate SB3_RUN JAX_RUN`` instead prints how two sweeps' run folders, the same matrix on
each backend, agree (`rl_protocol.compare_backends`; the README's validation table).
``--dqn-trace ITERATIONS`` instead traces DQN both ways (table 3.2 / the reference script):
epsilon, Q-values at each room's start state, the entropy of the actions played, solutions.
``--trace-from UNIT_JSON ...`` prints the same trace from a sweep's DQN unit files.
``--dqn-drift STEPS`` instead times one long DQN run (table 3.2 settings) in windows, with
subnormal floats flushed to zero (as `studies.openlock.rl_protocol` trains) and without, to show
whether the cost per step grows with the length of the run.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import harness
import numpy as np
import torch
from stable_baselines3.common.env_util import make_vec_env

torch.set_num_threads(1)

from howwhy.inference.rl.agents import Hyperparameters, make_agent  # noqa: E402
from howwhy.sims.openlock import NUM_ACTIONS, OBS_SIZE, OpenLockEnv  # noqa: E402
from howwhy.sims.openlock.names import FOUR_LEVER_ROOMS, THREE_LEVER_ROOMS  # noqa: E402
from howwhy.studies.openlock.rl import MATRICES  # noqa: E402
from howwhy.studies.openlock.rl_protocol import (  # noqa: E402
    compare_backends,
    jax_env_config,
    jax_parts,
    openlock_jax_env,
    run_protocol,
)
from howwhy.studies.openlock.trials import ProtocolConfig  # noqa: E402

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


def dqn_window_ms(steps: int, windows: int, flush: bool) -> list[float]:
    """ms per env step of each of ``windows`` consecutive windows of one DQN training run."""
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


def sb3_rates(algo: str, steps: int = 4096) -> tuple[float, float]:
    """(env steps per CPU-second, per wall-second) of one SB3 learner at table 3.2 settings,
    after a warm-up of one update; this process's CPU time (torch on 1 thread)."""
    env = make_vec_env(OpenLockEnv, n_envs=1, seed=0,
                       env_kwargs={"schema": "CE4", "room": 7, "attempt_limit": 700})  # fmt: skip
    hyper = Hyperparameters()
    model = make_agent(algo, env, seed=0, h=hyper)
    model.learn(max(hyper.batch_size, hyper.learning_starts) + 64)
    wall, cpu = time.perf_counter(), time.process_time()
    model.learn(steps, reset_num_timesteps=False)
    return steps / (time.process_time() - cpu), steps / (time.perf_counter() - wall)


def jax_rates(algo: str, agents: int, iterations: int = 3) -> tuple[float, float]:
    """(env steps per CPU-second, per wall-second) of ``agents`` jitted learners at table 3.2
    settings in lockstep (`LOCKSTEP_WIDTH` slots, empty ones idle), paper-size baseline runs
    that do not end within the timing; after the compile. All of XLA's threads are counted."""
    # JAX and the jitted learners: 1.9 s; only the jax-backend rates need them
    import jax

    from howwhy.inference.rl.jax_learners import LOCKSTEP_WIDTH, Settings, _iterate_all, new_agent
    from howwhy.inference.rl.jax_protocol import new_schedule

    settings = Settings.from_hyperparameters(algo, Hyperparameters(), OBS_SIZE, NUM_ACTIONS)
    env = openlock_jax_env()
    slots = -(-agents // LOCKSTEP_WIDTH) * LOCKSTEP_WIDTH
    states = []
    for seed in range(slots):
        config = ProtocolConfig(algo, "U", "CE4", "baseline", PAPER.iterations, 700, seed)
        schedule = new_schedule(jax_parts(config), PAPER.iterations, 2, 6, PAPER.iterations)
        if seed >= agents:  # an empty slot
            schedule = schedule._replace(finished=np.bool_(True))
        env_config = jax_env_config(config)
        states.append((new_agent(settings, env, env_config, schedule, seed), env_config))
    chunks = [
        jax.tree.map(lambda *x: jax.numpy.stack(x), *states[i : i + LOCKSTEP_WIDTH])
        for i in range(0, slots, LOCKSTEP_WIDTH)
    ]

    def iterate(chunks):
        return [(_iterate_all(settings, env, batch, configs), configs) for batch, configs in chunks]

    chunks = jax.block_until_ready(iterate(chunks))  # the compile and a first update
    before = sum(int(batch.schedule.steps.sum()) for batch, _ in chunks)
    wall, cpu = time.perf_counter(), time.process_time()
    for _ in range(iterations):
        chunks = iterate(chunks)
    jax.block_until_ready(chunks)
    cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
    steps = sum(int(batch.schedule.steps.sum()) for batch, _ in chunks) - before
    return steps / cpu, steps / wall


def validate(reference: str, candidate: str, every: int = 10) -> None:
    """Print `compare_backends` of two sweeps' run folders (the units finished so far)."""

    def units(folder):
        paths = sorted(Path(folder).glob("openlock-rl/units/*.json"))
        return {p.stem: json.loads(p.read_text())["result"] for p in paths}

    rows = compare_backends(units(reference), units(candidate), every)
    print(
        f"mean attempts per 4-lever room, {reference} (sb3) vs {candidate} (jax); agree = no "
        f"checkpoint (every {every}th iteration, the last) differs by Welch's t-test at 5% / k "
        "(k checkpoints) and the final attempts do not differ by Welch's test at 5%"
    )
    print("| algo | schema | phase | seeds | iterations: sb3 / jax | final (sd): sb3 / jax | "
          "worst gap (pooled sd) | lowest checkpoint p | final: Welch p | Mann-Whitney p | "
          "agree |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        points = ", ".join(f"{i}: {a:.0f} / {b:.0f}" for i, a, b in r["checkpoints"])
        final = (f"{r['final'][0]:.1f} ({r['final_sd'][0]:.1f}) / "
                 f"{r['final'][1]:.1f} ({r['final_sd'][1]:.1f})")  # fmt: skip
        print(
            f"| {r['algo']} | {r['schema']} | {r['phase']} | {r['seeds'][0]} / {r['seeds'][1]} "
            f"| {points} | {final} | {r['worst_gap_in_pooled_sd']:.2f} | "
            f"{r['lowest_checkpoint_p']:.3f} | {r['welch_p']:.3f} | "
            f"{r['mann_whitney_p']:.3f} | {'yes' if r['agree'] else 'NO'} |"
        )


def main():
    bare = bare_env_step_s()
    print(f"bare OpenLockEnv: {1 / bare:,.0f} steps/s")
    print("env steps per CPU-second and per wall-second, table 3.2 settings (batch 2048):")
    print("learner  backend  agents  steps/CPU-s  steps/wall-s  vs sb3 per CPU-s")
    cpu_rate = {}
    for algo in ("ppo", "a2c", "trpo"):
        sb3_cpu, sb3_wall = sb3_rates(algo)
        cpu_rate[("sb3", algo)] = sb3_cpu
        print(f"{algo:7}  sb3      {1:6}  {sb3_cpu:11,.0f}  {sb3_wall:12,.0f}")
        for agents in (1, 64):
            rate, wall = jax_rates(algo, agents)
            cpu_rate[("jax", algo, agents)] = rate
            print(f"{algo:7}  jax      {agents:6}  {rate:11,.0f}  {wall:12,.0f}  "
                  f"{rate / sb3_cpu:14.1f}x")  # fmt: skip
    for algo in ("dqn", "dqn-per"):
        cpu_rate[("sb3", algo)] = sb3_rates(algo)[0]
        print(f"{algo:7}  sb3      {1:6}  {cpu_rate[('sb3', algo)]:11,.0f}")
    cpu_rate[("sb3", "maml")] = 1 / maml_cpu_step_s()
    print(f"maml     sb3      {1:6}  {cpu_rate[('sb3', 'maml')]:11,.0f}")

    cells = PAPER.cells()
    units = len(cells) * PAPER.seeds

    def matrix_hours(jax_too: bool) -> float:
        seconds = 0.0
        for algo, _, _, phase in cells:
            rate = cpu_rate.get(("jax", algo, 64)) if jax_too else None
            seconds += paper_run_steps(phase) / (rate or cpu_rate[("sb3", algo)])
        return seconds * PAPER.seeds / 3600

    print(
        f"full paper matrix, {len(cells)} cells x {PAPER.seeds} seeds = {units} units, every "
        "trial at the 700-attempt limit (an upper bound), from CPU time:"
    )
    for label, jax_too in (("all on sb3", False), ("ppo / a2c / trpo on jax", True)):
        hours = matrix_hours(jax_too)
        print(f"  {label}: <= {hours:,.0f} CPU-hours (on 2 cores: <= {hours / 2:,.0f} h)")
    u_cells = [c for c in cells if c[0] in ("ppo", "a2c", "trpo") and c[1] == "U"]
    for backend, key in (("sb3", lambda a: ("sb3", a)), ("jax", lambda a: ("jax", a, 64))):
        hours = sum(paper_run_steps(p) / cpu_rate[key(a)] for a, _, _, p in u_cells) / 3600
        print(
            f"  `rl sweep --scale paper --algos ppo,a2c,trpo --rewards U --seeds 3` on {backend}:"
            f" <= {hours * PAPER.seeds:,.1f} CPU-hours"
        )
    print(f"(measured on {os.cpu_count()} cores; torch threads 1, XLA's own threads counted)")


def maml_cpu_step_s(iterations: int = 2) -> float:
    config = ProtocolConfig(algo="maml", schema="CE4", iterations=iterations, attempt_limit=700)
    cpu = time.process_time()
    result = run_protocol(config)
    return (time.process_time() - cpu) / result["env_steps"]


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
    parser.add_argument(
        "--validate",
        nargs=2,
        metavar=("SB3_RUN", "JAX_RUN"),
        help="print the agreement of two sweeps' run folders, the same matrix on each backend",
    )
    arguments = parser.parse_args()
    if arguments.validate:
        validate(*arguments.validate)
    elif arguments.trace_from:
        trace_from(arguments.trace_from)
    elif arguments.dqn_trace:
        dqn_trace(arguments.dqn_trace, arguments.attempt_limit)
    elif arguments.dqn_drift:
        dqn_drift(arguments.dqn_drift)
    else:
        main()
