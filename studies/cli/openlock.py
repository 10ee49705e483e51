"""`howwhy openlock`: play an OpenLock room in the terminal, or run the causal-learner study."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from howwhy.inference.causal.names import ABLATIONS, SCORING
from howwhy.studies.cli import (
    COUNT,
    UsageError,
    add_run_options,
    integer,
    print_json,
    run_options,
    run_study_command,
)

HELP = "OpenLock (chapter 3): play a room in the terminal, or run the causal learner's study"
DESCRIPTION = (
    HELP + "\n\n  howwhy openlock play --schema CE3 --room 1     numbered choices, state after each"
    "\n                                                 action, every action logged (JSON Lines)"
)

STUDY = "openlock-transfer"  # the registered study that `howwhy openlock study` runs
# One agent plays its condition's rooms in about 0.1-0.5 s of CPU on the faithful space (plus
# a few seconds per worker to build each g^I pattern once)
# and writes a ~1.1 KB unit; the units of every agent are listed before the first one runs.
MAX_AGENTS = 10_000
ABLATION_HELP = (
    "none: full model; top-down: no top-down prior (instance learning only); "
    "bottom-up: no bottom-up likelihood; no-learning: neither (pruning only); all: every one "
    "of them plus the full model under the other --top-down semantics, drawn together in "
    "figure_3_5.png (default none). The full model's figure is figure_3_4.png (fig. 3.4)"
)
# the learner options that are flags here (a learner refuses the ones it does not take)
OPTION_FLAGS = {"likelihood": "--likelihood", "top_down": "--top-down", "scoring": "--scoring",
                "samples": "--samples"}  # fmt: skip


def _space_help(learners) -> str:
    """--space's help from the learner registry: each learner and the options it takes."""
    parts = [
        f"{name}: {entry.summary}; takes {', '.join(OPTION_FLAGS[o] for o in entry.options)}"
        for name, entry in learners.items()
    ]
    return (
        "the causal learner (default faithful; sampled, the only one for 5-lever rooms, with "
        "--levers 5). " + ". ".join(parts) + ". --ablation applies to every learner; a flag a "
        "learner does not take is refused"
    )


LEVERS_HELP = (
    "4: the human protocol of section 3.3.2 (3-lever training rooms 1-6, 4-lever "
    "rooms 7-11); 5: this toolkit's 5-lever extension, not the dissertation's: the baseline "
    "conditions CC5 and CE5, each agent the 5-lever rooms 12-16 in random order, with the "
    "sampled learner (the authors' space does not enumerate there); --json prints "
    "{baseline: {CC5: [...], CE5: [...]}, transfer: {}, ttests: {}}"
)
TOP_DOWN_HELP = (
    "text: exp(-GED) mixture over atomic schemas at the room's size (eq. 3.9-3.10) "
    "and 1/|class| within each abstract schema (eq. 3.11); authors: each abstract schema takes "
    "its nearest atomic schema's belief, no division by class size (their code). Both are "
    "uniform over chains until the room's first solution (g^I are built then). Faithful "
    "and sampled spaces only"
)
LIKELIHOOD_HELP = (
    "sample: each factor of eq. 3.8 is a multinomial drawn from its Dirichlet, "
    "redrawn whenever the Dirichlet is updated (the text); mean: the Dirichlet's mean"
)


def _study_description(conditions, attempt_limit: int) -> str:
    return (
        "Run the causal theory induction learner through the human protocol (section 3.3.2): "
        f"baselines {', '.join(conditions[:2])} (five 4-lever rooms) and transfers "
        f"{', '.join(conditions[2:])} (six 3-lever rooms, then room 7), {attempt_limit} "
        "attempts per room; or, with --levers 5, the baselines CC5 and CE5 on this toolkit's "
        "5-lever rooms 12-16 with the sampled learner: "
        f"the registered study {STUDY} with these options. Writes a run "
        f"folder (RUN/{STUDY}/attempts.csv, figures 3.4 / 3.5, results.json; RUN/report.html); "
        "--json prints {baseline, transfer, ttests} alone on stdout and the study's folder "
        "on stderr. Agents are written as they finish; "
        "--resume continues an interrupted run. Simulated agents, simulated room."
    )


