"""Study: model-free RL baselines on OpenLock (section 3.3.3-3.4.2, tables 3.1-3.2, figure 3.6).

Runs the algorithm x reward x schema x phase x seed matrix through the executor (one unit per
run, resumable; each trained agent saved beside its unit file as ``units/<unit>/agent.zip``, an
agent file of `howwhy.inference.rl.agent_file`, data that loads without running code), then
writes the per-iteration curves, a table of final performance and transfer gaps with their
spread over seeds, a figure like 3.6 with a min-max band over seeds and a reading against the
dissertation's claims. Phases: baseline, congruent transfer ("transfer") and incongruent
transfer. The data are simulated agents in the simulated OpenLock room.
"""

from __future__ import annotations

import base64
import hashlib
import json
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from howwhy.inference.rl.agent_file import FORMAT, one_line
from howwhy.inference.rl.names import ALGORITHMS, resolve_backend
from howwhy.sims.openlock import NUM_ACTIONS, OBS_SIZE
from howwhy.sims.openlock.names import REWARD_STRATEGIES, TARGET_SCHEMAS
from howwhy.studies.openlock.names import (
    MAML_DEFINED,
    MAML_REWARD,
    PHASES,
)
from howwhy.studies.openlock.trials import openlock_env
from howwhy.studies.run import atomic
from howwhy.studies.run.registry import study
from howwhy.studies.run.report import HELD_TEXT, verdict


