"""`howwhy bottle`: chapter 2's bottle-opening robot, its explanations and the trust study."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
from contextlib import contextmanager, nullcontext
from pathlib import Path

from howwhy.studies.cli import COUNT, SEED, UsageError, integer, print_json

HELP = "chapter 2: the pybullet bottle-opening robot, its explanations, the trust study"
DESCRIPTION = HELP + "\n\nEach subcommand has its own --help."

# Upper bounds of counts that allocate (or queue) their work up front, with the reason.
MAX_SYNTHETIC = 10_000  # each synthetic participant takes ~45 KB and ~1.5 ms (10,000: ~0.5 GB)
MAX_RUNS = 1_000
MAX_DEMONSTRATIONS = 1_000
MAX_GLOVE_SIZE = 1_024


def positive_number(text: str) -> float:
    """An argparse ``type``: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{value} is not a positive number")
    return value


positive_number.__name__ = "positive number"


def demonstration_counts(text: str) -> tuple[int, int, int]:
    """An argparse ``type``: three counts N1,N2,N3, each 1 to MAX_DEMONSTRATIONS."""
    try:
        counts = tuple(int(n) for n in text.split(","))
    except ValueError:
        counts = ()
    if len(counts) != 3 or not all(1 <= n <= MAX_DEMONSTRATIONS for n in counts):
        raise argparse.ArgumentTypeError(
            f"{text!r}: give three positive counts N1,N2,N3, each at most {MAX_DEMONSTRATIONS} "
            "(each demonstration is simulated and kept in memory)"
        )
    return counts


demonstration_counts.__name__ = "counts"


def _writable_file(path: Path, what: str) -> None:
    """UsageError unless ``path`` can be written as a file (checked before any long work)."""
    if path.is_dir():
        raise UsageError(
            f"{what} {path}: a directory; give a file path such as {path / 'haptic.pt'}"
        )
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        handle, probe = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".probe", dir=path.parent)
    except OSError as error:
        raise UsageError(f"{what} {path}: cannot write there ({error.strerror})") from None
    os.close(handle)
    os.unlink(probe)


# --- stimuli: familiarisation videos with each group's panel, prediction clips ----------------


def configure_stimuli(parser):
    from howwhy.inference.planner_names import STIMULUS_PLANNERS
    from howwhy.studies.cli import add_run_options

    # paper scale: the force scale comes from all 64 demonstration replays (quick: 15)
    add_run_options(parser, default_scale="paper")
    parser.add_argument("--bottle", default="2", help="bottle to film (1-7; default 2)")
    parser.add_argument(
        "--planner",
        choices=STIMULUS_PLANNERS,
        default="auto",
        help="planner whose executions are filmed; auto (default): gep when a trained haptic "
        "model exists (`howwhy bottle train`), else symbolic",
    )
    parser.add_argument(
        "--format",
        choices=("gif", "mp4", "frames"),
        default="gif",
        help="animated GIF per video (default), H.264 MP4 (plays in every browser) or a folder "
        "of PNG frames per video",
    )
    parser.add_argument(
        "--look-ahead",
        type=integer(0, 6, why="planning steps drawn below the current action; 0 turns it off"),
        default=2,
        metavar="N",
        help="planning steps the symbolic and GEP panels show beyond the current action, with "
        "their path probabilities (0-6, default 2; 0: none)",
    )
    parser.add_argument(
        "--every",
        type=integer(1, 240, why="the video shows 240/N frames a second: at least 1"),
        default=8,
        metavar="N",
        help="keep one video frame per N physics frames (240 Hz; 1-240, default 8 = 30 fps)",
    )
    parser.add_argument(
        "--max-tries",
        type=integer(3),
        default=40,
        metavar="N",
        help="robot runs to try while looking for a success, a failure and a second success "
        "(at least 3; default 40)",
    )
    parser.add_argument(
        "--max-force",
        type=positive_number,
        metavar="NEWTONS",
        help="force shown pure red on the palm (default: the largest force magnitude while the "
        "robot replays the 64 demonstration sentences in the simulator; 15 at --scale quick)",
    )
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the stimuli a run folder already holds (RUN/explanation-panels/stimuli: "
        "its contents are deleted first); without it such a folder is refused",
    )


