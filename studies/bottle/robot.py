"""Chapter 2's robot study (section 2.4.1, figures 2.10-2.11): every bottle x planner.

Every bottle x planner (symbolic, haptic, GEP) is run ``runs`` times in the pybullet world
(``episodes``); success = the cap is off. Success rates, chi-square tests between planners and
the figures follow. The haptic model the planners use is trained here on SIMULATED
demonstrations, and once more on the real OpenBottle data for its held-out scores
(``haptic_training``), unless the study is given trained ``weights``.

All robot results are from the simulator: they are labelled simulated in every file.

Options (``ctx.options``, from `howwhy bottle study`; none under `howwhy reproduce`): ``bottles``,
``planners``, ``runs``, ``max_actions``, ``epochs``, ``weights`` (a trained haptic model: no
simulated training) and ``real_haptic`` (False: skip the real-data evaluation).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from howwhy.inference.planner_names import PLANNERS
from howwhy.sims.bottle.names import (
    BOTTLES,
    CHI_SQUARE_BOTTLES,
    DEMONSTRATION_BOTTLES,
    GENERALISATION_BOTTLES,
    MODIFIED_CAP_BOTTLES,
)
from howwhy.studies.bottle.episodes import MAX_ACTIONS, load_planner, run_episode
from howwhy.studies.bottle.haptic_training import PAPER_EPOCHS, QUICK_EPOCHS, training_unit
from howwhy.studies.run.registry import study
from howwhy.studies.run.seeds import derive_rng, derive_seed

PAPER_RUNS, QUICK_RUNS = 31, 4


_PLANNER_CACHE: dict[tuple[str, str], Any] = {}


def _cached_planner(name: str, weights: str):
    key = (name, weights)
    if key not in _PLANNER_CACHE:
        _PLANNER_CACHE[key] = load_planner(name, weights or None)
    return _PLANNER_CACHE[key]


def episode_unit(bottle: str, planner: str, seed: int, weights: str, max_actions: int) -> dict:
    """One episode as an executor unit (module level, JSON-able result)."""
    return run_episode(bottle, _cached_planner(planner, weights), seed, max_actions)


def run_matrix(
    bottles: Sequence[str],
    planners: Sequence[str],
    runs: int,
    seed: int,
    weights: str,
    run_units: Callable,
    max_actions: int = MAX_ACTIONS,
) -> dict[str, dict]:
    """Every bottle x planner x run through ``run_units(fn, {key: args})`` (ctx.units or a
    local stand-in); run r on bottle b has the seed of stream ("bottle", b, r) of ``seed``, the
    same for every planner."""
    arguments = {}
    for bottle in bottles:
        for r in range(runs):
            run_seed = derive_seed(seed, "bottle", bottle, r)
            for planner in planners:
                arguments[f"b{bottle}_{planner}_r{r:02d}"] = (
                    bottle,
                    planner,
                    run_seed,
                    weights,
                    max_actions,
                )
    return run_units(episode_unit, arguments)


def success_rates(episodes: dict[str, dict]) -> dict[str, dict[str, float]]:
    """{planner: {bottle: success rate}} over the episodes."""
    tally: dict[str, dict[str, list[bool]]] = {}
    for episode in episodes.values():
        tally.setdefault(episode["planner"], {}).setdefault(episode["bottle"], []).append(
            episode["success"]
        )
    return {
        planner: {
            b: float(np.mean(v)) for b, v in sorted(by_bottle.items(), key=lambda x: int(x[0]))
        }
        for planner, by_bottle in tally.items()
    }


def chi_square_tests(
    episodes: dict[str, dict], bottles: Sequence[str] = CHI_SQUARE_BOTTLES
) -> dict[str, dict[str, float]]:
    """Pearson chi-square (no continuity correction) on the 2x2 table success/failure x
    planner, pooled over ``bottles``, for each pair of planners (as in section 2.4.1)."""
    from scipy.stats import chi2_contingency

    counts: dict[str, list[int]] = {}
    for episode in episodes.values():
        if episode["bottle"] in bottles:
            row = counts.setdefault(episode["planner"], [0, 0])
            row[0 if episode["success"] else 1] += 1
    tests = {}
    for a, b in (("gep", "symbolic"), ("gep", "haptic"), ("symbolic", "haptic")):
        if a not in counts or b not in counts:
            continue
        table = np.array([counts[a], counts[b]])
        if (table.sum(axis=0) == 0).any():  # every run of both succeeded (or failed)
            tests[f"{a}_vs_{b}"] = {"chi2": 0.0, "p": 1.0, "dof": 1, "table": table.tolist()}
            continue
        chi2, p, dof, _ = chi2_contingency(table, correction=False)
        tests[f"{a}_vs_{b}"] = {
            "chi2": float(chi2),
            "p": float(p),
            "dof": int(dof),
            "table": table.tolist(),
        }
    return tests


def success_figure(rates: dict[str, dict[str, float]], runs: int):
    """Figure 2.10 A/B and 2.11: success rate per bottle and planner."""
    import matplotlib.pyplot as plt

    groups = [
        ("A: demonstration bottles", DEMONSTRATION_BOTTLES),
        ("B: unseen bottles", GENERALISATION_BOTTLES),
        ("Fig. 2.11: modified caps", MODIFIED_CAP_BOTTLES),
    ]
    groups = [(t, [b for b in bs if any(b in r for r in rates.values())]) for t, bs in groups]
    groups = [(t, bs) for t, bs in groups if bs]
    fig, axes = plt.subplots(
        1, len(groups), figsize=(3.2 * len(groups) + 1, 3.2), sharey=True, squeeze=False
    )
    colours = {"symbolic": "#4c72b0", "haptic": "#dd8452", "gep": "#55a868"}
    for ax, (title, bottles) in zip(axes[0], groups, strict=True):
        x = np.arange(len(bottles))
        for i, planner in enumerate(p for p in PLANNERS if p in rates):
            heights = [rates[planner].get(b, np.nan) for b in bottles]
            ax.bar(x + (i - 1) * 0.27, heights, 0.27, label=planner, color=colours[planner])
        ax.set_xticks(x, [f"bottle {b}" for b in bottles])
        ax.set_title(title, fontsize=9)
        ax.set_ylim(0, 1.05)
    axes[0][0].set_ylabel(f"success rate ({runs} runs)")
    axes[0][-1].legend(fontsize=8)
    fig.suptitle("SIMULATED robot (pybullet): success per bottle and planner", fontsize=9)
    fig.tight_layout()
    return fig


def force_traces(bottle: str = "2", sentence: Sequence[str] | None = None, seed: int = 0):
    """Per-frame SIMULATED forces of one sentence on ``bottle``: the demonstrator's 26 glove
    force readings and the robot's 3-d gripper force, each with its action segments."""
    from howwhy.sims.bottle import demonstrations as demo
    from howwhy.sims.bottle.world import BottleWorld

    sentence = tuple(sentence or "approach grasp push twist unpush pull".split())
    glove, rng = demo.GloveModel(), derive_rng(seed, "glove-noise")
    world_seed = derive_seed(seed, "world")  # both embodiments face the same bottle
    traces = {}
    for who, gains in (("human", demo.HUMAN_GAINS), ("robot", None)):
        extra = {"gains": gains} if gains else {}
        with BottleWorld(bottle, seed=world_seed, **extra) as world:
            top = world.bottle.body_height + world.bottle.cap_height
            turn0 = world.gripper_pose()[3]
            rows, segments = [], []
            for action in sentence:
                start = len(rows)
                for frame in world.frames(action):
                    pose = world.gripper_pose()
                    rows.append([frame.opening, *frame.force, pose[3] - turn0, pose[2] - top])
                segments.append((action, start, len(rows)))
            hand = np.asarray(rows)
            force = glove.reading(hand, rng)[:, :26] if who == "human" else hand[:, 1:4]
            traces[who] = {"force": force, "segments": segments}
    return traces