@dataclass(frozen=True)
class Matrix:
    """Which cells to run and at what protocol size."""

    algos: tuple[str, ...]
    rewards: tuple[str, ...]
    schemas: tuple[str, ...] = TARGET_SCHEMAS
    phases: tuple[str, ...] = PHASES
    iterations: int = 200
    attempt_limit: int = 700
    seeds: int = 3  # agents per cell, each with its own seed (the spread of every figure)
    hyperparameters: dict = field(default_factory=dict)
    backend: str | None = None  # "jax" or "sb3" for every learner; None: each learner's default

    def __post_init__(self):
        if self.seeds < 1:
            raise ValueError(f"seeds: must be at least 1, got {self.seeds}")
        for name, allowed in (
            ("algos", ALGORITHMS),
            ("rewards", REWARD_STRATEGIES),
            ("schemas", TARGET_SCHEMAS),
            ("phases", PHASES),
        ):
            chosen = getattr(self, name)
            if not chosen:
                raise ValueError(f"{name}: empty (choose from {', '.join(allowed)})")
            unknown = [value for value in chosen if value not in allowed]
            if unknown:
                raise ValueError(f"{name}: {unknown} not in {', '.join(allowed)}")
        if "maml" in self.algos and MAML_REWARD not in self.rewards:
            raise ValueError(
                f"rewards: {MAML_DEFINED}, and {MAML_REWARD} is not among {list(self.rewards)}"
            )
        self.backends()  # refuses an unknown backend, or jax for a learner it has not

    def backends(self) -> dict[str, str]:
        """The backend each chosen learner runs on: the given one, else its default, or sb3
        when SB3 constructor arguments are set for it (``ppo.batch_size``)."""
        sb3_arguments = {key.partition(".")[0] for key in self.hyperparameters if "." in key}
        return {
            algo: resolve_backend(algo, self.backend or ("sb3" if algo in sb3_arguments else None))
            for algo in self.algos
        }

    def cells(self) -> list[tuple[str, str, str, str]]:
        cells = []
        for algo in self.algos:
            # the dissertation ran MAML with reward U only (section 3.4.2)
            rewards = (MAML_REWARD,) if algo == "maml" else self.rewards
            for reward in rewards:
                for schema in self.schemas:
                    for phase in self.phases:
                        cells.append((algo, reward, schema, phase))
        return cells

    @classmethod
    def from_options(cls, scale: str, options: Mapping[str, Any]) -> Matrix:
        """The scale's matrix (`MATRICES`) with the cells and sizes in ``options`` (the keys of
        `MATRIX_OPTIONS`, as `howwhy rl sweep` gives them); "set" is laid over the scale's
        hyper-parameters. The study's options type (`howwhy.studies.run.options`)."""
        unknown = set(options) - set(MATRIX_OPTIONS)
        if unknown:
            raise ValueError(
                f"openlock-rl options: unknown {sorted(unknown)} (known: {MATRIX_OPTIONS})"
            )
        matrix = MATRICES[scale]
        options = dict(options)
        given = options.pop("set", None) or {}
        hyperparameters = {**matrix.hyperparameters, **given}
        overrides = {  # JSON gives lists where the matrix holds tuples
            key: tuple(value) if isinstance(getattr(matrix, key), tuple) else value
            for key, value in options.items()
        }
        chosen = replace(matrix, **overrides, hyperparameters=hyperparameters)
        check_hyperparameters(
            hyperparameters, "--set", chosen.algos if given else (), given, chosen.backends()
        )
        return chosen

    def record(self) -> dict:
        """The matrix as config.json and results.json hold it."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in vars(self).items()}


# Quick: 2 algorithms x reward U x CC4/CE4 x baseline/congruent transfer, one seed, 4
# iterations, 80 attempts per room and 256-step batches (PPO minibatch 128, MAML support/query
# 256): about a minute on 2 cores, far too short for learning to show.
QUICK_HYPERPARAMETERS = {
    "batch_size": 256,
    "learning_starts": 256,
    "replay_size": 5000,
    "ppo_minibatch": 128,
    "maml_support_steps": 256,
    "maml_query_steps": 256,
}
MATRICES = {
    "quick": Matrix(
        ("ppo", "a2c"),
        ("U",),
        phases=("baseline", "transfer"),
        iterations=4,
        attempt_limit=80,
        seeds=1,
        hyperparameters=QUICK_HYPERPARAMETERS,
    ),
    "paper": Matrix(ALGORITHMS, REWARD_STRATEGIES),
}
# The options of `howwhy rl sweep` (ctx.options): a subset of the matrix, the rest from the scale;
# "set" holds hyper-parameter overrides (`--set ppo.batch_size=64`) laid over the scale's.
MATRIX_OPTIONS = (
    "algos",
    "rewards",
    "schemas",
    "phases",
    "iterations",
    "attempt_limit",
    "seeds",
    "set",
    "backend",
)


# Hyper-parameters of the SB3-only learners (DQN, MAML): set for a jitted learner they would
# change nothing, so they are refused (SB3 constructor arguments likewise)
JAX_MEANINGLESS = ("replay_size", "epsilon_start", "epsilon_end", "epsilon_interval",
                   "learning_starts", "dqn_target_update", "dqn_exploration", "maml_inner_lr",
                   "maml_support_steps", "maml_query_steps")  # fmt: skip


def check_hyperparameters(
    overrides: dict, source: str, algos=(), given=None, backends: dict | None = None
) -> None:
    """Refuse bad overrides before any unit runs, naming where they came from: unknown keys,
    wrong types and ranges (`Hyperparameters`), then whatever the learners of ``algos`` refuse
    when built with them on a real room (SB3 checks some arguments only in its constructor);
    that error names the keys of ``given`` (those the user set) that reach the learner. A
    learner on the jax backend (``backends``) refuses settings it has no use for."""
    # SB3, torch and JAX: 2 s; `howwhy rl --help` and every study command import this module
    from howwhy.inference.rl.agents import Hyperparameters, make_agent
    from howwhy.inference.rl.jax_learners import Settings
    from howwhy.inference.rl.maml import MAML, mlp_policy, policy_gradient_loss

    source = source.lstrip("-")
    try:
        h = Hyperparameters().with_overrides(**overrides)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{source}: {error}") from None
    named = overrides if given is None else given
    env = openlock_env(TARGET_SCHEMAS[0], 7, 700, REWARD_STRATEGIES[0]) if algos else None
    on_jax = [algo for algo in algos if (backends or {}).get(algo) == "jax"]
    unused = [key for key in named if key in JAX_MEANINGLESS]
    if on_jax and len(on_jax) == len(algos) and unused:  # no learner of the run reads it
        raise ValueError(
            f"{source}: {unused[0]} has no meaning for {', '.join(on_jax)} on the jax backend "
            "(it sets DQN or MAML; use --backend sb3)"
        )
    for algo in algos:
        if algo in on_jax:
            try:
                Settings.from_hyperparameters(algo, h, OBS_SIZE, NUM_ACTIONS)
            except ValueError as error:
                raise ValueError(f"{source}: {error}") from None
            continue
        try:
            if algo == "maml":
                size, actions = int(env.observation_space.shape[0]), int(env.action_space.n)
                model = mlp_policy(size, actions, h.hidden)
                MAML(model, policy_gradient_loss, inner_lr=h.maml_inner_lr)
            else:
                make_agent(algo, env, 0, h)
        except (AssertionError, TypeError, ValueError) as error:
            keys = [key for key in named if "." not in key or key.startswith(f"{algo}.")]
            settings = " ".join(f"{key}={json.dumps(named[key])}" for key in keys)
            raise ValueError(
                f"{source}: {settings or 'these settings'}: {algo} cannot be built with them "
                f"({one_line(error)})"
            ) from None


def cell_key(algo: str, reward: str, schema: str, phase: str, seed_index: int | None = None) -> str:
    key = f"{algo}_{reward}_{schema}_{phase}"
    return key if seed_index is None else f"{key}_seed{seed_index}"


def run_cell(config: dict) -> dict:
    """Executor unit: one protocol run (module-level so that it pickles); the trained agent
    comes back inside the result as bytes, never as a path on the worker's disk."""
    from howwhy.studies.openlock.rl_protocol import ProtocolConfig, run_protocol  # SB3: 1.1 s

    config = dict(config)
    backend = config.pop("backend", None)
    return run_protocol(ProtocolConfig(**config), backend=backend)