def configure(parser):
    # the sim (it registers its gymnasium env), the learners and the study: 0.2-0.25 s, which
    # `howwhy --help` (it imports this module) need not pay when it only lists subcommands
    from howwhy.inference.causal.learners import LEARNERS
    from howwhy.inference.causal.sampled import DEFAULT_SAMPLES
    from howwhy.sims.openlock.names import CONDITIONS, FIVE_LEVER_CONDITIONS, HUMAN_ATTEMPT_LIMIT
    from howwhy.sims.openlock.rooms import ROOMS
    from howwhy.studies.openlock.transfer import TransferOptions

    default = TransferOptions.default_text  # the study's own defaults, by scale
    commands = parser.add_subparsers(dest="openlock_command", metavar="COMMAND", required=True)
    play = commands.add_parser(
        "play",
        help="play a room in the terminal",
        description=(
            "Escape the OpenLock room: find every way to open the door. Each attempt is at most 3 "
            "actions; pick an action by its number. Type q to stop."
        ),
    )
    play.add_argument("--schema", default="CE3", help="CC3, CE3, CC4, CE4, ... (default CE3)")
    play.add_argument(
        "--room",
        type=integer(1, len(ROOMS)),
        default=1,
        help="room configuration 1-16 (1-11 the dissertation's, 12-16 this toolkit's 5-lever "
        "rooms; default 1)",
    )
    play.add_argument(
        "--attempt-limit",
        type=COUNT,
        default=HUMAN_ATTEMPT_LIMIT,
        help=f"attempts (default {HUMAN_ATTEMPT_LIMIT})",
    )
    play.add_argument("--physics", action="store_true", help="drive the pymunk world too")
    play.add_argument(
        "--log", type=Path, help="JSON Lines action log (default openlock-play-<time>.jsonl)"
    )
    play.add_argument("--player", default="human", help="name written to the log")
    study = commands.add_parser(
        "study",
        help="run the causal learner on the human protocol",
        description=_study_description(CONDITIONS, HUMAN_ATTEMPT_LIMIT),
    )
    study.add_argument(
        "--agents",
        type=integer(
            1,
            MAX_AGENTS,
            why="agents per condition; each takes up to 0.5 s of CPU and a 1 KB unit file, so "
            f"{MAX_AGENTS:,} per condition is up to 8 CPU-hours and 70 MB for six conditions",
        ),
        help=f"agents per condition (default {default('agents')}; at most {MAX_AGENTS:,})",
    )
    study.add_argument(
        "--conditions",
        help=f"comma-separated conditions (default all: {','.join(CONDITIONS)}; with "
        f"--levers 5: {','.join(FIVE_LEVER_CONDITIONS)})",
    )
    study.add_argument(
        "--levers",
        type=integer(4, 5, why="4: the human protocol; 5: the 5-lever baselines"),
        help=f"{LEVERS_HELP} (default {default('levers')})",
    )
    # the names are the causal agent's (checked when the study runs: its module is heavy)
    study.add_argument("--ablation", default="none", help=ABLATION_HELP)
    study.add_argument("--json", action="store_true", help="print the summary as JSON")
    study.add_argument("--space", choices=tuple(LEARNERS), help=_space_help(LEARNERS))
    study.add_argument(
        "--samples",
        type=integer(2, 100_000, why="sampled g^I per abstract schema per estimate"),
        help="--space sampled: g^I drawn per abstract schema on average each time pruning "
        "changed the space, shared out in proportion to p(g^A) and split over the placements "
        f"of the solutions found (default {DEFAULT_SAMPLES})",
    )
    study.add_argument(
        "--top-down",
        choices=("text", "authors"),
        help=f"{TOP_DOWN_HELP} (default {default('top_down')})",
    )
    study.add_argument(
        "--likelihood",
        choices=("sample", "mean"),
        help=f"{LIKELIHOOD_HELP} (default {default('likelihood')})",
    )
    study.add_argument(
        "--scoring",
        choices=SCORING,
        help="chain (as the authors' code scores, ModelBasedRL.greedy_action_policy): "
        "each goal chain's whole likelihood x top-down belief, summed by the next action; "
        "subchain (the text's reading of eq. 3.14-3.15): the next action's likelihood x its "
        f"top-down subchain prior (default {default('scoring')})",
    )
    study.add_argument(
        "--study-seeds",
        type=integer(1, 100, why="whole protocol repeats with fresh agent seeds"),
        help="repeat the protocol with K independent seeds: per-condition SD, t with df, "
        f"Cohen's d and each finding per seed in results.json (default {default('study_seeds')})",
    )
    add_run_options(study, default_scale="quick")
    space = commands.add_parser(
        "space",
        help="sizes of the causal hypothesis space for a room",
        description=(
            "Build the authors' hypothesis space for a room and print its sizes: causal "
            "relations, chains, chains left by the room-entry colour pruning, goal chains "
            "(those that open the door), their distinct action sequences, abstract schemas, and "
            "instantiated schemas g^I counted right after the room's first solution (its first "
            "solution in canonical order, with only the colour pruning applied before it; the "
            "authors' count also excluded chains pruned by the attempts before the solution), "
            "with the seconds and bytes the build took."
        ),
    )
    space.add_argument("--schema", default="CE4", help="CC3, CE3, CC4, CE4 (default CE4)")
    space.add_argument(
        "--room", type=integer(1, len(ROOMS)), default=7, help="room configuration (default 7)"
    )
    space.add_argument("--json", action="store_true", help="print the sizes as JSON")
    analyze = commands.add_parser(
        "analyze",
        help="analyse people's attempts (from `howwhy participants export`), fig. 3.4",
        description=(
            "Read an attempts CSV (`howwhy participants export --study openlock`, or a model "
            "run's attempts.csv) and print the summary of `howwhy openlock study` (baseline, "
            "transfer, t-tests) for the people in it, labelled data: human. Participants who "
            "did not finish every room are left out (counted in unfinished_left_out). Draws "
            "fig. 3.4 (--figure), with the full model's curves beside the people's when "
            "--model-run names a `howwhy openlock study` run folder."
        ),
    )
    analyze.add_argument("attempts", type=Path, help="attempts CSV")
    analyze.add_argument("--json", action="store_true", help="print the summary as JSON")
    analyze.add_argument(
        "--model-run", type=Path, metavar="DIR", help="a `howwhy openlock study` run folder"
    )
    analyze.add_argument(
        "--figure",
        type=Path,
        help="where to write fig. 3.4 (default: figure_3_4_human.png beside the CSV)",
    )