def force_figure(traces):
    """Figure 2.5 A and C: glove forces and robot forces, background colour = action."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(8, 4.6), sharex=False)
    palette = plt.get_cmap("tab10")
    titles = {
        "human": "A: simulated demonstrator, 26 glove force sensors",
        "robot": "C: robot gripper force [squeeze, tangential, axial] (N)",
    }
    for ax, who in zip(axes, ("human", "robot"), strict=True):
        trace = traces[who]
        ax.plot(trace["force"], linewidth=0.7)
        for i, (action, start, stop) in enumerate(trace["segments"]):
            ax.axvspan(start, stop, color=palette(i % 10), alpha=0.15, linewidth=0)
            ax.text(
                (start + stop) / 2,
                1.01,
                action,
                transform=ax.get_xaxis_transform(),
                ha="center",
                va="bottom",
                fontsize=7,
            )
        ax.set_title(titles[who], fontsize=9, pad=14)
        ax.set_xlabel("frame (240 Hz)", fontsize=8)
    fig.suptitle("SIMULATED forces of one sentence on bottle 2 (figure 2.5)", fontsize=9)
    fig.tight_layout()
    return fig


def trends(rates: dict[str, dict[str, float]]) -> dict[str, bool | None]:
    """The dissertation's expected trends, checked on these rates (None: not measured)."""

    def get(planner, bottle):
        return rates.get(planner, {}).get(bottle)

    def compare(check):
        try:
            return bool(check())
        except TypeError:
            return None

    seen = [b for b in BOTTLES if get("gep", b) is not None]
    return {
        "gep_best_on_every_bottle": compare(
            lambda: all(get("gep", b) >= max(get("symbolic", b), get("haptic", b)) for b in seen)
        ),
        "symbolic_ahead_of_haptic_on_bottle_1": compare(
            lambda: get("symbolic", "1") > get("haptic", "1")
        ),
        "haptic_ahead_of_symbolic_on_bottle_3": compare(
            lambda: get("haptic", "3") > get("symbolic", "3")
        ),
        # bottles 4 and 5 against the demonstration bottles with the same locks, 1 and 2
        "unseen_symbolic_holds_haptic_drops": compare(
            lambda: (
                np.mean([get("symbolic", b) for b in GENERALISATION_BOTTLES])
                >= np.mean([get("symbolic", b) for b in "12"]) - 0.1
                and np.mean([get("haptic", b) for b in GENERALISATION_BOTTLES])
                < np.mean([get("haptic", b) for b in "12"])
            )
        ),
    }


