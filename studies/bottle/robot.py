"""Chapter 2's robot study (section 2.4.1, figures 2.10-2.11): every bottle x planner.

Every bottle x planner (symbolic, haptic, GEP) is run ``runs`` times in the pybullet world
(``episodes``); success = the cap is off. Success rates, chi-square tests between planners and
the figures follow. The haptic model the planners use is trained here on SIMULATED
demonstrations, and once more on the real OpenBottle data for its held-out scores
(``haptic_training``), unless the study is given trained ``weights``.

All robot results are from the simulator: they are labelled simulated in every file.

The simulated-data haptic model is trained ``training_seeds`` times (3 at paper scale, 1 at
quick; seed streams ("sim-haptic", k), the same as `howwhy bottle train --seed S` for k = 0),
each with early stopping on a held-out split of whole demonstrations; replicate k runs every
bottle x planner ``runs`` times with its own model and run seeds, and success rates are
reported as the mean over replicates with their range. The model of the other reading of
L_prediction (``prediction_loss`` "both" vs "human", eq. 2.3) is trained on the same data and
seeds and runs the haptic and GEP planners again (the ablation; ``ablation`` False skips it).
Trained models travel to the episode units by value (base64 text of
``HapticModel.to_bytes``), so units need no shared disk.

Options: :class:`RobotOptions` (from `howwhy bottle study`; its defaults under `howwhy
reproduce`).
"""

from __future__ import annotations

import base64
import functools
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from howwhy.inference.planner_names import PLANNERS
from howwhy.sims.bottle import demonstrations as demo
from howwhy.sims.bottle.names import (
    BOTTLES,
    CHI_SQUARE_BOTTLES,
    DEMONSTRATION_BOTTLES,
    GENERALISATION_BOTTLES,
    MODIFIED_CAP_BOTTLES,
)
from howwhy.sims.bottle.world import BottleWorld
from howwhy.studies.bottle.episodes import load_planner, run_episode
from howwhy.studies.bottle.haptic_training import (
    PAPER_EPOCHS,
    QUICK_EPOCHS,
    one_thread,
    training_unit,
)
from howwhy.studies.bottle.options import MAX_ACTIONS, PREDICTION_LOSSES, RobotOptions
from howwhy.studies.run import atomic
from howwhy.studies.run.registry import study
from howwhy.studies.run.report import verdict
from howwhy.studies.run.seeds import derive_rng, derive_seed

TRAINED_MODEL_FILE = "haptic_simulated.pt"  # the main model of training seed 0, in the study folder


def install_trained_model(folder: Path, target: Path) -> None:
    """Copy the model a run trained (``TRAINED_MODEL_FILE`` in its study ``folder``) to
    ``target`` atomically: how `howwhy bottle study` fills the haptic model cache."""
    trained = (Path(folder) / TRAINED_MODEL_FILE).read_bytes()
    atomic.write_atomically(Path(target), lambda tmp: tmp.write_bytes(trained))


def encode_weights(model) -> str:
    """A trained haptic model as text that travels by value in a unit's arguments."""
    return base64.b64encode(model.to_bytes()).decode("ascii")


def weights_text(path) -> str:
    """The text of :func:`encode_weights` for a weights file saved by ``HapticModel.save``."""
    return base64.b64encode(Path(path).read_bytes()).decode("ascii")


@functools.cache
def _cached_planner(name: str, weights: str):
    """``episodes.load_planner`` with the haptic model in ``weights`` (base64 text, "" for
    none), built once per process and model."""
    if not weights:
        return load_planner(name)
    # torch: 1.2 s; only units of the haptic and GEP planners need it
    from howwhy.models.haptic import HapticModel

    one_thread()
    return load_planner(
        name, HapticModel.from_bytes(base64.b64decode(weights), "episode unit weights")
    )


def episode_unit(bottle: str, planner: str, seed: int, weights: str, max_actions: int) -> dict:
    """One episode as an executor unit (module level, JSON-able result); ``weights`` is the
    haptic model as text (:func:`encode_weights`), passed by value."""
    return run_episode(bottle, _cached_planner(planner, weights), seed, max_actions)