class TerminalPlayer:
    """A person at the terminal as a `howwhy.sims.openlock.protocol` agent."""

    def __init__(self, read=None, write=print):
        # looked up at construction, not definition, so a test (or a GUI) can replace input()
        self.read, self.write = read or input, write

    def begin_room(self, observation, info) -> None:
        self.write(f"Room {info['room']} ({info['num_solutions']} solutions to find).")
        self._show(observation, info)

    def _show(self, observation, info) -> None:
        # the sim: 0.2 s (see configure)
        from howwhy.sims.openlock.names import NUM_ACTIONS, POSITIONS, action_name

        lines = []
        for i, name in enumerate(POSITIONS):
            colour = "grey " if observation[7 + i] else "white"
            lines.append(f"  {name:<10s} {colour} {'pushed' if observation[i] else 'pulled'}")
        door = ("unlocked" if observation[14] else "locked") + (", open" if observation[15] else "")
        lines.append(f"  door {door}")
        found = len(info["solutions_found"])
        lines.append(
            f"attempts {info['attempts']}, solutions found {found}/{info['num_solutions']}"
        )
        choices = "  ".join(f"{a}:{action_name(a)}" for a in range(NUM_ACTIONS))
        self.write("\n".join(lines) + "\n" + choices)

    def act(self, observation, info) -> int:
        from howwhy.sims.openlock.core import check_action  # 0.2 s (see configure)

        while True:
            try:
                text = self.read("action> ").strip()
            except EOFError:
                raise KeyboardInterrupt from None
            if text.lower() in ("q", "quit", "exit"):
                raise KeyboardInterrupt
            if not text.isdigit():
                self.write(f"your choice: {text!r} is not an action number (0-14), or q to stop")
                continue
            try:
                return check_action(int(text), "your choice")
            except ValueError as error:
                self.write(str(error))

    def update(self, action, observation, reward, terminated, info) -> None:
        if info.get("new_solution"):
            self.write("You found a new solution!")
        if terminated:
            self.write("The attempt is over; the room resets.")
        self._show(observation, info)