# Units of the jitted learners go to the executor this many at a time: two lockstep widths (a
# task's agents take the slots of those that finish), few enough that an interrupted sweep
# loses little (a task's units are written when it returns).
JAX_UNITS_PER_TASK = 16


def run_cells(arguments: list[tuple[dict]]) -> list[dict]:
    """Executor unit of a group of jax units (``run_cell``'s arguments): each learner's agents
    in one lockstep batch, the results in order and the same as ``run_cell``'s one by one."""
    from howwhy.studies.openlock.rl_protocol import ProtocolConfig, run_protocol_jax  # 1.1 s

    configs = []
    for (config,) in arguments:
        config = dict(config)
        if config.pop("backend", None) != "jax":
            raise ValueError("run_cells: runs units of the jax backend only")
        configs.append(ProtocolConfig(**config))
    results: list[dict | None] = [None] * len(configs)
    for algo in dict.fromkeys(c.algo for c in configs):
        chosen = [i for i, c in enumerate(configs) if c.algo == algo]
        for index, result in zip(chosen, run_protocol_jax([configs[i] for i in chosen]),
                                 strict=True):  # fmt: skip
            results[index] = result
    return results


AGENT_FILE = "agent.zip"  # every learner's (an agent file is a zip of agent.json + weights.pt)


def write_agent(folder, key: str, result: dict) -> dict:
    """``result`` with its agent's bytes written to ``folder/<key>/agent.zip`` and replaced
    by a reference to that file (``{"file": "<key>/agent.zip", "format", "sha256", "bytes"}``,
    the file relative to ``folder``), so that a unit's JSON holds no agent bytes."""
    agent = result.get("agent")
    if not (isinstance(agent, dict) and "base64" in agent):
        return result
    data = base64.b64decode(agent["base64"])
    name = f"{key}/{AGENT_FILE}"
    atomic.write_atomically(folder / name, lambda tmp: tmp.write_bytes(data))
    reference = {
        "file": name,
        "format": agent["format"],
        "sha256": hashlib.sha256(data).hexdigest(),
        "bytes": len(data),
    }
    return {**result, "agent": reference}


