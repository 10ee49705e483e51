"""The embodied haptic model's data and training (section 2.2.1, tables 2.1-2.4).

Two trainings: on the REAL OpenBottle glove windows and Baxter runs (held-out next-action
accuracy and reconstruction error against baselines), and on SIMULATED demonstrations (the model
the robot's planners use, since the real glove's 159-d vectors and Baxter's forces are not what
the simulated robot feels). `howwhy bottle train` keeps the simulated-data model at
:func:`default_haptic_weights`; studies load it with :func:`load_haptic_model` and pass it on.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from howwhy.studies.run.seeds import derive_rng, derive_seed

PAPER_EPOCHS, QUICK_EPOCHS = 150, 100
HOLD_OUT = 0.2
# Where `howwhy bottle train` keeps the haptic model trained on the simulated demonstrations.
HAPTIC_WEIGHTS_ENV = "HOWWHY_HAPTIC_WEIGHTS"


def default_haptic_weights() -> Path:
    """Where `howwhy bottle train` writes the simulated-demonstration haptic model."""
    if os.environ.get(HAPTIC_WEIGHTS_ENV):
        return Path(os.environ[HAPTIC_WEIGHTS_ENV])
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return cache / "howwhy" / "haptic-sim.pt"


def load_haptic_model(path: Path | None = None):
    """The trained haptic model at ``path`` (default :func:`default_haptic_weights`).

    FileNotFoundError names the path and how to make it; ValueError: not a weights file.
    """
    from howwhy.models.haptic import HapticModel

    path = Path(path) if path is not None else default_haptic_weights()
    if not path.exists():
        raise FileNotFoundError(
            f"no trained haptic model at {path}: run `howwhy bottle train` first "
            f"(or set {HAPTIC_WEIGHTS_ENV})"
        )
    return HapticModel.load(path)


def simulated_haptic_data(seed: int = 0, glove_size: int = 80, counts=None):
    """HapticData from SIMULATED demonstrations (29 / 23 / 12) and paired robot replays."""
    from howwhy.models.haptic import HapticData
    from howwhy.sims.bottle import demonstrations as demo

    demos = demo.simulate_demonstrations(
        counts, glove_size=glove_size, seed=derive_seed(seed, "demonstrations")
    )
    executions = demo.robot_executions(demos, seed=derive_seed(seed, "robot-executions"))
    return HapticData(**demo.training_arrays(demos, executions)), demos, executions


def train_simulated_haptic(
    seed: int = 0, epochs: int = PAPER_EPOCHS, glove_size: int = 80, counts=None, on_epoch=None
):
    """The robot's haptic model: trained (eq. 2.2-2.3) on the SIMULATED demonstrations
    (``counts`` per bottle, 29 / 23 / 12 by default); ``on_epoch`` as in train_haptic_model."""
    from howwhy.models.haptic import HapticConfig, train_haptic_model
    from howwhy.sims.bottle.names import ACTIONS

    data, demos, executions = simulated_haptic_data(seed, glove_size, counts)
    config = HapticConfig(input_size=glove_size, epochs=epochs, action_names=ACTIONS)
    model, history = train_haptic_model(
        data, config, seed=derive_seed(seed, "training"), on_epoch=on_epoch
    )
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
    on_epoch=None,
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


def training_unit(kind: str, seed: int, epochs: int, weights: str) -> dict:
    """One training as an executor unit: "real" returns the evaluation; "simulated" saves the
    model to ``weights`` (atomically) and returns its summary with the per-epoch losses."""
    from howwhy.studies.run import atomic

    if kind == "real":
        return evaluate_real_haptic(seed=seed, epochs=epochs)
    model, history, info = train_simulated_haptic(seed=seed, epochs=epochs)
    atomic.write_atomically(Path(weights), model.save)
    return {**info, "history": history}