def _flagged(error) -> str:
    """A library error that names its parameter (``error.parameter``), as the CLI flag."""
    parameter = getattr(error, "parameter", None)
    return f"--{parameter.replace('_', '-')}: {error}" if parameter else str(error)


def _check_stimuli_folder(folder: Path, out: Path, overwrite: bool) -> None:
    """Refuse stimuli already in ``folder`` unless ``overwrite``; then the study deletes them
    (``stimuli.clear_stimuli``), and files that are not stimuli are refused now, not after
    the robot runs."""
    from howwhy.studies.bottle import stimuli

    if not stimuli.stimuli_entries(folder):
        return
    if not overwrite:
        raise UsageError(
            f"--out {out}: {folder} already holds stimuli: pass --overwrite to replace them "
            "(its contents are deleted first), or choose another --out"
        )
    foreign = stimuli.foreign_entries(folder)
    if foreign:
        raise UsageError(f"--overwrite: {stimuli.foreign_message(folder, foreign)}")


def run_stimuli(args) -> int:
    """The study ``explanation-panels`` with these options; the stimuli land in
    RUN/explanation-panels/stimuli/ (RUN = --out)."""
    from howwhy.studies.bottle import filming
    from howwhy.studies.cli import run_options, run_study_command
    from howwhy.studies.run.registry import all_studies

    study_options = {
        "bottle": args.bottle,
        "planner": args.planner,
        "format": args.format,
        "look_ahead": args.look_ahead,
        "every": args.every,
        "max_tries": args.max_tries,
        "max_force": args.max_force,
    }
    study = all_studies()["explanation-panels"]
    try:
        filming.check_parameters(args.bottle, args.planner)
        options = run_options(args, study_options, prefix="stimuli-")
        folder = options.out / study.name / "stimuli"
        if not options.resume:  # a resumed run redoes an unfinished study from scratch
            _check_stimuli_folder(folder, options.out, args.overwrite)
        results = run_study_command(options, [study], quiet=args.quiet, progress=args.progress)[
            study.name
        ]
    except filming.StimulusError as error:
        raise UsageError(_flagged(error)) from None
    seeds = results["run_seeds"]
    for line in results["planners_that_fell_short"]:
        print(f"not filmed: {line}")
    print(
        f"stimuli for bottle {results['bottle']} ({results['planner']} planner; runs: success "
        f"seed {seeds['success']}, failure seed {seeds['failure']}, prediction seed "
        f"{seeds['prediction']}) in {folder}; files listed in {folder / 'manifest.json'}"
    )
    return 0


# --- analyze: the trust study's statistics from participant responses -------------------------


def configure_analyze(parser):
    from howwhy.studies.cli import add_run_options

    # without --out (or --resume) nothing is written
    add_run_options(
        parser, out_help="run folder to write the tables and figure 2.15 into (default: none)"
    )
    parser.add_argument(
        "responses",
        nargs="?",
        type=Path,
        help="participant-response CSV"
        " (format: README, or `pydoc howwhy.studies.bottle.trust_responses`)",
    )
    parser.add_argument("--json", action="store_true", help="print the analysis as JSON")
    parser.add_argument(
        "--synthetic",
        type=integer(
            2,
            MAX_SYNTHETIC,
            why="participants per group; each takes ~45 KB and ~1.5 ms, 10,000 ~0.5 GB",
        ),
        metavar="N",
        help="instead of a CSV, analyse N synthetic participants per group (2-"
        f"{MAX_SYNTHETIC:,}; labelled synthetic; drawn from --seed)",
    )
    parser.add_argument(
        "--questions",
        type=Path,
        metavar="CSV",
        help="the stimuli's prediction/questions.csv: check every row's question and "
        "correct_action against the clips shown (with --synthetic: answer these questions)",
    )


