"""Chapter 2's robot study (section 2.4.1, figures 2.10-2.11) and the haptic model's training.

Every bottle x planner (symbolic, haptic, GEP) is run ``runs`` times in the pybullet world;
success = the cap is off. The study also trains the embodied haptic model twice: on the real
OpenBottle glove windows and robot runs (held-out next-action accuracy and reconstruction error
against baselines), and on SIMULATED demonstrations (the model the robot's planners use, since
the real glove's 159-d vectors and Baxter's forces are not what the simulated robot feels).

All robot results are from the simulator: they are labelled simulated in every file.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from howwhy.studies.run.registry import study

PLANNERS = ("symbolic", "haptic", "gep")
STUDY_BOTTLES = ("1", "2", "3", "4", "5", "6", "7")
CHI_SQUARE_BOTTLES = ("1", "2", "3", "4", "5")  # the five bottles of the dissertation's test
MAX_ACTIONS = 20
PAPER_RUNS, QUICK_RUNS = 31, 4
PAPER_EPOCHS, QUICK_EPOCHS = 150, 100
HOLD_OUT = 0.2


# ----- haptic model: data and training ---------------------------------------------------------
def simulated_haptic_data(seed: int = 0, glove_size: int = 80, counts=None):
    """HapticData from SIMULATED demonstrations (29 / 23 / 12) and paired robot replays."""
    from howwhy.models.haptic import HapticData
    from howwhy.sims.bottle import demonstrations as demo

    demos = demo.simulate_demonstrations(counts, glove_size=glove_size, seed=seed)
    executions = demo.robot_executions(demos, seed=seed + 1)
    return HapticData(**demo.training_arrays(demos, executions)), demos, executions


def train_simulated_haptic(
    seed: int = 0, epochs: int = PAPER_EPOCHS, glove_size: int = 80, counts=None
):
    """The robot's haptic model: trained (eq. 2.2-2.3) on the SIMULATED demonstrations
    (``counts`` per bottle, 29 / 23 / 12 by default)."""
    import torch
    from howwhy.models.haptic import HapticConfig, train_haptic_model
    from howwhy.sims.bottle.world import ACTIONS

    torch.set_num_threads(1)
    data, demos, executions = simulated_haptic_data(seed, glove_size, counts)
    config = HapticConfig(input_size=glove_size, epochs=epochs, action_names=ACTIONS)
    model, history = train_haptic_model(data, config, seed=seed)
    keep = data.human_next >= 0
    probs = model.human_next_action_probabilities(data.human_post[keep], data.human_action[keep])
    info = {
        "data": "simulated",
        "demonstrations": len(demos),
        "successful_demonstrations": sum(d.success for d in demos),
        "robot_executions": len(executions),
        "human_samples": len(data.human_post),
        "robot_samples": len(data.robot_post),
        "train_next_action_accuracy": float((probs.argmax(1) == data.human_next[keep]).mean()),
        "final_losses": history[-1] if history else {},
    }
    return model, history, info


def real_haptic_data(data_dir: Path | None = None):
    """The real OpenBottle data as (human arrays, robot arrays per run).

    Human: every glove window's post-condition (159-d), its action and the next action, as
    indices into GLOVE_LABELS (13 classes, 0 = the demonstration ended). Robot: each Baxter
    segment's 4-d post-condition (gripper, force x, y, z; mean of the last 10 frames), its
    label and the next segment's label (0 after the last).
    """
    from howwhy.sims.bottle import openbottle as ob

    labels = {name: i for i, name in enumerate(ob.GLOVE_LABELS)}
    windows = ob.load_all_glove_windows(data_dir)
    human_post = np.concatenate([w.post for w in windows.values()])
    human_action = np.concatenate([np.full(len(w), labels[w.action]) for w in windows.values()])
    human_next = np.concatenate([w.next_action for w in windows.values()])
    robot = []
    for run in ob.load_robot_runs(data_dir):
        segments = run.segments()
        for i, segment in enumerate(segments):
            if segment.action not in labels:
                raise ob.OpenBottleDataError(
                    f"robot run bottle{run.bottle}_{run.index}: unknown label {segment.action!r}"
                )
            following = labels[segments[i + 1].action] if i + 1 < len(segments) else 0
            robot.append((run.index, segment.post_condition(), labels[segment.action], following))
    return (human_post, human_action, human_next), robot


def _baselines(train_action, train_next, test_action, test_next) -> dict[str, float]:
    majority = np.bincount(train_next).argmax()
    by_action = {
        a: np.bincount(train_next[train_action == a]).argmax() for a in np.unique(train_action)
    }
    guess = np.array([by_action.get(a, majority) for a in test_action])
    return {
        "majority_class": float((test_next == majority).mean()),
        "current_action_only": float((guess == test_next).mean()),
    }


def evaluate_real_haptic(
    seed: int = 0,
    epochs: int = PAPER_EPOCHS,
    hold_out: float = HOLD_OUT,
    learning_rate: float = 5e-5,
):
    """Train on the real OpenBottle data and score held-out windows and a held-out robot run.

    A random ``hold_out`` share of the glove windows is held out (seeded); of the Baxter runs,
    run 3 of each bottle is held out. Reports next-action accuracy and eq. 2.2 reconstruction
    error against a majority-class and a current-action-only baseline (and, for
    reconstruction, the training mean).
    """
    import torch
    from howwhy.models.haptic import HapticConfig, HapticData, train_haptic_model
    from howwhy.sims.bottle import openbottle as ob

    torch.set_num_threads(1)
    (post, action, following), robot = real_haptic_data()
    rng = np.random.default_rng(seed)
    test = np.zeros(len(post), dtype=bool)
    test[rng.permutation(len(post))[: int(round(hold_out * len(post)))]] = True
    robot_test = np.array([r[0] == 3 for r in robot])
    robot_post = np.array([r[1] for r in robot])
    robot_action = np.array([r[2] for r in robot])
    robot_next = np.array([r[3] for r in robot])
    data = HapticData(
        post[~test],
        action[~test],
        following[~test],
        robot_post[~robot_test],
        robot_action[~robot_test],
        robot_next=robot_next[~robot_test],
    )
    config = HapticConfig(
        input_size=post.shape[1],
        actions=len(ob.GLOVE_LABELS),
        epochs=epochs,
        learning_rate=learning_rate,
        action_names=ob.GLOVE_LABELS,
    )
    model, history = train_haptic_model(data, config, seed=seed)
    human_probs = model.human_next_action_probabilities(post[test], action[test])
    robot_probs = model.next_action_probabilities(robot_post[robot_test], robot_action[robot_test])
    train_scale = model.autoencoder.standardise
    with torch.no_grad():
        held = torch.as_tensor(post[test], dtype=torch.float32)
        mean_error = float(0.5 * (train_scale(held) ** 2).sum(dim=1).mean())
    return {
        "data": "real OpenBottle glove windows and Baxter runs",
        "human_train": int((~test).sum()),
        "human_test": int(test.sum()),
        "robot_train_segments": int((~robot_test).sum()),
        "robot_test_segments": int(robot_test.sum()),
        "epochs": epochs,
        "next_action_accuracy": float((human_probs.argmax(1) == following[test]).mean()),
        "baselines": _baselines(action[~test], following[~test], action[test], following[test]),
        "robot_next_action_accuracy": float(
            (robot_probs.argmax(1) == robot_next[robot_test]).mean()
        ),
        "robot_baselines": _baselines(
            action[~test], following[~test], robot_action[robot_test], robot_next[robot_test]
        ),
        "reconstruction_error": model.reconstruction_error(post[test]),
        "reconstruction_error_train_mean": mean_error,
        "final_losses": history[-1] if history else {},
    }


def training_unit(kind: str, seed: int, epochs: int, weights: str) -> dict:
    """One training as an executor unit: "real" returns the evaluation; "simulated" saves the
    model to ``weights`` and returns its summary with the per-epoch losses."""
    if kind == "real":
        return evaluate_real_haptic(seed=seed, epochs=epochs)
    model, history, info = train_simulated_haptic(seed=seed, epochs=epochs)
    model.save(weights)
    return {**info, "history": history}


# ----- episodes ----------------------------------------------------------------------------
def run_episode(
    bottle: str,
    planner,
    seed: int,
    max_actions: int = MAX_ACTIONS,
    variation=None,
    on_frame: Callable | None = None,
) -> dict[str, Any]:
    """One SIMULATED robot run: the planner picks actions until it stops, succeeds or hits
    ``max_actions``. ``on_frame(world, frame, step)`` is called at every physics frame.

    Returns the action sequence, the distribution each action came from, per-action
    post-conditions and peak force magnitude, and the outcome.
    """
    from howwhy.sims.bottle.world import BottleWorld, Variation

    rng = np.random.default_rng(seed)
    planner.reset()
    actions, distributions, posts, peaks = [], [], [], []
    stopped = False
    with BottleWorld(bottle, variation or Variation(), seed=seed) as world:
        condition = world.rest_condition()
        while len(actions) < max_actions and not world.success:
            decision = planner.choose(tuple(actions), condition, rng)
            if decision.action is None:
                stopped = True
                break
            actions.append(decision.action)
            distributions.append({a: round(float(p), 6) for a, p in decision.distribution.items()})
            for frame in world.frames(decision.action):
                if on_frame is not None:
                    on_frame(world, frame, len(actions) - 1)
            record = world.history[-1]
            condition = record.post_condition
            posts.append([round(float(x), 5) for x in condition])
            peaks.append(round(float(np.linalg.norm(record.force, axis=1).max()), 4))
        success = bool(world.success)
    return {
        "bottle": str(bottle),
        "planner": planner.name,
        "seed": int(seed),
        "success": success,
        "actions": actions,
        "distributions": distributions,
        "post_conditions": posts,
        "peak_force": peaks,
        "stopped_by_planner": stopped,
        "data": "simulated",
    }


_PLANNER_CACHE: dict[tuple[str, str], Any] = {}


def _cached_planner(name: str, weights: str):
    key = (name, weights)
    if key not in _PLANNER_CACHE:
        import torch
        from howwhy.inference.planners import make_planner
        from howwhy.models.haptic import HapticModel

        torch.set_num_threads(1)
        haptic = HapticModel.load(weights) if name != "symbolic" else None
        _PLANNER_CACHE[key] = make_planner(name, haptic=haptic)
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
    local stand-in); run r on bottle b uses the same seed for every planner."""
    arguments = {}
    for bottle in bottles:
        for r in range(runs):
            run_seed = int(np.random.SeedSequence([seed, int(bottle), r]).generate_state(1)[0])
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
        ("A: demonstration bottles", ("1", "2", "3")),
        ("B: unseen bottles", ("4", "5")),
        ("Fig. 2.11: modified caps", ("6", "7")),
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
    glove, rng = demo.GloveModel(), np.random.default_rng(seed)
    traces = {}
    for who, gains in (("human", demo.HUMAN_GAINS), ("robot", None)):
        extra = {"gains": gains} if gains else {}
        with BottleWorld(bottle, seed=seed, **extra) as world:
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

    seen = [b for b in STUDY_BOTTLES if get("gep", b) is not None]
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
        "unseen_symbolic_holds_haptic_drops": compare(
            lambda: (
                np.mean([get("symbolic", b) for b in "45"])
                >= np.mean([get("symbolic", b) for b in "12"]) - 0.1
                and np.mean([get("haptic", b) for b in "45"])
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


# ----- the registered study ----------------------------------------------------------------
@study(
    "bottle-robot",
    "Robot opens medicine bottles: symbolic vs haptic vs GEP",
    "chapter 2",
    synthetic=True,
)
def bottle_robot(ctx) -> dict[str, Any]:
    """Section 2.4.1 in the simulator; quick scale: 4 runs per cell and 100 training epochs."""
    runs = QUICK_RUNS if ctx.quick else PAPER_RUNS
    epochs = QUICK_EPOCHS if ctx.quick else PAPER_EPOCHS
    weights = ctx.folder / "haptic_simulated.pt"
    # The two trainings are independent units: they run side by side on the executor.
    trained = ctx.units(
        training_unit,
        {
            "haptic_real": ("real", ctx.seed_for("real-haptic") % 2**31, epochs, ""),
            "haptic_simulated": (
                "simulated",
                ctx.seed_for("sim-haptic") % 2**31,
                epochs,
                str(weights),
            ),
        },
        "haptic training",
    )
    real, info = trained["haptic_real"], trained["haptic_simulated"]
    history = info.pop("history")
    ctx.attach("weights", weights.name, "haptic model trained on SIMULATED demonstrations")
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
        "haptic model on the REAL OpenBottle data vs majority-class and current-action baselines",
    )
    ctx.table(
        "haptic_training",
        [{"epoch": i + 1, **losses} for i, losses in enumerate(history)],
        "per-epoch losses (eq. 2.2, 2.3) of the haptic model on SIMULATED demonstrations",
    )
    episodes = run_matrix(
        STUDY_BOTTLES,
        PLANNERS,
        runs,
        ctx.seed,
        str(weights),
        lambda fn, args: ctx.units(fn, args, "robot episodes"),
    )
    rates = success_rates(episodes)
    tests = chi_square_tests(episodes)
    ctx.table(
        "success",
        [{"planner": p, **{f"bottle_{b}": r for b, r in rates[p].items()}} for p in rates],
        f"success rate per planner and bottle over {runs} SIMULATED runs (figure 2.10, 2.11)",
    )
    ctx.table(
        "chi_square",
        [{"test": k, "chi2": v["chi2"], "dof": v["dof"], "p": v["p"]} for k, v in tests.items()],
        "chi-square tests between planners pooled over bottles 1-5 (section 2.4.1)",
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
        force_figure(force_traces("2", seed=ctx.seed)),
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
        "haptic_real": real,
        "haptic_simulated": info,
    }
