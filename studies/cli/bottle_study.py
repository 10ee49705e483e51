"""`howwhy bottle study`: every bottle x planner, success rates, chi-square (section 2.4.1)."""

from __future__ import annotations

import sys
from pathlib import Path

from howwhy.inference.planner_names import PLANNERS
from howwhy.sims.bottle.names import ACTIONS, BOTTLES
from howwhy.studies.cli import (
    COUNT,
    UsageError,
    add_run_options,
    integer,
    print_json,
    run_options,
    run_study_command,
)
from howwhy.studies.cli.bottle_arguments import MAX_RUNS, writable_file


def _names(text: str, known, option: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in known]
    if unknown or not names:
        raise UsageError(f"{option}: {', '.join(unknown) or 'empty'} not in {', '.join(known)}")
    return list(dict.fromkeys(names))


def _check_robot_weights(weights: Path) -> None:
    """The robot's planners need a model over the world's 10 actions (not the 13 glove labels
    of a real-data model)."""
    # torch: 1.1 s; `howwhy --help` imports this module
    from howwhy.models.haptic import HapticModel

    try:
        names = HapticModel.load(weights).config.action_names
    except (ValueError, FileNotFoundError) as error:
        raise UsageError(f"--weights: {error}") from None
    if set(names) != set(ACTIONS):
        raise UsageError(
            f"--weights {weights}: the model predicts {', '.join(names) or 'unnamed actions'}, "
            f"not the robot's actions ({', '.join(ACTIONS)})"
        )


def rates_table(
    bottles: list[str], planners: list[str], rates: dict, ranges: dict | None = None
) -> list[str]:
    """The text table of success rates: a planner per row, a column per bottle (10 wide; 17
    with ``ranges``, "mean [min-max]")."""
    width = 17 if ranges else 10
    lines = ["planner   " + "".join(f"{'bottle ' + b:>{width}}" for b in bottles)]
    for planner in planners:
        cells = []
        for b in bottles:
            cell = f"{rates[planner][b]:.2f}"
            if ranges:
                low, high = ranges[planner][b]
                cell += f" [{low:.2f}-{high:.2f}]"
            cells.append(f"{cell:>{width}}")
        lines.append(f"{planner:9s} " + "".join(cells))
    return lines


def configure(parser):
    # the bottle studies' options (numpy, PIL): 0.07 s, for `bottle --help` but not `howwhy --help`
    from howwhy.studies.bottle.options import PREDICTION_LOSSES, RobotOptions

    default = RobotOptions.default_text
    parser.add_argument(
        "--runs",
        type=integer(
            1,
            MAX_RUNS,
            why="runs per bottle and planner, all queued up front; each is a simulated episode "
            "and a unit file",
        ),
        help=f"runs per bottle and planner (1-{MAX_RUNS}; default {default('runs')})",
    )
    parser.add_argument(
        "--bottles",
        help=f"comma-separated bottles {BOTTLES[0]}-{BOTTLES[-1]} (default {default('bottles')})",
    )
    parser.add_argument(
        "--planners",
        help=f"comma-separated planners ({', '.join(PLANNERS)}; default {default('planners')})",
    )
    parser.add_argument(
        "--weights",
        type=Path,
        metavar="PATH",
        help="haptic model weights (default: the `bottle train` cache; trained there if absent)",
    )
    parser.add_argument(
        "--epochs",
        type=COUNT,
        help="most epochs of each simulated-data training if the haptic model must be trained "
        f"(at least 1; default {default('epochs')}, early stopping on held-out loss)",
    )
    parser.add_argument(
        "--train",
        action="store_true",
        help="train the haptic models in the run folder (--training-seeds of them, and the "
        "--prediction-loss ablation) even when a trained model exists",
    )
    parser.add_argument(
        "--training-seeds",
        type=integer(1, 20, why="each is a haptic training (about a minute) and a full matrix"),
        metavar="K",
        help=f"haptic trainings when the study trains (1-20, default {default('training_seeds')}"
        "): each runs every "
        "bottle x planner; rates are the mean with the range over them",
    )
    parser.add_argument(
        "--prediction-loss",
        choices=PREDICTION_LOSSES,
        help="L_prediction of eq. 2.3 for the trained models (both: human + robot path; "
        f"human: human path only; default {default('prediction_loss')}); a training study "
        "also runs the other as ablation",
    )
    parser.add_argument(
        "--max-actions",
        type=COUNT,
        metavar="N",
        help=f"action limit per run (at least 1; default {default('max_actions')})",
    )
    parser.add_argument("--json", action="store_true", help="print success rates and chi2 as JSON")
    # --out is the run folder: every run (actions, forces, outcome) lands in its units/
    add_run_options(parser)