def run_analyze(args) -> int:
    """With --out (or --resume): the study ``trust-analysis`` (a CSV) or
    ``trust-study-synthetic`` (--synthetic N), files in RUN/<study>/; without: print only."""
    from howwhy.studies.bottle import trust_responses, trust_study
    from howwhy.studies.bottle.trust_analysis import analyze, headline
    from howwhy.studies.cli import run_options, run_study_command
    from howwhy.studies.run.registry import all_studies

    if (args.responses is None) == (args.synthetic is None):
        raise UsageError("give a responses CSV or --synthetic N (one of them)")
    try:  # check the files before any run folder is made
        answers = trust_responses.load_answers(args.questions) if args.questions else None
        if args.responses is not None:
            responses = trust_responses.load_responses(args.responses, answers)
    except trust_responses.ResponseFormatError as error:
        raise UsageError(str(error)) from None
    if args.out is None and args.resume is None:
        if args.synthetic is not None:
            seed = trust_study.participants_seed(args.seed)
            _, responses = trust_study.synthetic_responses(seed, args.synthetic, answers)
        analysis = analyze(responses)
    else:
        if args.synthetic is not None:
            study = all_studies()[trust_study.SYNTHETIC_STUDY]
            study_options = {"synthetic": args.synthetic}
        else:
            study = trust_study.TRUST_ANALYSIS
            study_options = {"responses": str(args.responses)}
        if args.questions:
            study_options["questions"] = str(args.questions)
        options = run_options(args, study_options, prefix="trust-")
        run_study_command(options, [study], quiet=args.quiet, progress=args.progress)
        folder = options.out / study.name
        analysis = json.loads((folder / "analysis.json").read_text())
    if args.json:
        print_json(analysis, indent=2)
    else:
        print(headline(analysis))
        if args.out or args.resume:
            print(f"tables and figure 2.15 in {folder}")
    return 0


# --- train: the embodied haptic model on real and on simulated data --------------------------


def configure_train(parser):
    from howwhy.studies.bottle.haptic_training import (
        LEARNING_RATE,
        PAPER_EPOCHS,
        PATIENCE,
        SIM_PAPER_EPOCHS,
    )

    parser.add_argument(
        "--epochs",
        type=COUNT,
        default=SIM_PAPER_EPOCHS,
        help=f"most epochs of the simulated-data training (default {SIM_PAPER_EPOCHS}; it stops "
        f"early once the held-out prediction loss has not improved for --patience epochs)",
    )
    parser.add_argument(
        "--real-epochs",
        type=COUNT,
        default=PAPER_EPOCHS,
        help=f"epochs of the real-data training (default {PAPER_EPOCHS}, table 2.4)",
    )
    parser.add_argument(
        "--learning-rate",
        type=positive_number,
        default=LEARNING_RATE,
        metavar="LR",
        help=f"Adam learning rate of the simulated-data training (default {LEARNING_RATE:g}, "
        "chosen on held-out loss; table 2.4 has 5e-5)",
    )
    parser.add_argument(
        "--patience",
        type=integer(0, 10_000, why="epochs without a better held-out loss; 0 turns it off"),
        default=PATIENCE,
        metavar="N",
        help=f"early stopping after N epochs without a better held-out prediction loss "
        f"(default {PATIENCE}; 0: run every epoch)",
    )
    parser.add_argument(
        "--prediction-loss",
        choices=("both", "human"),
        default="both",
        help="L_prediction of eq. 2.3: both = the human term and the robot's term through the "
        "embodiment mapping (default), human = the human term only (the ablation)",
    )
    parser.add_argument(
        "--seed",
        type=SEED,
        default=0,
        help="run seed (default 0): the model and figures of `bottle study --seed S` "
        "(training seed 0 of its three)",
    )
    parser.add_argument(
        "--training-seed",
        type=integer(0, 19, why="the study's training seeds are 0 to --training-seeds - 1"),
        default=0,
        metavar="K",
        help="which of `bottle study --train`'s training seeds to train (0-19, default 0): "
        "the model of its replicate K, for the same --seed",
    )
    parser.add_argument(
        "--glove-size",
        type=integer(
            27,
            MAX_GLOVE_SIZE,
            why="the glove vector's length; the data and the autoencoder grow with it (the real "
            "OpenBottle glove has 159)",
        ),
        default=80,
        metavar="N",
        help="size of the simulated glove vector (26 force + N-26 pose; 27-"
        f"{MAX_GLOVE_SIZE}, default 80)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        metavar="PATH",
        help="where to save the simulated-data model's weights (default: the user cache, "
        "$HOWWHY_HAPTIC_WEIGHTS or ~/.cache/howwhy/haptic-sim.pt, which `bottle study` reads); "
        "the training curves and held-out figures go beside it as PATH.training.json",
    )
    parser.add_argument(
        "--demonstrations",
        type=demonstration_counts,
        default=(29, 23, 12),
        metavar="N1,N2,N3",
        help="simulated demonstrations for bottles 1, 2, 3 (each 1-"
        f"{MAX_DEMONSTRATIONS}; default 29,23,12; a fifth of each is held out)",
    )
    parser.add_argument("--skip-real", action="store_true", help="do not train on the real data")
    parser.add_argument("--json", action="store_true", help="print the metrics as JSON")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    parser.add_argument(
        "--progress",
        action="store_true",
        help="epoch bars on stderr even when it is not a terminal (default: only at a "
        "terminal; --quiet wins)",
    )


