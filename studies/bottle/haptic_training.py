"""The embodied haptic model's data and training (section 2.2.1, tables 2.1-2.4).

Two trainings: on the REAL OpenBottle glove windows and Baxter runs (held-out next-action
accuracy and reconstruction error against baselines), and on SIMULATED demonstrations (the model
the robot's planners use, since the real glove's 159-d vectors and Baxter's forces are not what
the simulated robot feels). `howwhy bottle train` keeps the simulated-data model at
``default_haptic_weights``; studies load it with ``load_haptic_model`` and pass it on.
"""

from __future__ import annotations

import base64
import os
from pathlib import Path

import numpy as np

from howwhy.sims.bottle import openbottle as ob
from howwhy.sims.bottle.names import ACTIONS
from howwhy.studies.run.seeds import derive_rng, derive_seed

PAPER_EPOCHS, QUICK_EPOCHS = 150, 100  # table 2.4 (the real-data evaluation keeps them)
HOLD_OUT = 0.2
# The simulated-data model's schedule, chosen on held-out loss (README, "haptic schedule"):
# early stopping on a validation split of whole demonstrations, at most SIM_PAPER_EPOCHS.
VALIDATION_SHARE = 0.2
LEARNING_RATE = 1e-3
PATIENCE = 30
SIM_PAPER_EPOCHS, SIM_QUICK_EPOCHS = 300, 150
# Where `howwhy bottle train` keeps the haptic model trained on the simulated demonstrations.
HAPTIC_WEIGHTS_ENV = "HOWWHY_HAPTIC_WEIGHTS"


def default_haptic_weights() -> Path:
    """Where `howwhy bottle train` writes the simulated-demonstration haptic model."""
    if os.environ.get(HAPTIC_WEIGHTS_ENV):
        return Path(os.environ[HAPTIC_WEIGHTS_ENV])
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return cache / "howwhy" / "haptic-sim.pt"


def load_haptic_model(path: Path | None = None):
    """The trained haptic model at ``path`` (default ``default_haptic_weights``).

    FileNotFoundError names the path and how to make it; ValueError: not a weights file.
    """
    # torch: 1.2 s; `howwhy bottle --help` imports this module (through bottle.options)
    from howwhy.models.haptic import HapticModel

    path = Path(path) if path is not None else default_haptic_weights()
    if not path.exists():
        raise FileNotFoundError(
            f"no trained haptic model at {path}: run `howwhy bottle train` first "
            f"(or set {HAPTIC_WEIGHTS_ENV})"
        )
    return HapticModel.load(path)


def one_thread() -> None:
    """Studies run torch on one thread (DESIGN: units share the machine's cores)."""
    # torch: 1.2 s (see load_haptic_model)
    import torch

    torch.set_num_threads(1)


def training_seed(seed: int, kind: str = "simulated", replicate: int = 0) -> int:
    """The seed of a haptic training in a run seeded ``seed``: the ``bottle-robot`` study's
    streams ("sim-haptic", replicate) and "real-haptic", so that `howwhy bottle train --seed S`
    trains exactly the model (and prints exactly the figures) of `bottle study --seed S`."""
    if kind == "real":
        return derive_seed(seed, "bottle-robot", "real-haptic")
    return derive_seed(seed, "bottle-robot", "sim-haptic", replicate)


def _split_demonstrations(demos, share: float, seed: int):
    """(training, validation) demonstrations: ``share`` of each bottle's demonstrations
    (at least one when there are two or more) held out, drawn with ``seed``."""
    rng = derive_rng(seed, "validation-split")
    held = set()
    for bottle in sorted({d.bottle for d in demos}):
        indices = [i for i, d in enumerate(demos) if d.bottle == bottle]
        count = min(len(indices) - 1, max(1, int(round(share * len(indices)))))
        if share > 0 and count > 0:
            held.update(rng.choice(indices, size=count, replace=False).tolist())
    return [d for i, d in enumerate(demos) if i not in held], [
        d for i, d in enumerate(demos) if i in held
    ]