def run_matrix(
    bottles: Sequence[str],
    planners: Sequence[str],
    runs: int,
    seed: int,
    weights: str,
    run_units: Callable,
    max_actions: int = MAX_ACTIONS,
    replicate: int = 0,
    tag: str = "",
) -> dict[str, dict]:
    """Every bottle x planner x run through ``run_units(fn, {key: args})`` (ctx.units or a
    local stand-in); run r on bottle b has the seed of stream ("bottle", b, r) of ``seed``
    (("bottle", b, r, "replicate", k) for replicate k > 0), the same for every planner.
    ``weights`` is the haptic model as text (:func:`encode_weights`; "" for symbolic only);
    ``tag`` names a variant in the unit keys (for example "-human")."""
    arguments = {}
    suffix = f"{tag}_t{replicate}" if replicate or tag else ""
    for bottle in bottles:
        for r in range(runs):
            names = ("bottle", bottle, r) + (("replicate", replicate) if replicate else ())
            run_seed = derive_seed(seed, *names)
            for planner in planners:
                arguments[f"b{bottle}_{planner}{suffix}_r{r:02d}"] = (
                    bottle,
                    planner,
                    run_seed,
                    weights if planner != "symbolic" else "",
                    max_actions,
                )
    return run_units(episode_unit, arguments)


def rate_ranges(per_replicate: list[dict[str, dict[str, float]]]) -> dict[str, dict[str, list]]:
    """{planner: {bottle: [min, max]}} of the success rate over the replicates."""
    ranges: dict[str, dict[str, list]] = {}
    for rates in per_replicate:
        for planner, by_bottle in rates.items():
            for bottle, rate in by_bottle.items():
                low, high = ranges.setdefault(planner, {}).get(bottle, [rate, rate])
                ranges[planner][bottle] = [min(low, rate), max(high, rate)]
    return ranges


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
    # scipy.stats: 0.6 s; each worker spawned for episode_unit imports this module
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
    import matplotlib.pyplot as plt  # 0.25 s; workers import this module (see chi_square_tests)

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
    import matplotlib.pyplot as plt  # 0.25 s (see success_figure)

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


# each trend of `trends` as the claim the report shows, and the planners it compares on a
# bottle with a test of two proportions (None: a criterion over several bottles)
TREND_CLAIMS = {
    "gep_best_on_every_bottle": ("GEP best on every bottle", None),
    "symbolic_ahead_of_haptic_on_bottle_1": (
        "symbolic ahead of haptic on bottle 1 (p < .05)",
        ("symbolic", "haptic", "1"),
    ),
    "haptic_ahead_of_symbolic_on_bottle_3": (
        "haptic ahead of symbolic on bottle 3 (p < .05)",
        ("haptic", "symbolic", "3"),
    ),
    "unseen_symbolic_holds_haptic_drops": (
        "unseen bottles 4-5: symbolic holds, haptic drops (against bottles 1-2)",
        None,
    ),
}


def _counts(episodes: dict[str, dict], planner: str, bottle: str) -> tuple[int, int]:
    """(successes, runs) of one planner on one bottle."""
    runs = [
        e["success"] for e in episodes.values() if (e["planner"], e["bottle"]) == (planner, bottle)
    ]
    return int(sum(runs)), len(runs)