@contextmanager
def _epoch_bars(args):
    """``bar(description, total)``: a context giving an ``on_epoch`` callback that advances a
    bar of ``total`` epochs on stderr (the bars of `reproduce`; none when they are off)."""
    from howwhy.studies.run.driver import progress_columns, progress_console, show_progress

    if not show_progress(args.quiet, args.progress):
        yield lambda description, total: nullcontext(None)
        return
    from rich.progress import Progress

    progress = Progress(*progress_columns(), console=progress_console(args.quiet, args.progress))

    @contextmanager
    def bar(description, total):
        task = progress.add_task(description, total=total)
        try:
            yield lambda epoch, losses: progress.update(task, completed=epoch)
        except BaseException:
            progress.update(task, description=f"{description} (interrupted)")
            raise

    with progress:
        yield bar


def run_train(args) -> int:
    """A file tool, not a study: it writes one weights file (atomically) that `bottle study`
    and `bottle stimuli` read."""
    from howwhy.studies.bottle import haptic_training
    from howwhy.studies.run import atomic

    out = args.out or haptic_training.default_haptic_weights()
    _writable_file(out, "--out" if args.out else "the haptic model cache")  # before training
    report = {}
    with _epoch_bars(args) as bar:
        if not args.skip_real:
            with bar("real data: epochs", args.real_epochs) as on_epoch:
                report["real"] = haptic_training.evaluate_real_haptic(
                    seed=haptic_training.training_seed(args.seed, "real"),
                    epochs=args.real_epochs,
                    on_epoch=on_epoch,
                )
        with bar("simulated data: epochs", args.epochs) as on_epoch:
            model, history, info = haptic_training.train_simulated_haptic(
                seed=haptic_training.training_seed(args.seed, replicate=args.training_seed),
                epochs=args.epochs,
                glove_size=args.glove_size,
                counts=dict(zip("123", args.demonstrations, strict=True)),
                on_epoch=on_epoch,
                learning_rate=args.learning_rate,
                patience=args.patience,
                prediction_loss=args.prediction_loss,
            )
    curves = out.with_name(out.name + ".training.json")
    try:
        atomic.write_atomically(out, model.save)
        atomic.write_text(curves, atomic.json_text({**info, "history": history}) + "\n")
    except OSError as error:
        raise UsageError(f"--out {out}: cannot write ({error.strerror})") from None
    report["simulated"] = {**info, "weights": str(out), "curves": str(curves)}
    if args.json:
        print_json(report, indent=2)
        return 0
    if "real" in report:
        real = report["real"]
        base = real["baselines"]
        print(
            "real OpenBottle data: held-out next-action accuracy "
            f"{real['next_action_accuracy']:.3f} (majority {base['majority_class']:.3f},"
            f" current-action only {base['current_action_only']:.3f}); held-out "
            f"Baxter run {real['robot_next_action_accuracy']:.3f} (current-action only "
            f"{real['robot_baselines']['current_action_only']:.3f}); reconstruction error "
            f"{real['reconstruction_error']:.2f} vs {real['reconstruction_error_train_mean']:.2f}"
            " for the training mean"
        )
    print(
        f"SIMULATED demonstrations: {info['demonstrations']} demonstrations "
        f"({info['validation_demonstrations']} held out), {info['robot_executions']} robot "
        f"replays; lr {info['learning_rate']:g}, kept epoch {info['kept_epoch']} of "
        f"{info['epochs_run']} run; training next-action accuracy "
        f"{info['train_next_action_accuracy']:.3f}"
    )
    for line in held_out_lines(info):
        print(line)
    print(f"weights in {out}; curves and held-out figures in {curves}")
    return 0