def headline(rates, tests) -> str:
    parts = []
    for planner in PLANNERS:
        if planner in rates:
            values = " ".join(f"{b}:{rates[planner][b]:.2f}" for b in rates[planner])
            parts.append(f"{planner} [{values}]")
    chi = tests.get("gep_vs_symbolic")
    text = "SIMULATED success " + "; ".join(parts)
    if chi:
        text += f"; GEP vs symbolic chi2(1)={chi['chi2']:.2f} p={chi['p']:.3g}"
    return text


def _check_counts(**counts) -> None:
    """ValueError naming the first option that is not a whole number >= 1 (before any work:
    ``epochs`` 0 would train nothing and hand that model to the planners)."""
    for name, value in counts.items():
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(
                f"bottle-robot option {name} must be a whole number >= 1, got {value!r}"
            )


# ----- the registered study ----------------------------------------------------------------
@study(
    "bottle-robot",
    "Robot opens medicine bottles: symbolic vs haptic vs GEP",
    "chapter 2",
    synthetic=True,
)
def bottle_robot(ctx) -> dict[str, Any]:
    """Section 2.4.1 in the simulator; quick scale: 4 runs per cell and 100 training epochs."""
    options = ctx.options
    bottles = list(options.get("bottles", BOTTLES))
    planners = list(options.get("planners", PLANNERS))
    runs = options.get("runs", QUICK_RUNS if ctx.quick else PAPER_RUNS)
    epochs = options.get("epochs", QUICK_EPOCHS if ctx.quick else PAPER_EPOCHS)
    max_actions = options.get("max_actions", MAX_ACTIONS)
    _check_counts(runs=runs, epochs=epochs, max_actions=max_actions)
    weights = options.get("weights")
    needs_haptic = bool(set(planners) - {"symbolic"})
    # The trainings are independent units: they run side by side on the executor.
    trainings = {}
    if options.get("real_haptic", True):
        trainings["haptic_real"] = ("real", ctx.seed_for("real-haptic"), epochs, "")
    if weights is None and needs_haptic:
        weights = str(ctx.folder / "haptic_simulated.pt")
        trainings["haptic_simulated"] = ("simulated", ctx.seed_for("sim-haptic"), epochs, weights)
    trained = ctx.units(training_unit, trainings, "haptic training") if trainings else {}
    real, info = trained.get("haptic_real"), trained.get("haptic_simulated")
    if real is not None:
        ctx.table(
            "haptic_real",
            [
                {
                    "measure": "next-action accuracy (held-out glove windows)",
                    "model": real["next_action_accuracy"],
                    **real["baselines"],
                },
                {
                    "measure": "next-action accuracy (held-out Baxter run)",
                    "model": real["robot_next_action_accuracy"],
                    **real["robot_baselines"],
                },
            ],
            "haptic model on the REAL OpenBottle data vs majority-class and current-action "
            "baselines",
            synthetic=False,  # real data in a synthetic study: no [SYNTHETIC DATA] label
        )
    if info is not None:
        history = info.pop("history")
        ctx.attach(
            "weights", "haptic_simulated.pt", "haptic model trained on SIMULATED demonstrations"
        )
        ctx.table(
            "haptic_training",
            [{"epoch": i + 1, **losses} for i, losses in enumerate(history)],
            "per-epoch losses (eq. 2.2, 2.3) of the haptic model on SIMULATED demonstrations",
        )
    elif weights:
        ctx.note(f"haptic model: the trained weights {weights}")
    episodes = run_matrix(
        bottles,
        planners,
        runs,
        ctx.seed_for("episodes"),
        weights or "",
        lambda fn, args: ctx.units(fn, args, "robot episodes"),
        max_actions,
    )
    rates = success_rates(episodes)
    tests = chi_square_tests(episodes)
    ctx.table(
        "success",
        [{"planner": p, **{f"bottle_{b}": r for b, r in rates[p].items()}} for p in rates],
        f"success rate per planner and bottle over {runs} SIMULATED runs (figure 2.10, 2.11)",
    )
    if tests:
        ctx.table(
            "chi_square",
            [
                {"test": k, "chi2": v["chi2"], "dof": v["dof"], "p": v["p"]}
                for k, v in tests.items()
            ],
            "chi-square tests between planners pooled over bottles 1-5 (section 2.4.1)",
        )
    else:  # one planner, or none of bottles 1-5: nothing to compare
        ctx.note(
            "no chi-square test: it compares two planners on bottles 1-5; this run has no pair"
        )
    ctx.table(
        "runs",
        [
            {
                "key": k,
                "bottle": e["bottle"],
                "planner": e["planner"],
                "seed": e["seed"],
                "success": e["success"],
                "actions": " ".join(e["actions"]),
            }
            for k, e in episodes.items()
        ],
        "every SIMULATED run: its actions and outcome (forces per run in units/*.json)",
    )
    ctx.figure("success", success_figure(rates, runs), "success rates (figure 2.10 A/B, 2.11)")
    ctx.figure(
        "forces",
        force_figure(force_traces("2", seed=ctx.seed_for("force-traces"))),
        "glove and robot force traces of one push-twist sentence, by action (figure 2.5)",
    )
    checks = trends(rates)
    for name, held in checks.items():
        verdict = "holds" if held else "does NOT hold"
        ctx.note(f"dissertation trend {name.replace('_', ' ')}: {verdict} here")
    return {
        "headline": headline(rates, tests),
        "runs_per_cell": runs,
        "success": rates,
        "chi2": tests,
        "trends": checks,
        **({"haptic_real": real} if real is not None else {}),
        **({"haptic_simulated": info} if info is not None else {}),
    }