def trend_findings(episodes: dict[str, dict], rates, by_seed: list[dict]) -> list[dict]:
    """The trends as findings for `StudyContext.finding`: each with its verdict
    (`report.verdict`), the success rates and counts it rests on, and its test: Fisher's exact
    test (two-sided) on the pooled runs where a trend compares two planners on one bottle, else
    the criterion of `trends` on the pooled rates; with how many training seeds show it."""
    from scipy.stats import fisher_exact  # 0.6 s (see chi_square_tests)

    pooled = trends(rates)
    found = []
    for name, (claim, pair) in TREND_CLAIMS.items():
        seeds = f"; shown on {sum(bool(c[name]) for c in by_seed)} of {len(by_seed)} training seeds"
        if pair is None:
            measured = "; ".join(
                f"bottle {b}: "
                + ", ".join(f"{p} {rates[p][b]:.2f}" for p in rates if b in rates[p])
                for b in sorted({b for by in rates.values() for b in by}, key=int)
            )
            found.append(
                {
                    "claim": claim,
                    "holds": verdict(passed=pooled[name]),
                    "measured": measured + seeds,
                    "test": f"criterion: {name.replace('_', ' ')}",
                }
            )
            continue
        ahead, behind, bottle = pair
        (s_a, n_a), (s_b, n_b) = _counts(episodes, ahead, bottle), _counts(episodes, behind, bottle)
        if not n_a or not n_b:
            found.append(
                {
                    "claim": claim,
                    "holds": verdict(passed=None),
                    "measured": f"bottle {bottle} not run by both planners",
                    "test": "",
                }
            )
            continue
        _, p = fisher_exact([[s_a, n_a - s_a], [s_b, n_b - s_b]])
        found.append(
            {
                "claim": claim,
                "holds": verdict(p=float(p), level=0.05, direction=s_a / n_a > s_b / n_b),
                "measured": f"bottle {bottle}: {ahead} {s_a}/{n_a} vs {behind} {s_b}/{n_b}" + seeds,
                "test": f"Fisher's exact test, p = {p:.3g}",
            }
        )
    return found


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


def curves_figure(trainings: dict[str, dict]):
    """Training (solid) and validation (dashed) curves per loss term of every simulated-data
    training; the epoch whose weights were kept is marked."""
    import matplotlib.pyplot as plt  # 0.25 s (see success_figure)

    terms = ("reconstruct", "mapping", "prediction_human", "prediction_robot")
    fig, axes = plt.subplots(1, len(terms), figsize=(3.1 * len(terms), 3.0))
    palette = plt.get_cmap("tab10")
    for i, (name, info) in enumerate(sorted(trainings.items())):
        history = info["history"]
        epochs = [row["epoch"] for row in history]
        kept = info["kept_epoch"]
        for ax, term in zip(axes, terms, strict=True):
            ax.plot(epochs, [row[term] for row in history], color=palette(i % 10), lw=0.8)
            if f"validation_{term}" in history[0]:
                ax.plot(
                    epochs,
                    [row[f"validation_{term}"] for row in history],
                    color=palette(i % 10),
                    lw=0.8,
                    ls="--",
                    label=name,
                )
                ax.axvline(kept, color=palette(i % 10), lw=0.5, alpha=0.5)
    for ax, term in zip(axes, terms, strict=True):
        ax.set_title(term.replace("_", " "), fontsize=8)
        ax.set_xlabel("epoch", fontsize=8)
    axes[0].set_ylabel("loss (solid: training, dashed: held out)", fontsize=7)
    axes[-1].legend(fontsize=6)
    fig.suptitle(
        "haptic model on SIMULATED demonstrations: loss per term (eq. 2.2, 2.3)", fontsize=9
    )
    fig.tight_layout()
    return fig


