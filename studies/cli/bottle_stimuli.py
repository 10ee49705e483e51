"""`howwhy bottle stimuli`: the trust study's stimuli (study ``explanation-panels``)."""

from __future__ import annotations

from pathlib import Path

from howwhy.inference.planner_names import STIMULUS_PLANNERS
from howwhy.studies.cli import UsageError, add_run_options, integer, run_options, run_study_command
from howwhy.studies.cli.bottle_arguments import positive_number


def configure(parser):
    # the bottle studies' options (numpy, PIL): 0.07 s, for `bottle --help` but not `howwhy --help`
    from howwhy.studies.bottle.options import COMMAND_PLANNER, QUICK_REPLAYS, PanelsOptions
    from howwhy.studies.bottle.video_encoding import VIDEO_FORMATS

    default = PanelsOptions.default_text
    # quick stimuli serve `howwhy serve --stimuli` as well; the scales differ in the force scale
    add_run_options(parser)
    parser.add_argument("--bottle", help=f"bottle to film (1-7; default {default('bottle')})")
    parser.add_argument(
        "--planner",
        choices=STIMULUS_PLANNERS,
        default=COMMAND_PLANNER,
        help=f"planner whose executions are filmed (default {COMMAND_PLANNER}); auto: gep when a "
        "trained haptic model exists (`howwhy bottle train`), else symbolic",
    )
    parser.add_argument(
        "--format",
        choices=VIDEO_FORMATS,
        help="animated GIF per video, H.264 MP4 (plays in every browser) or a folder of PNG "
        f"frames per video (default {default('format')})",
    )
    parser.add_argument(
        "--look-ahead",
        type=integer(0, 6, why="planning steps drawn below the current action; 0 turns it off"),
        metavar="N",
        help="planning steps the symbolic and GEP panels show beyond the current action, with "
        f"their path probabilities (0-6, default {default('look_ahead')}; 0: none)",
    )
    parser.add_argument(
        "--every",
        type=integer(1, 240, why="the video shows 240/N frames a second: at least 1"),
        metavar="N",
        help="keep one video frame per N physics frames (240 Hz; 1-240, default "
        f"{default('every')} = {240 // PanelsOptions.every} fps)",
    )
    parser.add_argument(
        "--max-tries",
        type=integer(3),
        metavar="N",
        help="robot runs to try while looking for a success, a failure and a second success "
        f"(at least 3; default {default('max_tries')})",
    )
    parser.add_argument(
        "--max-force",
        type=positive_number,
        metavar="NEWTONS",
        help="force shown pure red on the palm (default: the largest force magnitude while the "
        f"robot replays the demonstration sentences in the simulator: {QUICK_REPLAYS} per bottle "
        "at --scale quick, all 64 at --scale paper, the dissertation's)",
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
    from howwhy.studies.bottle import stimuli  # 0.4 s; `howwhy --help` imports this module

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


def run(args) -> int:
    """The study ``explanation-panels`` with these options; the stimuli land in
    RUN/explanation-panels/stimuli/ (RUN = --out)."""
    # the filming study and the registry: 0.2 s; `howwhy --help` imports this module
    from howwhy.studies.bottle import filming
    from howwhy.studies.bottle.options import PanelsOptions
    from howwhy.studies.run.registry import all_studies

    # the planner always: this command's default (auto) is not the study's (symbolic)
    study_options = {"planner": args.planner}
    for key in ("bottle", "format", "look_ahead", "every", "max_tries", "max_force"):
        if getattr(args, key) is not None:
            study_options[key] = getattr(args, key)
    study = all_studies()["explanation-panels"]
    try:
        filming.check_parameters(study_options.get("bottle", PanelsOptions.bottle), args.planner)
        options = run_options(args, study_options, prefix="stimuli-")
        folder = options.out / study.name / "stimuli"
        if not options.resume:  # a resumed run redoes an unfinished study from scratch
            _check_stimuli_folder(folder, options.out, args.overwrite)
        results = run_study_command(
            options, [study], args.quiet, args.progress, command="bottle stimuli"
        )[study.name]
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