def held_out_lines(info: dict) -> list[str]:
    """The held-out figures of one simulated-data training as text lines."""
    if "held_out" not in info:
        return ["no held-out demonstrations (too few per bottle): no held-out figures"]
    held, accuracy = info["held_out"], info["held_out_accuracy"]
    lines = [
        f"held out: mapping error {held['mapping']:.3f}, prediction loss human "
        f"{held['prediction_human']:.3f} robot {held['prediction_robot']:.3f}, next-action "
        f"accuracy robot path {accuracy['overall']['robot']:.3f} human path "
        f"{accuracy['overall']['human']:.3f}"
    ]
    for bottle, row in accuracy["grasp_rows"].items():
        lines.append(
            f"  after grasp on bottle {bottle} ({row['rows']} held-out rows, next: "
            f"{'/'.join(row['true_next'])}): p(pinch) {row['p_pinch']:.3f}, p(push) "
            f"{row['p_push']:.3f}, p(twist) {row['p_twist']:.3f}, accuracy {row['accuracy']:.3f}"
        )
    return lines


# --- study: every bottle x planner, success rates, chi-square (section 2.4.1) ---------------


def _names(text: str, known, option: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in known]
    if unknown or not names:
        raise UsageError(f"{option}: {', '.join(unknown) or 'empty'} not in {', '.join(known)}")
    return list(dict.fromkeys(names))


def _check_robot_weights(weights: Path) -> None:
    """The robot's planners need a model over the world's 10 actions (not the 13 glove labels
    of a real-data model)."""
    from howwhy.models.haptic import HapticModel
    from howwhy.sims.bottle.names import ACTIONS

    if weights.is_dir():
        raise UsageError(f"--weights {weights}: a directory, not a weights file")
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


def configure_study(parser):
    from howwhy.inference.planner_names import PLANNERS
    from howwhy.sims.bottle.names import BOTTLES
    from howwhy.studies.cli import add_run_options

    parser.add_argument(
        "--runs",
        type=integer(
            1,
            MAX_RUNS,
            why="runs per bottle and planner, all queued up front; each is a simulated episode "
            "and a unit file",
        ),
        default=31,
        help=f"runs per bottle and planner (1-{MAX_RUNS}; default 31)",
    )
    parser.add_argument(
        "--bottles",
        default="1,2,3,4,5",
        help=f"comma-separated bottles {BOTTLES[0]}-{BOTTLES[-1]} (default 1,2,3,4,5)",
    )
    parser.add_argument(
        "--planners",
        default=",".join(PLANNERS),
        help=f"comma-separated planners ({', '.join(PLANNERS)}; default all)",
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
        default=300,
        help="most epochs of each simulated-data training if the haptic model must be trained "
        "(at least 1; default 300, early stopping on held-out loss)",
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
        default=3,
        metavar="K",
        help="haptic trainings when the study trains (1-20, default 3): each runs every "
        "bottle x planner; rates are the mean with the range over them",
    )
    parser.add_argument(
        "--prediction-loss",
        choices=("both", "human"),
        default="both",
        help="L_prediction of eq. 2.3 for the trained models (both: human + robot path, "
        "default; human: human path only); a training study also runs the other as ablation",
    )
    parser.add_argument(
        "--max-actions",
        type=COUNT,
        default=20,
        metavar="N",
        help="action limit per run (at least 1; default 20)",
    )
    parser.add_argument("--json", action="store_true", help="print success rates and chi2 as JSON")
    # --out is the run folder: every run (actions, forces, outcome) lands in its units/
    add_run_options(parser)