def agent_file_problem(folder, key: str, result: dict) -> str | None:
    """Why a stored unit's agent file cannot be trusted (missing, in an older format that holds
    pickles or lacks a description, or not the bytes its unit file names by sha256), or None
    when it is intact."""
    agent = result.get("agent")
    if not (isinstance(agent, dict) and {"file", "sha256"} <= set(agent)):
        return f"units/{key}.json names no agent file"
    path = folder / agent["file"]
    if agent.get("format") != FORMAT:
        return (
            f"its agent file {path} is in the older {agent.get('format')!r} format, "
            "not an agent file"
        )
    if not path.is_file():
        return f"its agent file {path} is missing"
    if hashlib.sha256(path.read_bytes()).hexdigest() != agent["sha256"]:
        return f"its agent file {path} does not match the sha256 in units/{key}.json"
    return None


def save_agents(folder, results: dict) -> None:
    """Write each result's agent to ``folder/<key>/agent.zip`` (`write_agent`), in place."""
    for key, result in results.items():
        result.update(write_agent(folder, key, result))


def smooth(curve, window: int) -> np.ndarray:
    """Trailing moving average; like figure 3.6 it drops the last ``window - 1`` points."""
    curve = np.asarray(curve, dtype=float)
    window = max(1, min(window, len(curve)))
    return np.convolve(curve, np.ones(window) / window, mode="valid")


def run_matrix(ctx, matrix: Matrix) -> dict:
    """Run every cell x seed of ``matrix`` as a resumable unit and write the study's artifacts."""
    arguments = {}
    backends = matrix.backends()
    for algo, reward, schema, phase in matrix.cells():
        for index in range(matrix.seeds):
            config = {
                "algo": algo,
                "reward": reward,
                "schema": schema,
                "phase": phase,
                "iterations": matrix.iterations,
                "attempt_limit": matrix.attempt_limit,
                # one seed per (algorithm, reward, schema, index): the phases of a seed are paired
                "seed": ctx.seed_for(algo, reward, schema, index),
                "hyperparameters": matrix.hyperparameters,
                "backend": backends[algo],
            }
            arguments[cell_key(algo, reward, schema, phase, index)] = (config,)
    units = ctx.folder / "units"

    def intact(key: str, result: dict) -> bool:
        # a unit whose agent file is gone or altered is recomputed (its curves alone would leave
        # a run folder that cannot give back the agent it reports), and says so
        problem = agent_file_problem(units, key, result)
        if problem:
            print(f"openlock-rl: recomputing unit {key}: {problem}", file=sys.stderr)
        return problem is None

    def store(key: str, result: dict) -> dict:
        return write_agent(units, key, result)

    on_jax = {k: a for k, a in arguments.items() if a[0]["backend"] == "jax"}
    on_sb3 = {k: a for k, a in arguments.items() if k not in on_jax}
    results = {}
    if on_sb3:
        results |= ctx.units(
            run_cell, on_sb3, description="RL protocol runs", store=store, reuse=intact
        )
    if on_jax:  # each learner's units grouped: its agents share lockstep batches
        ordered = dict(sorted(on_jax.items(), key=lambda item: item[1][0]["algo"]))
        results |= ctx.units(
            run_cell,
            ordered,
            description="RL protocol runs (jax, lockstep)",
            store=store,
            reuse=intact,
            batch=(run_cells, JAX_UNITS_PER_TASK),
        )
    results = {key: results[key] for key in arguments}
    write_curves(ctx, results)
    rows = final_table(results)
    ctx.table(
        "final_performance",
        rows,
        f"Final attempts per room (mean of the last 10% of {matrix.iterations} iterations, "
        f"limit {matrix.attempt_limit}) on 4-lever rooms, mean over {matrix.seeds} seed(s) "
        "with sd, min and max; transfer_gap = transfer - baseline (congruent), incongruent_gap "
        "= incongruent - baseline, paired by seed, > 0 is negative transfer; *_mean_attempts "
        "and mean_gap: the same over all iterations",
    )
    ctx.figure("attempts_per_iteration", figure_3_6(results, matrix), figure_reading(matrix))
    lines = declare_findings(ctx, rows, matrix)
    for line in lines:
        ctx.note(line)
    return {
        "headline": headline(rows, matrix),
        "matrix": matrix.record(),
        "cells": len(results),
        "final": rows,
        "findings": lines,
        "backends": backends,
        "env_steps": int(sum(r["env_steps"] for r in results.values())),
        "cpu_seconds": round(sum(r["seconds"] for r in results.values()), 1),
    }