def run(args) -> int:
    """The registered study "bottle-robot" with the options given (the rest are
    ``RobotOptions``' defaults at the run's scale)."""
    # the robot study and the registry: 0.1-0.2 s; `howwhy --help` imports this module
    from howwhy.studies.bottle import haptic_training
    from howwhy.studies.bottle.options import RobotOptions
    from howwhy.studies.bottle.robot import install_trained_model
    from howwhy.studies.run.registry import all_studies

    study_options = {"real_haptic": False}  # the command skips the real-data evaluation
    if args.bottles is not None:
        study_options["bottles"] = _names(args.bottles, BOTTLES, "--bottles")
    if args.planners is not None:
        study_options["planners"] = _names(args.planners, PLANNERS, "--planners")
    for key in ("runs", "epochs", "max_actions", "training_seeds", "prediction_loss"):
        if getattr(args, key) is not None:
            study_options[key] = getattr(args, key)
    weights = args.weights or haptic_training.default_haptic_weights()
    if args.weights and not weights.exists():
        raise UsageError(f"--weights {weights}: no such file")
    needs_haptic = bool(set(study_options.get("planners", RobotOptions.planners)) - {"symbolic"})
    train_into = None
    if args.train and args.weights:
        raise UsageError("--train trains the haptic models: it cannot be combined with --weights")
    # --train: the study trains its models in the run folder and leaves the cache alone
    if needs_haptic and not args.train and weights.exists():
        _check_robot_weights(weights)
        study_options["weights"] = str(weights.resolve())
    elif needs_haptic and not args.train:
        train_into = weights
        writable_file(weights, "the haptic model cache")  # before the study trains it
    options = run_options(args, study_options=study_options, prefix="bottle-robot-")
    # the run's options: a resumed run's are its config.json's, not only those given now
    resolved = RobotOptions.from_options(options.scale, options.study_options)
    if train_into is not None:
        print(
            f"training the haptic model ({resolved.epochs} epochs) into {weights}", file=sys.stderr
        )
    study = all_studies()["bottle-robot"]
    results = run_study_command(options, [study], quiet=args.quiet, progress=args.progress)
    results = results[study.name]
    if train_into is not None:
        try:
            install_trained_model(Path(options.out) / study.name, train_into)
        except OSError as error:
            raise UsageError(f"--weights {train_into}: cannot write ({error.strerror})") from None
    runs = results["runs_per_cell"]
    rates, tests = results["success"], results["chi2"]
    payload = {
        "data": "simulated",
        "runs": runs,
        "training_seeds": results["training_seeds"],
        "success": rates,
        "success_range": results["success_range"],
        "chi2": tests,
        "chi2_by_training_seed": results["chi2_by_training_seed"],
        "trends": results["trends"],
        "trends_by_training_seed": results["trends_by_training_seed"],
    }
    if "ablation" in results:
        payload["ablation"] = results["ablation"]
    if args.json:
        print_json(payload, indent=2)
        return 0
    seeds = results["training_seeds"]
    print(
        f"SIMULATED success rates over {runs} runs x {seeds} training seed(s)"
        + (" (mean [min-max over training seeds])" if seeds > 1 else "")
        + ":"
    )
    bottles, planners = resolved.bottles, resolved.planners
    for line in rates_table(
        bottles, planners, rates, results["success_range"] if seeds > 1 else None
    ):
        print(line)
    for name, test in tests.items():
        line = f"{name}: chi2({test['dof']}) = {test['chi2']:.3f}, p = {test['p']:.4g}"
        if seeds > 1:
            line += "; per training seed " + ", ".join(
                f"{by_seed[name]['chi2']:.3f} (p = {by_seed[name]['p']:.3g})"
                for by_seed in results["chi2_by_training_seed"]
            )
        print(line)
    if "ablation" in results:
        ablation = results["ablation"]
        print(
            f"ablation: haptic models trained with --prediction-loss {ablation['prediction_loss']}:"
        )
        shown = [p for p in planners if p in ablation["success"]]
        for line in rates_table(
            bottles, shown, ablation["success"], ablation["range"] if seeds > 1 else None
        ):
            print(line)
    for name, held in results["trends"].items():
        verdict = "not measured" if held is None else "holds" if held else "does NOT hold"
        holding = sum(bool(checks[name]) for checks in results["trends_by_training_seed"])
        print(f"trend {name.replace('_', ' ')}: {verdict} (holds on {holding} of {seeds} seeds)")
    return 0