def run_study(args) -> int:
    """The registered study "bottle-robot" with this command's bottles, planners and runs."""
    from howwhy.inference.planner_names import PLANNERS
    from howwhy.sims.bottle.names import BOTTLES
    from howwhy.studies.bottle import haptic_training
    from howwhy.studies.cli import run_options, run_study_command
    from howwhy.studies.run import atomic
    from howwhy.studies.run.registry import all_studies

    bottles = _names(args.bottles, BOTTLES, "--bottles")
    planners = _names(args.planners, PLANNERS, "--planners")
    weights = args.weights or haptic_training.default_haptic_weights()
    if args.weights and not weights.exists():
        raise UsageError(f"--weights {weights}: no such file")
    study_options = {
        "bottles": bottles,
        "planners": planners,
        "runs": args.runs,
        "epochs": args.epochs,
        "max_actions": args.max_actions,
        "real_haptic": False,
        "training_seeds": args.training_seeds,
        "prediction_loss": args.prediction_loss,
    }
    needs_haptic = bool(set(planners) - {"symbolic"})
    train_into = None
    if args.train and args.weights:
        raise UsageError("--train trains the haptic models: it cannot be combined with --weights")
    # --train: the study trains its models in the run folder and leaves the cache alone
    if needs_haptic and not args.train and weights.exists():
        _check_robot_weights(weights)
        study_options["weights"] = str(weights.resolve())
    elif needs_haptic and not args.train:
        train_into = weights
        _writable_file(weights, "the haptic model cache")  # before the study trains it
        print(f"training the haptic model ({args.epochs} epochs) into {weights}", file=sys.stderr)
    options = run_options(args, study_options=study_options, prefix="bottle-robot-")
    study = all_studies()["bottle-robot"]
    run_study_command(options, [study], quiet=args.quiet, progress=args.progress)
    folder = Path(options.out) / study.name
    if train_into is not None:
        trained = (folder / "haptic_simulated.pt").read_bytes()
        try:
            atomic.write_atomically(train_into, lambda tmp: tmp.write_bytes(trained))
        except OSError as error:
            raise UsageError(f"--weights {train_into}: cannot write ({error.strerror})") from None
    results = json.loads((folder / "results.json").read_text())
    rates, tests = results["success"], results["chi2"]
    payload = {
        "data": "simulated",
        "runs": args.runs,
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
        f"SIMULATED success rates over {args.runs} runs x {seeds} training seed(s)"
        + (" (mean [min-max over training seeds])" if seeds > 1 else "")
        + ":"
    )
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


# name -> (one-line help, configure(parser), run(args)); one entry per `howwhy bottle` subcommand.
SUBCOMMANDS = {
    "train": (
        "train the embodied haptic model (tables 2.1-2.4) on the real OpenBottle data and on "
        "simulated demonstrations",
        configure_train,
        run_train,
    ),
    "study": (
        "robot study: every bottle x planner (symbolic, haptic, GEP), success rates, chi-square",
        configure_study,
        run_study,
    ),
    "stimuli": (
        "render the trust study's stimuli: success/failure videos with each group's panel, "
        "prediction clips",
        configure_stimuli,
        run_stimuli,
    ),
    "analyze": (
        "trust-study statistics (ANOVA, t-tests, 95%% CIs, figure 2.15) from participant responses",
        configure_analyze,
        run_analyze,
    ),
}


def configure(parser):
    subparsers = parser.add_subparsers(dest="bottle_command", required=True, metavar="SUBCOMMAND")
    for name, (summary, configure_one, run_one) in SUBCOMMANDS.items():
        sub = subparsers.add_parser(name, help=summary, description=summary.replace("%%", "%"))
        configure_one(sub)
        sub.set_defaults(bottle_run=run_one)


def run(args) -> int:
    return args.bottle_run(args)