def declare_findings(ctx, rows: list[dict], matrix: Matrix) -> list[str]:
    """Record `assess`'s claims with ``ctx.finding`` (`report.verdict` decides: a claim about
    the end of the dissertation's training is assessed only at its size) and return the lines
    the study notes for them, a scale caveat first when the run is smaller."""
    paper = MATRICES["paper"]
    assessable = (
        matrix.iterations >= paper.iterations and matrix.attempt_limit >= paper.attempt_limit
    )
    lines = []
    for finding in assess(rows, matrix):
        if finding["note"]:
            lines.append(f"{finding['claim']}: {finding['measured']}")
            continue
        holds = verdict(assessable=assessable, passed=finding["passed"])
        ctx.finding(finding["claim"], holds, finding["measured"], test=finding["test"])
        lines.append(f"{finding['claim']}: {HELD_TEXT[holds][0]} ({finding['measured']})")
    if not assessable:
        lines.insert(
            0,
            (
                f"Scale caveat: {matrix.iterations} iterations x {matrix.attempt_limit} attempts "
                f"per room, against the dissertation's {paper.iterations} x {paper.attempt_limit}; "
                + (
                    # a uniform policy finds a 4-lever solution about once per 1,100 attempts
                    "at this size a random policy rarely finds a 4-lever solution, so the claims "
                    "below are tested only at paper scale (`howwhy rl sweep --scale paper`)"
                    if matrix.attempt_limit < paper.attempt_limit
                    else "the claims below are read after these iterations only, not after "
                    f"the dissertation's {paper.iterations}"
                )
            ),
        )
    return lines


def write_curves(ctx, results: dict) -> None:
    rows = []
    for key, r in results.items():
        for i, (a, s, w) in enumerate(
            zip(r["attempts"], r["solutions_found"], r["reward_per_attempt"], strict=True)
        ):
            rows.append(
                {
                    "unit": key,
                    "algo": r["algo"],
                    "reward": r["reward"],
                    "schema": r["schema"],
                    "phase": r["phase"],
                    "seed": r["seed"],
                    "iteration": i,
                    "attempts": a,
                    "solutions_found": s,
                    "reward_per_attempt": w,
                }
            )
    ctx.table("curves", rows, "Per-iteration attempts, solution fraction and reward per attempt")


def _runs(results: dict, algo: str, reward: str, schema: str, phase: str) -> dict[int, dict]:
    """The runs of one cell keyed by seed."""
    return {
        r.get("seed", 0): r
        for r in results.values()
        if (r["algo"], r["reward"], r["schema"], r["phase"]) == (algo, reward, schema, phase)
    }


def _spread(values) -> dict:
    values = np.asarray(values, dtype=float)
    return {
        "mean": float(values.mean()),
        "sd": float(values.std(ddof=1)) if len(values) > 1 else 0.0,
        "min": float(values.min()),
        "max": float(values.max()),
    }