def simulated_haptic_data(
    seed: int = 0, glove_size: int = 80, counts=None, validation_share: float = VALIDATION_SHARE
):
    """SIMULATED demonstrations (29 / 23 / 12) and paired robot replays as training and
    held-out HapticData: whole demonstrations (and their replays) are held out, ``share`` per
    bottle. Returns ``(train, validation or None, split)`` where ``split`` holds the
    demonstrations, executions and per-row bottles of each part."""
    # torch 1.2 s (see load_haptic_model); the simulated demonstrations (with the bottle world's
    # modules) 10-18 ms of `howwhy bottle --help`'s 130
    from howwhy.models.haptic import HapticData
    from howwhy.sims.bottle import demonstrations as demo

    demos = demo.simulate_demonstrations(
        counts, glove_size=glove_size, seed=derive_seed(seed, "demonstrations")
    )
    train, held = _split_demonstrations(demos, validation_share, seed)
    parts = {"train": train, "validation": held}
    arrays, split = {}, {}
    for name, part in parts.items():
        if not part:
            continue
        executions = demo.robot_executions(part, seed=derive_seed(seed, "robot-executions", name))
        arrays[name] = HapticData(**demo.training_arrays(part, executions))
        split[name] = {
            "demonstrations": part,
            "executions": executions,
            "bottles": demo.row_bottles(part, executions),
        }
    return arrays["train"], arrays.get("validation"), split


def held_out_accuracy(model, data, bottles) -> dict:
    """Held-out next-action accuracy per (bottle, current action) cell, on the robot's path
    (mapping + predictor, what the planners use) and on the human path, with the mean
    probability of each true next action; ``grasp_rows`` calls out the grasp -> pinch / push
    decision per bottle (mean p(pinch), p(push) after a grasp)."""
    human_bottle, robot_bottle = bottles
    names = ("start", *ACTIONS)
    cells = []
    grasp = ACTIONS.index("grasp")
    grasp_rows = {}
    for path, post, current, following, where in (
        ("robot", data.robot_post, data.robot_action, data.robot_next, robot_bottle),
        ("human", data.human_post, data.human_action, data.human_next, human_bottle),
    ):
        keep = following >= 0
        if path == "robot":
            probs = model.next_action_probabilities(post[keep], current[keep])
        else:
            probs = model.human_next_action_probabilities(post[keep], current[keep])
        current, following, where = current[keep], following[keep], where[keep]
        for bottle in sorted(set(where.tolist()), key=int):
            for action in sorted(set(current[where == bottle].tolist())):
                rows = (where == bottle) & (current == action)
                cells.append(
                    {
                        "path": path,
                        "bottle": bottle,
                        "current": names[action + 1],
                        "rows": int(rows.sum()),
                        "accuracy": float((probs[rows].argmax(1) == following[rows]).mean()),
                        "p_true_next": float(probs[rows, following[rows]].mean()),
                    }
                )
            rows = (where == bottle) & (current == grasp)
            if path == "robot" and rows.any():
                grasp_rows[bottle] = {
                    "rows": int(rows.sum()),
                    "true_next": sorted({ACTIONS[k] for k in following[rows]}),
                    "p_pinch": float(probs[rows, ACTIONS.index("pinch")].mean()),
                    "p_push": float(probs[rows, ACTIONS.index("push")].mean()),
                    "p_twist": float(probs[rows, ACTIONS.index("twist")].mean()),
                    "accuracy": float((probs[rows].argmax(1) == following[rows]).mean()),
                }
    overall = {}
    for path in ("robot", "human"):
        mine = [c for c in cells if c["path"] == path]
        total = sum(c["rows"] for c in mine)
        overall[path] = sum(c["accuracy"] * c["rows"] for c in mine) / total if total else None
    return {"cells": cells, "grasp_rows": grasp_rows, "overall": overall}


