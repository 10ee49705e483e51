"""Bottle world speed: physics frames per second, one episode, the full 465-run robot study.

Each figure is printed next to a baseline timed in the same run:
- frames: the world's frames (mechanism + motor control + sensors + physics with contacts)
  against bare ``stepSimulation`` calls on the freshly reset scene (gripper in the air, no
  contacts), so the ratio is what the world costs over pybullet's cheapest step;
- episode: one GEP episode on bottle 2 against replaying its action sequence with no planner;
- study: 5 bottles x 3 planners x 31 runs on the local process pool (2 workers) against the same
  units in one process (``--runs`` scales it down). Target: under 15 minutes on 2 cores.

Run: ``python benchmarks/bottle.py [--runs 31] [--workers 2]``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from harness import best_time, report

from howwhy.inference.planner_names import PLANNERS
from howwhy.models.haptic import HapticConfig, HapticModel
from howwhy.sims.bottle.names import ACTIONS, CHI_SQUARE_BOTTLES
from howwhy.sims.bottle.world import ACTION_FRAMES, BottleWorld
from howwhy.studies.bottle import robot as br
from howwhy.studies.bottle.episodes import load_planner, run_episode
from howwhy.studies.bottle.haptic_training import default_haptic_weights
from howwhy.studies.run.executor import LocalExecutor

SENTENCE = "approach grasp push twist unpush ungrasp move grasp push twist unpush pull".split()


def frames_per_second() -> None:
    world = BottleWorld("2", seed=0)

    def sentence():
        world.reset(0)
        for action in SENTENCE:
            world.execute(action)

    frames = sum(ACTION_FRAMES[a] for a in SENTENCE)

    def bare():
        world.reset(0)
        for _ in range(frames):
            world._client.stepSimulation()

    candidate, baseline = best_time(sentence, 3), best_time(bare, 3)
    report("world frames", candidate, baseline, "bare stepSimulation", f"{frames} frames")
    print(f"  -> {frames / candidate:,.0f} world frames/s, {frames / baseline:,.0f} bare steps/s")
    world.close()


def one_episode(weights: Path) -> None:
    planner = load_planner("gep", weights)
    actions = run_episode("2", planner, seed=0)["actions"]

    def episode():
        run_episode("2", planner, seed=0)

    def replay():
        with BottleWorld("2", seed=0) as world:
            for action in actions:
                world.execute(action)

    report(
        "GEP episode",
        best_time(episode, 3),
        best_time(replay, 3),
        "scripted replay",
        f"bottle 2, {len(actions)} actions",
    )


def full_study(weights: Path, runs: int, workers: int) -> None:
    bottles = CHI_SQUARE_BOTTLES

    def study(executor):
        def run_units(fn, arguments):
            results = dict(executor.run(fn, arguments.values()))
            return {key: results[i] for i, key in enumerate(arguments)}

        return br.run_matrix(bottles, PLANNERS, runs, 0, br.weights_text(weights), run_units)

    pool = LocalExecutor(workers)
    started = time.perf_counter()
    study(pool)
    parallel = time.perf_counter() - started
    pool.close()
    started = time.perf_counter()
    study(LocalExecutor(1))
    serial = time.perf_counter() - started
    units = len(bottles) * len(PLANNERS) * runs
    report(f"robot study, {workers} workers", parallel, serial, "1 process", f"{units} runs")
    print(f"  -> {units} runs in {parallel:.1f} s (target: 900 s for 465 runs on 2 cores)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=31, help="runs per cell (default 31)")
    parser.add_argument("--workers", type=int, default=2, help="pool size (default 2)")
    parser.add_argument(
        "--weights",
        type=Path,
        default=default_haptic_weights(),
        help="haptic weights (default: the `howwhy bottle train` cache; untrained if absent)",
    )
    args = parser.parse_args()
    frames_per_second()
    with tempfile.TemporaryDirectory() as folder:
        weights = args.weights
        if not weights.exists():
            # Runs then last longer (an untrained haptic planner runs to the action limit).
            print(f"no weights at {weights}: timing with an untrained haptic model")
            weights = Path(folder) / "haptic.pt"
            HapticModel(HapticConfig(action_names=ACTIONS)).save(weights)
        one_episode(weights)
        full_study(weights, args.runs, args.workers)


if __name__ == "__main__":
    main()