def final_table(results: dict) -> list[dict]:
    """One row per (algorithm, reward, schema): each phase's final attempts as mean, sd, min and
    max over seeds, and the transfer gaps paired by seed (mean and sd)."""
    rows = []
    groups = sorted({(r["algo"], r["reward"], r["schema"]) for r in results.values()})
    for algo, reward, schema in groups:
        row = {"algo": algo, "reward": reward, "schema": schema}
        runs = {phase: _runs(results, algo, reward, schema, phase) for phase in PHASES}
        row["seeds"] = max(len(r) for r in runs.values())
        for phase in PHASES:
            cell = runs[phase]
            final = _spread([r["final_attempts"] for r in cell.values()]) if cell else None
            row[f"{phase}_attempts"] = final["mean"] if cell else ""
            for name in ("sd", "min", "max"):
                row[f"{phase}_attempts_{name}"] = final[name] if cell else ""
            row[f"{phase}_solutions"] = (
                _spread([r["final_solutions_found"] for r in cell.values()])["mean"] if cell else ""
            )
            # mean over every iteration: how fast it learnt, where the final level cannot tell
            row[f"{phase}_mean_attempts"] = (
                _spread([np.mean(r["attempts"]) for r in cell.values()])["mean"] if cell else ""
            )
        for phase, names in (
            ("transfer", ("transfer_gap", "mean_gap")),
            ("incongruent", ("incongruent_gap", "incongruent_mean_gap")),
        ):
            paired = sorted(set(runs["baseline"]) & set(runs[phase]))
            for column, key in zip(names, ("final_attempts", "attempts"), strict=True):
                if not paired:
                    row[column] = ""
                    row[f"{column}_sd"] = ""
                    continue
                gaps = [
                    float(np.mean(runs[phase][s][key]) - np.mean(runs["baseline"][s][key]))
                    for s in paired
                ]
                spread = _spread(gaps)
                row[column] = spread["mean"]
                row[f"{column}_sd"] = spread["sd"]
        rows.append(row)
    return rows