def run_study(args) -> int:
    # the learners, the sim and the study (scipy.stats): 0.25 s and more (see configure); the
    # registry and the report (dataclasses, html): 13 ms of `howwhy --help`'s 60
    from howwhy.inference.causal.learners import LEARNERS, registration
    from howwhy.sims.openlock.names import CONDITIONS, FIVE_LEVER_CONDITIONS
    from howwhy.studies.openlock.comparisons import test_text
    from howwhy.studies.openlock.transfer import TransferOptions
    from howwhy.studies.run.registry import all_studies
    from howwhy.studies.run.report import HELD_TEXT

    five = args.levers == 5
    known_conditions = FIVE_LEVER_CONDITIONS if five else CONDITIONS
    # only the options given go to the study; `TransferOptions` holds the defaults
    study_options = {"ablation": args.ablation}
    if args.conditions is not None:
        conditions = [c.strip() for c in args.conditions.split(",") if c.strip()]
        if not conditions:
            known = ", ".join(known_conditions)
            raise UsageError(
                f"--conditions {args.conditions!r} selects nothing (choose from {known})"
            )
        unknown = [c for c in conditions if c not in known_conditions]
        if unknown:
            levers = "--levers 5" if five else "the human protocol (--levers 4)"
            raise UsageError(
                f"--conditions: unknown {unknown} for {levers} (known: {known_conditions})"
            )
        study_options["conditions"] = conditions
    if args.ablation not in (*ABLATIONS, "all"):
        known = ", ".join((*ABLATIONS, "all"))
        raise UsageError(f"--ablation: unknown {args.ablation!r} (known: {known})")
    for key in ("agents", "space", "likelihood", "top_down", "scoring", "study_seeds", "levers",
                "samples"):  # fmt: skip
        if getattr(args, key) is not None:
            study_options[key] = getattr(args, key)
    scale = args.scale or "quick"
    levers = {"levers": args.levers} if args.levers else {}
    space = args.space or TransferOptions.from_options(scale, levers).space  # the default
    entry = registration(space)
    if five and entry.max_solutions < 4:
        raise UsageError(
            f"--space {space}: the g^I of 5-lever rooms cannot be enumerated; --levers 5 runs "
            "the sampled learner (--space sampled, its default)"
        )
    for option, flag in OPTION_FLAGS.items():  # a flag the learner has no use for
        value = getattr(args, option)
        if option != "likelihood" and value is not None and option not in entry.options:
            takers = [name for name, e in LEARNERS.items() if option in e.options]
            raise UsageError(
                f"{flag} {value}: applies to --space {' and '.join(takers)}, not --space "
                f"{space} (that learner has no such choice)"
            )
    try:  # the rest checked now, so that a bad combination fails before the run folder is made
        TransferOptions.from_options(scale, study_options)
    except ValueError as error:
        raise UsageError(str(error)) from None
    options = run_options(args, study_options, prefix="openlock-study-")
    run_study_command(
        options, [all_studies()[STUDY]], quiet=args.quiet or args.json, progress=args.progress
    )
    results = json.loads((options.out / STUDY / "results.json").read_text())
    ablation = options.study_options["ablation"]
    summary = results["summaries"]["none" if ablation == "all" else ablation]
    if args.json:  # stdout is the JSON alone; where the files went is said on stderr
        print(f"results: {options.out / STUDY}", file=sys.stderr)
        print_json(summary)
        return 0
    print(f"simulated agents, ablation {ablation}; folder {options.out / STUDY}")
    manifest = json.loads((options.out / STUDY / "manifest.json").read_text())
    for artifact in manifest["artifacts"]:
        if artifact["kind"] == "figure":
            print(f"figure {artifact['path']}: {artifact['reading']}")
    print_protocol_summary(summary)
    for row in results["tests"]:
        if row["study_seed"] == 0:
            print(f"test ({row['variant']}) {row['comparison']}: {row['b_name']} vs "
                  f"{row['a_name']}, {test_text(row)}")  # fmt: skip
    for claim, check in results["findings"].items():
        per_seed = [seed["findings"].get(claim) for seed in results["seeds"]]
        seeds = (
            f"; per study seed: {[HELD_TEXT[h][0] for h in per_seed]}" if len(per_seed) > 1 else ""
        )
        print(
            f"{claim}: {HELD_TEXT[check['holds']][0]} ({check['detail']}; {check['test']}){seeds}"
        )
    return 0