def train_simulated_haptic(
    seed: int = 0,
    epochs: int = PAPER_EPOCHS,
    glove_size: int = 80,
    counts=None,
    on_epoch=None,
    learning_rate: float = LEARNING_RATE,
    patience: int = PATIENCE,
    prediction_loss: str = "both",
    validation_share: float = VALIDATION_SHARE,
):
    """The robot's haptic model: trained (eq. 2.2-2.3) on the SIMULATED demonstrations
    (``counts`` per bottle, 29 / 23 / 12 by default), ``validation_share`` of them held out
    for early stopping (``patience`` epochs, at most ``epochs``) and the held-out figures;
    ``on_epoch`` as in train_haptic_model. Returns ``(model, history, info)``."""
    # torch: 1.2 s (see load_haptic_model)
    from howwhy.models.haptic import HapticConfig, held_out_losses, train_haptic_model

    one_thread()
    data, validation, split = simulated_haptic_data(seed, glove_size, counts, validation_share)
    config = HapticConfig(
        input_size=glove_size,
        epochs=epochs,
        learning_rate=learning_rate,
        patience=patience if validation is not None else 0,
        prediction_loss=prediction_loss,
        action_names=ACTIONS,
    )
    model, history = train_haptic_model(
        data, config, seed=derive_seed(seed, "training"), on_epoch=on_epoch, validation=validation
    )
    keep = data.human_next >= 0
    probs = model.human_next_action_probabilities(data.human_post[keep], data.human_action[keep])
    kept = next(row for row in history if row.get("kept"))
    info = {
        "data": "simulated",
        "seed": seed,
        "learning_rate": learning_rate,
        "max_epochs": epochs,
        "patience": config.patience,
        "prediction_loss": prediction_loss,
        "kept_epoch": kept["epoch"],
        "epochs_run": len(history),
        "demonstrations": sum(len(p["demonstrations"]) for p in split.values()),
        "validation_demonstrations": len(split.get("validation", {}).get("demonstrations", [])),
        "successful_demonstrations": sum(
            d.success for p in split.values() for d in p["demonstrations"]
        ),
        "robot_executions": sum(len(p["executions"]) for p in split.values()),
        "human_samples": len(data.human_post),
        "robot_samples": len(data.robot_post),
        "train_next_action_accuracy": float((probs.argmax(1) == data.human_next[keep]).mean()),
        "final_losses": {k: v for k, v in kept.items() if k not in ("epoch", "kept")},
    }
    if validation is not None:
        info["held_out"] = held_out_losses(model, validation, config)
        info["held_out_accuracy"] = held_out_accuracy(
            model, validation, split["validation"]["bottles"]
        )
    return model, history, info


def real_haptic_data(data_dir: Path | None = None):
    """The real OpenBottle data as (human arrays, robot arrays per run).

    Human: every glove window's post-condition (159-d), its action and the next action, as
    indices into GLOVE_LABELS (13 classes, 0 = the demonstration ended). Robot: each Baxter
    segment's 4-d post-condition (gripper, force x, y, z; mean of the last 10 frames), its
    label and the next segment's label (0 after the last).
    """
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
    on_epoch=None,
):
    """Train on the real OpenBottle data and score held-out windows and a held-out robot run.

    A random ``hold_out`` share of the glove windows is held out (seeded); of the Baxter runs,
    run 3 of each bottle is held out. Reports next-action accuracy and eq. 2.2 reconstruction
    error against a majority-class and a current-action-only baseline (and, for
    reconstruction, the training mean).
    """
    # torch: 1.2 s (see load_haptic_model)
    import torch

    from howwhy.models.haptic import HapticConfig, HapticData, train_haptic_model

    one_thread()
    (post, action, following), robot = real_haptic_data()
    rng = derive_rng(seed, "hold-out")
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
    model, history = train_haptic_model(
        data, config, seed=derive_seed(seed, "training"), on_epoch=on_epoch
    )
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


def training_unit(kind: str, seed: int, epochs: int, prediction_loss: str = "both") -> dict:
    """One training as an executor unit: "real" returns the evaluation; "simulated" returns
    its summary with the per-epoch losses and the model itself as base64 text under
    ``"weights"`` (by value: a unit may run on a machine that shares no disk with the study)."""
    if kind == "real":
        return evaluate_real_haptic(seed=seed, epochs=epochs)
    model, history, info = train_simulated_haptic(
        seed=seed, epochs=epochs, prediction_loss=prediction_loss
    )
    weights = base64.b64encode(model.to_bytes()).decode("ascii")
    return {**info, "history": history, "weights": weights}