def smoothing_window(matrix: Matrix) -> int:
    """Iterations per moving-average point of the figure (10 at paper scale)."""
    return max(1, matrix.iterations // 20)


FIGURE_COLUMNS = 3  # panels per row of figure 3.6


def figure_3_6(results: dict, matrix: Matrix):
    import matplotlib.pyplot as plt  # 0.28 s (see check_hyperparameters)

    reward = "U" if "U" in matrix.rewards else matrix.rewards[0]
    algos = matrix.algos
    # at most FIGURE_COLUMNS panels a row (each schema's algorithms wrap onto further rows),
    # so that the paper scale's 6 algorithms stay readable at a page's width
    columns = min(FIGURE_COLUMNS, len(algos))
    per_schema = -(-len(algos) // columns)
    fig, axes = plt.subplots(
        len(matrix.schemas) * per_schema,
        columns,
        figsize=(2.6 * columns + 1, 2.4 * len(matrix.schemas) * per_schema),
        sharey=True,
        squeeze=False,
    )
    window = smoothing_window(matrix)
    colours = {"baseline": "tab:blue", "transfer": "tab:red", "incongruent": "tab:orange"}
    for schema_index in range(len(matrix.schemas)):  # each schema's last row may have gaps
        for index in range(len(algos), per_schema * columns):
            axes[schema_index * per_schema + index // columns, index % columns].set_visible(False)
    for schema_index, schema in enumerate(matrix.schemas):
        for index, algo in enumerate(algos):
            row, col = schema_index * per_schema + index // columns, index % columns
            ax = axes[row, col]
            for phase in PHASES:
                runs = _runs(results, algo, reward, schema, phase)
                if not runs:
                    continue
                curves = np.array([smooth(r["attempts"], window) for r in runs.values()])
                x = np.arange(curves.shape[1])
                label = {"transfer": "congruent transfer"}.get(phase, phase)
                ax.plot(x, curves.mean(0), color=colours[phase], label=label, lw=1.2)
                if len(curves) > 1:  # min-max band over seeds
                    ax.fill_between(
                        x, curves.min(0), curves.max(0), color=colours[phase], alpha=0.2, lw=0
                    )
            ax.axhline(matrix.attempt_limit, color="grey", ls=":", lw=0.8)
            ax.axhline(4, color="green", ls=":", lw=0.8)  # optimal: N + 1 for 3 solutions
            ax.set_ylim(0, 1.05 * matrix.attempt_limit)
            ax.set_title(f"{algo} {schema}", fontsize=9)
            if row == len(axes) - 1 or index + columns >= len(algos):
                ax.set_xlabel("iteration")
            if col == 0:
                ax.set_ylabel("attempts per room")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"simulated RL agents, reward {reward} (synthetic data)", fontsize=9)
    fig.tight_layout()
    return fig


def figure_reading(matrix: Matrix) -> str:
    window = smoothing_window(matrix)
    return (
        f"Like figure 3.6: attempts per 4-lever room, moving average over {window} iterations, "
        "baseline (from scratch) vs congruent and incongruent transfer (after 3-lever training),"
        f" per algorithm and schema; line: mean over {matrix.seeds} seed(s), band: their min-max; "
        "dotted: the attempt limit (grey) and the optimal 4 attempts (green)"
    )


def _final(rows, algo, schema, phase, reward="U", column="attempts"):
    for row in rows:
        if (row["algo"], row["schema"], row["reward"]) == (algo, schema, reward):
            value = row.get(f"{phase}_{column}", "")
            return None if value == "" else value
    return None


def _sd(rows, algo, schema, phase) -> str:
    sd = _final(rows, algo, schema, phase, column="attempts_sd")
    return "" if not sd else f" sd {sd:.1f}"


def assess(rows: list[dict], matrix: Matrix) -> list[dict]:
    """Each RL claim of section 3.4.2 as ``{claim, passed, measured, test}``: whether its
    criterion passes on these numbers (``report.verdict`` decides, with the run's scale), the
    numbers seen and the criterion. ``note`` marks a reading the dissertation has no claim for."""
    findings = []
    limit = matrix.attempt_limit

    def add(claim, passed, measured, test, note=False):
        findings.append(
            {"claim": claim, "passed": passed, "measured": measured, "test": test, "note": note}
        )

    for algo in ("ppo", "trpo"):
        cc4, ce4 = _final(rows, algo, "CC4", "baseline"), _final(rows, algo, "CE4", "baseline")
        if cc4 is None or ce4 is None:
            continue
        add(
            f"{algo.upper()} baseline ends at or below about 10 (CC4) / 25 (CE4) attempts",
            cc4 <= 15 and ce4 <= 35,  # "about 10 / 25", with some slack for the seed spread
            f"CC4 {cc4:.1f}{_sd(rows, algo, 'CC4', 'baseline')}, CE4 {ce4:.1f}"
            f"{_sd(rows, algo, 'CE4', 'baseline')}, limit {limit}; CE4/CC4 ratio "
            f"{ce4 / cc4:.2f}, about 2.5 in the dissertation",
            "final baseline attempts CC4 <= 15 and CE4 <= 35",
        )
    # MAML is not fine-tuning: it has its own claim below
    tuned = [r for r in rows if r["transfer_gap"] != "" and r["algo"] != "maml"]
    gaps = [(r["algo"], r["schema"], r["transfer_gap"]) for r in tuned]
    if gaps:
        negative = [g for g in gaps if g[2] > 0]
        positive = [f"{a} {s} ({g:+.1f})" for a, s, g in gaps if g < 0]
        slower = sum(r["mean_gap"] > 0 for r in tuned)
        # a gap "beyond the spread" when its mean exceeds the sd over seeds of the paired gaps
        clear = sum(r["transfer_gap"] > (r["transfer_gap_sd"] or 0) for r in tuned)
        add(
            "Transfer negative in nearly every cell",
            len(negative) >= len(gaps) - 1,
            f"{len(negative)}/{len(gaps)} cells negative (transfer needs more attempts; "
            f"{clear} beyond the sd over seeds); positive: {', '.join(positive) or 'none'} "
            f"(dissertation: only A2C on CC4 positive); over all iterations (mean attempts) "
            f"{slower}/{len(gaps)} negative",
            "transfer_gap > 0 in all cells but at most one",
        )
    both = [
        r
        for r in rows
        if r["algo"] != "maml" and r["transfer_attempts"] != "" and r["incongruent_attempts"] != ""
    ]
    if both:
        harder = [
            f"{r['algo']} {r['schema']} ({r['incongruent_attempts'] - r['transfer_attempts']:+.1f})"
            for r in both
        ]
        worse = sum(r["incongruent_attempts"] > r["transfer_attempts"] for r in both)
        add(
            "Incongruent transfer (CE3 -> CC4, CC3 -> CE4) against congruent",
            None,
            f"more final attempts than congruent in {worse}/{len(both)} cells (incongruent - "
            f"congruent: {', '.join(harder)}); the causal model and people find congruent "
            "transfer easier on CE4 (section 3.4.1), the dissertation reports no incongruent "
            "RL runs",
            "",
            note=True,
        )
    dqn = [
        r["baseline_attempts"]
        for r in rows
        if r["algo"] in ("dqn", "dqn-per") and r["baseline_attempts"] != ""
    ]
    if dqn:
        add(
            "DQN-type agents do poorly",
            bool(np.mean(dqn) >= 0.5 * limit),
            f"mean final baseline attempts {np.mean(dqn):.1f} of {limit}",
            "mean final baseline attempts >= half the attempt limit",
        )
    for schema in matrix.schemas:  # section 3.4.2, "Empirical results of MAML"
        maml = _final(rows, "maml", schema, "transfer")
        tuned = _final(rows, "trpo", schema, "transfer")
        oracle = _final(rows, "trpo", schema, "baseline")
        if maml is None or tuned is None or oracle is None:
            continue
        add(
            f"MAML adapts better than fine-tuned TRPO on {schema}",
            maml < tuned,
            f"MAML {maml:.1f} vs TRPO transfer {tuned:.1f}",
            "MAML's final attempts below fine-tuned TRPO's",
        )
        add(
            f"MAML stays worse than TRPO trained on the 4-lever rooms on {schema}",
            maml > oracle,
            f"MAML {maml:.1f} vs TRPO baseline {oracle:.1f}",
            "MAML's final attempts above TRPO's baseline",
        )
    pairs = [
        (
            _final(rows, r["algo"], "CC4", "baseline", r["reward"]),
            _final(rows, r["algo"], "CE4", "baseline", r["reward"]),
        )
        for r in rows
        if r["schema"] == "CC4"
    ]
    pairs = [p for p in pairs if None not in p]
    if pairs:
        harder = sum(ce > cc for cc, ce in pairs)
        add(
            "CE4 harder than CC4 for RL too",
            harder == len(pairs),
            f"more final attempts on CE4 in {harder}/{len(pairs)} cells",
            "CE4's final baseline attempts above CC4's in every cell",
        )
    return findings


def headline(rows: list[dict], matrix: Matrix) -> str:
    parts = []
    for row in rows:
        if row["reward"] != ("U" if "U" in matrix.rewards else matrix.rewards[0]):
            continue
        b, t = row["baseline_attempts"], row["transfer_attempts"]
        fmt = lambda v: "-" if v == "" else f"{v:.0f}"  # noqa: E731
        parts.append(f"{row['algo']} {row['schema']} {fmt(b)}/{fmt(t)}")
    return (
        f"final attempts per 4-lever room, baseline/transfer (limit {matrix.attempt_limit}, "
        f"{matrix.iterations} iterations): " + ", ".join(parts)
    )


@study(
    "openlock-rl",
    title="Model-free RL baselines (DQN, DQN-PE, A2C, TRPO, PPO, MAML) on simulated OpenLock",
    chapter="chapter 3",
    synthetic=True,
    options=Matrix,
)
def openlock_rl(ctx):
    """``ctx.options``: the `Matrix` of `howwhy rl sweep`'s options at the run's scale."""
    return run_matrix(ctx, ctx.options)