def _training_tables(ctx, trainings: dict[str, dict]) -> None:
    """Curves, held-out losses, held-out accuracy per (bottle, current action) cell and the
    grasp -> pinch / push rows of every simulated-data training."""
    curves, held, cells, grasp = [], [], [], []
    for name, info in sorted(trainings.items()):
        label = {"training": name, "prediction_loss": info["prediction_loss"]}
        curves += [{**label, **row, "kept": bool(row.get("kept"))} for row in info["history"]]
        held.append(
            {
                **label,
                "seed": info["seed"],
                "kept_epoch": info["kept_epoch"],
                "epochs_run": info["epochs_run"],
                **{f"held_out_{k}": v for k, v in info.get("held_out", {}).items()},
                "held_out_accuracy_robot": info["held_out_accuracy"]["overall"]["robot"],
                "held_out_accuracy_human": info["held_out_accuracy"]["overall"]["human"],
            }
        )
        cells += [{**label, **cell} for cell in info["held_out_accuracy"]["cells"]]
        for bottle, row in info["held_out_accuracy"]["grasp_rows"].items():
            grasp.append(
                {**label, "bottle": bottle, **row, "true_next": " ".join(row["true_next"])}
            )
    ctx.table(
        "haptic_training",
        curves,
        "per-epoch training and held-out (validation_*) losses per term (eq. 2.2, 2.3) of each "
        "haptic model on SIMULATED demonstrations; kept = the epoch whose weights are used",
    )
    ctx.table(
        "haptic_held_out",
        held,
        "held-out losses of each SIMULATED-data haptic model at its kept epoch: mapping error "
        "1/2 (z_r - z_h)^2 and next-action accuracy on held-out demonstrations",
    )
    ctx.table(
        "haptic_cells",
        cells,
        "held-out next-action accuracy per (bottle, current action) cell, robot path (mapping + "
        "predictor, what the planners use) and human path, SIMULATED demonstrations",
    )
    ctx.table(
        "haptic_grasp_rows",
        grasp,
        "after a grasp (held out, robot path): mean p(pinch), p(push), p(twist) per bottle: the "
        "decision the pinch bottle turns on",
    )
    ctx.figure("haptic_curves", curves_figure(trainings), "haptic training and held-out curves")


def _success_rows(rates, ranges) -> list[dict]:
    rows = []
    for planner in rates:
        row = {"planner": planner}
        for bottle, rate in rates[planner].items():
            low, high = ranges[planner][bottle]
            row.update({f"bottle_{bottle}": rate, f"min_{bottle}": low, f"max_{bottle}": high})
        rows.append(row)
    return rows