def _with_sd(means, sds) -> str:
    return ", ".join(
        f"{m:.2f}" if sd is None else f"{m:.2f} (SD {sd:.2f})"
        for m, sd in zip(means, sds, strict=True)
    )


def print_protocol_summary(summary: dict) -> None:
    """The human-protocol lines shared by `openlock study` and `openlock analyze`: per-room
    means with their SD across agents, and the transfer tests with d and its 95% CI."""
    # numpy: 0.08 s (see configure)
    from howwhy.studies.openlock.comparisons import test_text

    for condition, means in summary["baseline"].items():
        per_room = _with_sd(means, summary["baseline_sd"][condition])
        print(f"baseline {condition}: attempts per room {per_room}")
    for condition, mean in summary["transfer"].items():
        print(f"transfer {condition}: {_with_sd([mean], [summary['transfer_sd'][condition]])} "
              "attempts in the transfer room")  # fmt: skip
    for target, test in summary["ttests"].items():
        agents = f"{test['b']['n']} + {test['a']['n']} agents"
        print(f"t-test transfer to {target} ({agents}): {test_text(test)}")


def run_analyze(args) -> int:
    # the human data's analysis (the sim, pyplot): 0.25 s and more (see configure)
    from howwhy.studies.openlock.human import analyse, figure_3_4

    figure = args.figure or args.attempts.parent / "figure_3_4_human.png"
    try:
        summary = analyse(args.attempts)
        figure_3_4(args.attempts, figure, args.model_run)
    except OSError as error:
        raise UsageError(f"{error.filename}: cannot read or write ({error.strerror})") from None
    except ValueError as error:
        raise UsageError(str(error)) from None
    if args.json:
        print(f"figure: {figure}", file=sys.stderr)
        print_json(summary)
        return 0
    print(f"data: {summary['data']}; participants {summary['participants']}; figure {figure}")
    if summary["unfinished_left_out"]:
        print(f"left out, not finished: {summary['unfinished_left_out']}")
    print_protocol_summary(summary)
    return 0


def run_space(args) -> int:
    # the hypothesis space and the sim: 0.2-0.25 s (see configure)
    from howwhy.inference.causal.hypothesis_space import space_sizes
    from howwhy.sims.openlock.core import compile_room
    from howwhy.sims.openlock.rooms import ROOMS

    try:
        tables = compile_room(args.schema, args.room)
    except ValueError as error:
        raise UsageError(f"--schema/--room: {error}") from None
    if tables.num_solutions not in (2, 3):
        raise UsageError(
            f"--schema {args.schema}: {tables.num_solutions} solutions; the space is "
            "enumerated for rooms with 2 or 3 (5-lever rooms: `openlock study --levers 5` "
            "samples it)"
        )
    grey = [role is not None for role in ROOMS[args.room].roles]
    sizes = space_sizes(grey, tables.num_solutions, tables.solutions[0])
    if args.json:
        print_json(sizes)
        return 0
    for key, value in sizes.items():
        print(f"{key}: {value:,}" if isinstance(value, int) else f"{key}: {value}")
    return 0


def run(args) -> int:
    if args.openlock_command == "study":
        return run_study(args)
    if args.openlock_command == "space":
        return run_space(args)
    if args.openlock_command == "analyze":
        return run_analyze(args)
    # the sim: 0.2 s (see configure)
    from howwhy.sims.openlock.core import compile_room
    from howwhy.sims.openlock.protocol import ActionLog, run_rooms

    room = args.room
    try:
        compile_room(args.schema, room)  # validates both before the game starts
    except ValueError as error:
        raise UsageError(f"--schema/--room: {error}") from None
    path = args.log or Path(f"openlock-play-{time.strftime('%Y%m%d-%H%M%S')}.jsonl")
    try:
        log = ActionLog(path, args.player)
    except OSError as error:
        raise UsageError(f"--log {path}: cannot write ({error.strerror})") from None
    player = TerminalPlayer()
    try:
        [result] = run_rooms(
            player, [(args.schema, room)], args.attempt_limit, physics=args.physics, log=log
        )
    except KeyboardInterrupt:
        print("\nstopped.", file=sys.stderr)
        return 0
    finally:
        log.close()
    print(
        f"Room finished after {result.attempts} attempts: "
        f"{result.solutions_found}/{result.num_solutions} solutions. Log: {path}"
    )
    return 0
