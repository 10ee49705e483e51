"""`howwhy bottle train`: the embodied haptic model on real and on simulated data."""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

from howwhy.studies.cli import COUNT, SEED, UsageError, integer, print_json
from howwhy.studies.cli.bottle_arguments import (
    MAX_DEMONSTRATIONS,
    MAX_GLOVE_SIZE,
    demonstration_counts,
    positive_number,
    writable_file,
)
from howwhy.studies.run import atomic


def configure(parser):
    # haptic_training (numpy): 0.06 s, for `bottle --help` but not `howwhy --help`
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
    parser.add_argument("--quiet", action="store_true", help="no time estimate or progress")
    parser.add_argument(
        "--progress",
        action="store_true",
        help="epoch bars on stderr even when it is not a terminal (default: bars at a "
        "terminal, else plain lines; --quiet wins)",
    )


@contextmanager
def _epoch_bars(args):
    """``bar(description, total)``: a context giving an ``on_epoch`` callback that advances a
    bar of ``total`` epochs on stderr (the progress of `reproduce`: bars, plain lines or none)."""
    # the run driver: 0.1 s; `howwhy --help` imports this module
    from howwhy.studies.run.driver import progress_display

    progress = progress_display(args.quiet, args.progress)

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


def run(args) -> int:
    """A file tool, not a study: it writes one weights file (atomically) that `bottle study`
    and `bottle stimuli` read."""
    # haptic_training and the run driver: 0.1 s; `howwhy --help` imports this module
    from howwhy.studies.bottle import haptic_training
    from howwhy.studies.run.driver import announce_command

    out = args.out or haptic_training.default_haptic_weights()
    writable_file(out, "--out" if args.out else "the haptic model cache")  # before training
    announce_command("bottle train", "training the haptic model", quiet=args.quiet)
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