# ----- the registered study ----------------------------------------------------------------
@study(
    "bottle-robot",
    "Robot opens medicine bottles: symbolic vs haptic vs GEP",
    "chapter 2",
    synthetic=True,
    options=RobotOptions,
)
def bottle_robot(ctx) -> dict[str, Any]:
    """Section 2.4.1 in the simulator; quick scale: 4 runs per cell, one training seed and at
    most 150 training epochs; paper: 31 runs, three training seeds, at most 300 epochs."""
    options = ctx.options
    bottles, planners = list(options.bottles), list(options.planners)
    runs, epochs, replicates = options.runs, options.epochs, options.training_seeds
    real_epochs = QUICK_EPOCHS if ctx.quick else PAPER_EPOCHS
    max_actions, weights, main_loss = options.max_actions, options.weights, options.prediction_loss
    needs_haptic = bool(set(planners) - {"symbolic"})
    if weights is not None:
        replicates = 1
    losses = [main_loss]
    if weights is None and needs_haptic and options.ablation:
        losses.append(next(loss for loss in PREDICTION_LOSSES if loss != main_loss))
    # The trainings are independent units: they run side by side on the executor.
    trainings = {}
    if options.real_haptic:
        trainings["haptic_real"] = ("real", ctx.seed_for("real-haptic"), real_epochs)
    if weights is None and needs_haptic:
        for loss in losses:
            for k in range(replicates):
                seed = ctx.seed_for("sim-haptic", k)
                trainings[f"haptic_{loss}_t{k}"] = ("simulated", seed, epochs, loss)
    trained = ctx.units(training_unit, trainings, "haptic training") if trainings else {}
    real = trained.pop("haptic_real", None)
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
    models: dict[tuple[str, int], str] = {}
    if trained:
        for name, info in trained.items():
            _, loss, k = name.split("_")
            models[(loss, int(k[1:]))] = info.pop("weights")
            filename = TRAINED_MODEL_FILE if name == f"haptic_{main_loss}_t0" else f"{name}.pt"
            data = base64.b64decode(models[(loss, int(k[1:]))])
            atomic.write_atomically(ctx.folder / filename, lambda tmp, d=data: tmp.write_bytes(d))
            ctx.attach(
                "weights", filename, f"haptic model {name} trained on SIMULATED demonstrations"
            )
        _training_tables(ctx, trained)
    elif weights:
        models[(main_loss, 0)] = weights_text(weights)
        ctx.note(f"haptic model: the trained weights {weights}")
    per_replicate, per_replicate_ablation, episodes, ablation_episodes = [], [], {}, {}
    tests_by_replicate = []
    run_units = lambda fn, args: ctx.units(fn, args, "robot episodes")  # noqa: E731
    for k in range(replicates):
        found = run_matrix(
            bottles,
            planners,
            runs,
            ctx.seed_for("episodes"),
            models.get((main_loss, k), ""),
            run_units,
            max_actions,
            replicate=k,
        )
        episodes.update(found)
        per_replicate.append(success_rates(found))
        tests_by_replicate.append(chi_square_tests(found))
        if len(losses) > 1:
            found = run_matrix(
                bottles,
                [p for p in planners if p != "symbolic"],
                runs,
                ctx.seed_for("episodes"),
                models[(losses[1], k)],
                run_units,
                max_actions,
                replicate=k,
                tag=f"-{losses[1]}",
            )
            ablation_episodes.update(found)
            per_replicate_ablation.append(success_rates(found))
    rates = success_rates(episodes)
    ranges = rate_ranges(per_replicate)
    tests = chi_square_tests(episodes)
    ctx.table(
        "success",
        _success_rows(rates, ranges),
        f"success rate per planner and bottle over {runs} SIMULATED runs x {replicates} "
        f"training seeds (mean; min / max over the training seeds) (figure 2.10, 2.11)",
        key=True,
    )
    ablation = None
    if ablation_episodes:
        ablation = {
            "prediction_loss": losses[1],
            "success": success_rates(ablation_episodes),
            "range": rate_ranges(per_replicate_ablation),
        }
        ctx.table(
            "success_ablation",
            _success_rows(ablation["success"], ablation["range"]),
            f"the same with the haptic model trained on prediction loss {losses[1]!r} (the "
            f"other reading of eq. 2.3): SIMULATED runs",
        )
    if tests:
        ctx.table(
            "chi_square",
            [
                {"test": k, "chi2": v["chi2"], "dof": v["dof"], "p": v["p"]}
                for k, v in tests.items()
            ],
            "chi-square tests between planners pooled over bottles 1-5 and training seeds "
            "(section 2.4.1)",
        )
        if replicates > 1:
            ctx.table(
                "chi_square_by_training_seed",
                [
                    {"training_seed": k, "test": name, "chi2": v["chi2"], "p": v["p"]}
                    for k, by_test in enumerate(tests_by_replicate)
                    for name, v in by_test.items()
                ],
                "the same tests on each training seed's runs alone (bottles 1-5)",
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
                "notes": "; ".join(e.get("planner_notes", [])),
            }
            for k, e in {**episodes, **ablation_episodes}.items()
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
    checks_by_replicate = [trends(r) for r in per_replicate]
    for finding in trend_findings(episodes, rates, checks_by_replicate):
        ctx.finding(finding["claim"], finding["holds"], finding["measured"], test=finding["test"])
    simulated = {
        name: {k: v for k, v in info.items() if k != "history"} for name, info in trained.items()
    }
    return {
        "headline": headline(rates, tests),
        "runs_per_cell": runs,
        "training_seeds": replicates,
        "prediction_loss": main_loss,
        "success": rates,
        "success_range": ranges,
        "success_by_training_seed": per_replicate,
        "chi2": tests,
        "chi2_by_training_seed": tests_by_replicate,
        "trends": checks,
        "trends_by_training_seed": checks_by_replicate,
        **({"ablation": ablation} if ablation is not None else {}),
        **({"haptic_real": real} if real is not None else {}),
        **({"haptic_simulated": simulated} if simulated else {}),
    }
