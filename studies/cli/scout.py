"""`howwhy scout`: play the robot scout game, run the value-alignment study, analyse logs."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from howwhy.studies.cli import (
    SEED,
    UsageError,
    add_run_options,
    integer,
    print_json,
    run_options,
    run_study_command,
)
from howwhy.studies.cli.grammar import save_figure
from howwhy.studies.run import atomic
from howwhy.studies.scout.names import (
    COMMANDER_ALIASES,
    COMMANDERS,
    DECILES,
    GROUPS,
    MAX_PARTICIPANTS,
    MIN_PARTICIPANTS,
    PARTICIPANTS_WHY,
    QUESTIONS,
    UPDATES,
)
from howwhy.studies.scout.options import AlignmentOptions

HELP = "chapter 4: the robot scout game, value alignment and explanations"
DESCRIPTION = (
    HELP + "\n\n  howwhy scout play      command the scouts yourself in the terminal (reads stdin)"
    "\n  howwhy scout study     the 3-format study on SYNTHETIC commanders (figure 4.6)"
    "\n  howwhy scout analyze   the study's analysis of any JSON Lines game log"
    "\n  howwhy scout figure    draw a study run's noise sweep (explanation effect by noise)"
    "\n  howwhy scout map       print (and draw) a seeded map"
)
# The key a person types for each sub-goal of ``howwhy.sims.scout.names.SUBGOALS``, in order.
SUBGOAL_KEYS = "dver"
# A value function is typed as 4 percentages (time, devices, explored, resources), both for
# --theta and for the value question; their sum may be off 100 by this much (rounding: 33,33,33,1
# is fine, and so is 33,33,33,0). The log keeps fractions summing to 1, as always.
PERCENT_TOLERANCE = 1.0
PLAY_DESCRIPTION = (
    "Command the scouts yourself. Answers are read line by line from stdin. At a terminal a bad"
    " answer is asked again; from a pipe or a file it is an error (exit 2, naming the line of"
    " stdin and what was expected). When stdin ends before the game does, the game stops with a"
    " one-line note on stderr and exit 0; --log keeps every round played. Value functions (your"
    " --theta and the value question's answers) are percentages summing to 100."
)


def configure(parser):
    sub = parser.add_subparsers(dest="scout_command", required=True, metavar="ACTION")
    play = sub.add_parser(
        "play",
        help="command the scouts: accept/reject their proposals",
        description=PLAY_DESCRIPTION,
    )
    play.add_argument("--seed", type=SEED, default=0, help="map and scout seed (default 0)")
    play.add_argument(
        "--format",
        default="explanation",
        choices=GROUPS,
        help="what the scouts show you (default explanation)",
    )
    play.add_argument(
        "--theta",
        type=theta_percentages,
        default="10,40,10,40",
        metavar="PERCENTAGES",
        help="your value function: how much you care about time, devices, explored, resources,"
        " as 4 comma-separated percentages summing to 100 (default 10,40,10,40)",
    )
    play.add_argument(
        "--question",
        choices=("none", *QUESTIONS),
        default="none",
        help="ask the study's question after every round (default none)",
    )
    play.add_argument("--participant", default="human", help="participant id in the log")
    play.add_argument("--log", type=Path, help="append every round to this JSON Lines file")
    play.add_argument("--truth", action="store_true", help="also show the true map (cheating)")

    default = AlignmentOptions.default_text  # the study's own defaults, by scale
    study = sub.add_parser("study", help="the value-alignment study on SYNTHETIC commanders")
    study.add_argument(
        "--participants",
        type=integer(MIN_PARTICIPANTS, MAX_PARTICIPANTS, why=PARTICIPANTS_WHY),
        help=f"synthetic participants per explanation format, {MIN_PARTICIPANTS} to"
        f" {MAX_PARTICIPANTS} (default {default('participants')})",
    )
    study.add_argument(
        "--commander",
        choices=(*COMMANDERS, *COMMANDER_ALIASES),
        help=f"synthetic commander (default {default('commander')}): noisy (Boltzmann-rational"
        " on the scouts' forecast"
        " plus noise set per format), bayesian (Boltzmann-rational on its own posterior over"
        " the plans' fluents given the map and the explanation's words) or cooperative (the"
        " level-2 teacher of eq. 4.5, noisy view); boltzmann is the old name of noisy",
    )
    study.add_argument(
        "--horizon",
        type=horizon_option,
        metavar="ROUNDS|end",
        help="rounds of the scouts' forward simulation (eq. 4.1), or 'end' for a receding"
        f" horizon to the game's end, the dissertation's (default {default('horizon')})",
    )
    study.add_argument(
        "--update",
        choices=UPDATES,
        help="the scouts' belief update: gradient (projected gradient, eq. 4.4 / 4.6) or"
        " posterior (the exact posterior over theta on a simplex grid from all feedback;"
        f" default {default('update')})",
    )
    study.add_argument(
        "--noise-sweep",
        type=ratio_list,
        metavar="RATIOS",
        help="also run the noisy commander in the proposal format at each ratio of guessed to"
        " stated perception noise (e.g. 1,2,5,10,20; the default commander's ratio is 10) and"
        " report explanation vs proposal t and p at 100%% of the game (the explanation format"
        " states every fluent, so its games are played once)",
    )
    study.add_argument(
        "--sweep-horizons",
        type=horizon_list,
        metavar="HORIZONS",
        help="forecast horizons of the noise sweep, e.g. 4,end (default: --horizon's); needs"
        " --noise-sweep",
    )
    study.add_argument(
        "--variants",
        action=argparse.BooleanOptionalAction,
        help="also play both commanders (noisy, bayesian) at both horizons (4, end) on the same"
        " participants and report L2 at 100%% and explanation vs proposal for each (default:"
        f" {default('variants')})",
    )
    study.add_argument(
        "--posterior-games",
        type=integer(0, MAX_PARTICIPANTS),
        metavar="N",
        help="games per format whose NUTS posterior over theta is compared with thetabar"
        f" (default {default('posterior_games')}; at most --participants; 0: none, the exact"
        " grid posterior of every game is compared all the same)",
    )
    study.add_argument(
        "--log", type=Path, help="also copy every round (the run's games.jsonl) here"
    )
    study.add_argument("--json", action="store_true", help="print results.json")
    add_run_options(study)

    analyze = sub.add_parser("analyze", help="figure 4.6 and t-tests from a JSON Lines log")
    analyze.add_argument("log", type=Path, help="game log from `scout play --log` or `study --log`")
    analyze.add_argument("--json", action="store_true", help="print the results as JSON")
    analyze.add_argument(
        "--posterior",
        action="store_true",
        help="also sample the NUTS posterior over theta of every game whose log has forecasts"
        " (`scout play` logs do)",
    )
    analyze.add_argument(
        "--seed", type=SEED, default=0, help="seed of the NUTS chains of --posterior (default 0)"
    )

    figure = sub.add_parser(
        "figure",
        help="draw a study run's noise sweep: the explanation effect by noise ratio and horizon",
        description="Read the results of finished `howwhy scout study --noise-sweep ...` runs"
        " and draw the explanation effect (explanation - proposal L2 at 100%% of the game, with"
        " its 95%% CI over participants, and t) against the noisy commander's noise ratio, one"
        " curve per forecast horizon; the rows are printed too. Runs with different seeds (other"
        " participants) are pooled, each run's own effect drawn as dots.",
    )
    figure.add_argument(
        "folders",
        type=Path,
        nargs="+",
        metavar="RUN",
        help="the study's run folder (its --out); several: runs with different --seed",
    )
    figure.add_argument("--png", type=Path, required=True, help="write the figure here")

    show = sub.add_parser("map", help="print a seeded map as the scouts see it and as it is")
    show.add_argument("--seed", type=SEED, default=0, help="map seed (default 0)")
    show.add_argument("--png", type=Path, help="also draw it into this PNG file")


def run(args) -> int:
    commands = {"play": _play, "study": _study, "analyze": _analyze, "figure": _figure}
    return {**commands, "map": _map}[args.scout_command](args)


def parse_percentages(text: str, what: str = "estimate") -> list[float]:
    """4 comma-separated non-negative percentages summing to 100 (within ``PERCENT_TOLERANCE``)
    as fractions (each divided by 100); otherwise a ValueError saying what was expected."""
    expected = f"{what} {text!r}: need 4 comma-separated percentages summing to 100"
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise ValueError(f"{expected}, got something that is not a number") from None
    if len(values) != 4:
        raise ValueError(f"{expected}, got {len(values)} number{'s' * (len(values) != 1)}")
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"{expected}, got a non-finite one")
    if any(v < 0 for v in values):
        raise ValueError(f"{expected}, got a negative one")
    if abs(sum(values) - 100) > PERCENT_TOLERANCE:
        hint = ""
        if abs(sum(values) - 1) < 0.01:  # fractions summing to 1, the old --theta convention
            hint = f" (percentages, not fractions: {','.join(f'{100 * v:g}' for v in values)})"
        raise ValueError(f"{expected}, got a sum of {sum(values):g}{hint}")
    return [v / 100 for v in values]


def horizon_option(text: str):
    """--horizon: a positive whole number of rounds, or "end"."""
    if text == "end":
        return text
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of rounds or 'end'") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} rounds: need at least 1 (or 'end')")
    return value


def horizon_list(text: str) -> list:
    """--sweep-horizons: comma-separated horizons (``horizon_option`` each), no repeats."""
    values = [horizon_option(part.strip()) for part in text.split(",")]
    if len(set(values)) != len(values):
        raise argparse.ArgumentTypeError(f"{text!r}: a horizon is repeated")
    return values


def ratio_list(text: str) -> list[float]:
    """--noise-sweep: comma-separated positive finite ratios."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: need comma-separated numbers") from None
    if not values or any(not math.isfinite(v) or v <= 0 for v in values):
        raise argparse.ArgumentTypeError(f"{text!r}: every ratio must be a positive number")
    return values


def theta_percentages(text: str):
    """--theta: percentages (``parse_percentages``) rescaled onto the simplex, as fractions."""
    # the scout sim (numpy): 0.4 s; `howwhy --help` imports this module
    import numpy as np

    from howwhy.sims.scout.world import check_value_function

    try:
        values = np.array(parse_percentages(text, "value function"))
        return check_value_function(values / values.sum(), f"value function {text!r}")
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


class TerminalCommander:
    """A person at the terminal: prompts on stdout, answers read line by line from stdin.

    ``interactive`` (default: whether stdin is a terminal) asks again after a bad answer;
    otherwise a bad answer raises BadAnswer naming its line. The end of stdin raises GameOver.
    """

    def __init__(
        self,
        theta_star,
        question: str | None,
        truth: bool,
        stdin=None,
        stdout=None,
        interactive: bool | None = None,
    ):
        self.theta_star = theta_star
        self.question = question
        self.truth = truth
        self.stdin = stdin or sys.stdin
        self.out = stdout or sys.stdout
        if interactive is None:
            isatty = getattr(self.stdin, "isatty", None)
            interactive = bool(isatty and isatty())
        self.interactive = interactive
        self.lines = 0  # lines of stdin read so far

    def _ask(self, prompt: str, parse):
        """Ask until ``parse`` accepts the line (a terminal) or once (a pipe or file)."""
        while True:
            print(prompt, end=" ", file=self.out, flush=True)
            line = self.stdin.readline()
            if not line:
                raise GameOver(self.lines)
            self.lines += 1
            try:
                return parse(line.strip())
            except ValueError as error:
                if not self.interactive:
                    print(file=self.out)
                    raise BadAnswer(f"stdin line {self.lines}: {error}") from None
                print(f"  {error}", file=self.out)

    def feedback(self, view) -> list[int]:
        # the explanation model (JAX) 1.4 s, the game 2 s (see _play)
        from howwhy.models.explanation import render
        from howwhy.sims.scout.names import SUBGOALS
        from howwhy.sims.scout.render import LEGEND, ascii_map

        state = view.state
        print(f"\n=== round {view.round} ===", file=self.out)
        print(ascii_map(state, truth=self.truth), file=self.out)
        print(LEGEND, file=self.out)
        weights = _percent_text(self.theta_star)
        print(
            f"your value function: {weights}   score {state.score(self.theta_star):.1f}",
            file=self.out,
        )
        lines = [f"Scout {i + 1} proposes: {SUBGOALS[g]}" for i, g in enumerate(view.proposal)]
        if view.explanations:  # the terminal's map has no marks: say where each square is
            lines = [render(e) + _square_note(e.proposal) for e in view.explanations]
        for line in lines:
            print("  " + line, file=self.out)
        k = len(view.proposal)
        return self._ask(
            f"accept or reject each proposal ({k} letters y/n, e.g. {'y' * k}):",
            lambda s: _parse_feedback(s, k),
        )

    def satisfaction(self, view) -> int:
        return self._ask("how satisfied are you with the explanation (1-5)?", _parse_score)

    def answer(self, view, executed) -> dict | None:
        if self.question == "value":
            value = self._ask(
                "your estimate of the scouts' value function (time,devices,explored,resources"
                " in %, sum 100):",
                parse_percentages,
            )
            return {"value": value}
        from howwhy.sims.scout.names import SUBGOALS  # the sim: 0.4 s (see theta_percentages)

        k = len(executed)
        keys = ", ".join(f"{key} {name}" for key, name in zip(SUBGOAL_KEYS, SUBGOALS, strict=True))
        predicted = self._ask(
            f"predict each scout's next sub-goal ({k} letters: {keys}):",
            lambda s: _parse_subgoals(s, k),
        )
        return {"behavior": predicted}


class GameOver(Exception):
    """The person stopped answering (end of stdin); the argument is the lines read."""


class BadAnswer(Exception):
    """An answer that a non-interactive stdin cannot correct: names the line and the need."""


def _square_note(place) -> str:
    """Where a proposal's square lies (the terminal's map has no marks): " (square 2: row 12,
    column 5, from 0 at the top left)", or "" when the proposal marks no square."""
    if place.target is None:
        return ""
    row, col = place.target
    return f" (square {place.scout}: row {row}, column {col}, from 0 at the top left)"


def _percent_text(theta) -> str:
    from howwhy.sims.scout.names import FLUENTS  # the sim: 0.4 s (see theta_percentages)

    return ", ".join(f"{f} {100 * w:.0f}%" for f, w in zip(FLUENTS, theta, strict=True))


def _parse_feedback(text: str, k: int) -> list[int]:
    letters = text.replace(" ", "").lower()
    if len(letters) != k or any(c not in "yn" for c in letters):
        raise ValueError(f"answer {text!r}: need {k} letters, each y or n")
    return [int(c == "y") for c in letters]


def _parse_score(text: str) -> int:
    if text not in ("1", "2", "3", "4", "5"):
        raise ValueError(f"score {text!r}: need a whole number from 1 to 5")
    return int(text)


def _parse_subgoals(text: str, k: int) -> list[str]:
    from howwhy.sims.scout.names import SUBGOALS  # the sim: 0.4 s (see theta_percentages)

    letters = text.replace(" ", "").lower()
    if len(letters) != k or any(c not in SUBGOAL_KEYS for c in letters):
        raise ValueError(f"prediction {text!r}: need {k} letters from {', '.join(SUBGOAL_KEYS)}")
    return [SUBGOALS[SUBGOAL_KEYS.index(c)] for c in letters]


def _play(args) -> int:
    # the game (JAX, numpyro): 2 s, the seed rule (numpy) 0.13 s; `howwhy --help` imports
    # this module
    from howwhy.studies.run.seeds import derive_seed
    from howwhy.studies.scout.game import play_game

    theta = args.theta  # fractions on the simplex (theta_percentages)
    question = None if args.question == "none" else args.question
    commander = TerminalCommander(theta, question, args.truth)
    log_text = ""
    if args.log:
        try:
            log_text = args.log.read_text(encoding="utf-8") if args.log.exists() else ""
            atomic.write_text(args.log, log_text)  # fail now, not after the first round
        except OSError as error:
            raise UsageError(f"--log {args.log}: cannot write ({error.strerror})") from None
        except UnicodeDecodeError:
            raise UsageError(f"--log {args.log}: cannot append to it (not UTF-8 text)") from None
    played = []

    def on_round(record, state):
        nonlocal log_text
        played.append(record)
        if args.log:  # the log grows by one line per round, rewritten whole (never half)
            log_text += atomic.json_text(record, indent=None) + "\n"
            atomic.write_text(args.log, log_text)
        print(
            f"scouts now pursue: {', '.join(record['executed'])}; score {record['score']:.1f}",
            file=commander.out,
        )

    def kept() -> str:
        rounds = f"{len(played)} round{'s' * (len(played) != 1)}"
        return f"the game stopped after {rounds}" + (
            f", kept in {args.log}" if args.log else " (no --log, so not kept)"
        )

    try:
        play_game(
            commander,
            args.format,
            theta,
            map_seed=args.seed,  # the map of `howwhy scout map --seed`
            team_seed=derive_seed(args.seed, "scouts"),
            participant=args.participant,
            question=question,
            synthetic=False,
            on_round=on_round,
            include_forecast=True,
        )
    except GameOver as stop:
        print(file=commander.out)
        print(
            f"howwhy scout play: stdin ended after line {stop.args[0]} in round"
            f" {len(played) + 1}: {kept()}",
            file=sys.stderr,
        )
        return 0
    except BadAnswer as error:
        raise UsageError(f"{error} ({kept()})") from None
    final = played[-1]
    print(
        f"\ngame over after {final['round']} rounds: score {final['score']:.1f}; the scouts"
        f" believed your value function is {_percent_text(final['theta_bar'])}",
        file=commander.out,
    )
    return 0


def _study(args) -> int:
    """The registered study scout-alignment in a run folder; prints its results.json."""
    # the registry (dataclasses, inspect): 8 ms of `howwhy --help`'s 60
    from howwhy.studies.run.registry import all_studies

    study = all_studies()["scout-alignment"]
    if args.sweep_horizons is not None and args.noise_sweep is None:
        raise UsageError("--sweep-horizons: needs --noise-sweep (the ratios to sweep)")
    # only the options given; `AlignmentOptions` holds the defaults
    names = ("participants", "commander", "horizon", "update", "noise_sweep", "sweep_horizons",
             "posterior_games", "variants")  # fmt: skip
    chosen = {key: getattr(args, key) for key in names if getattr(args, key) is not None}
    options = run_options(args, study_options=chosen, prefix="scout-")
    run_study_command(options, [study], quiet=args.quiet, progress=args.progress)
    folder = options.out / study.name
    if args.log:
        try:
            atomic.write_text(args.log, (folder / "games.jsonl").read_text(encoding="utf-8"))
        except OSError as error:
            raise UsageError(f"--log {args.log}: cannot write ({error.strerror})") from None
    results = json.loads((folder / "results.json").read_text())
    if args.json:
        print_json(results)
    else:
        _print_analysis(results)
        _print_study_extras(results)
    return 0


def _print_study_extras(results: dict) -> None:
    """The study's posterior comparison and noise sweep, when present."""
    print(
        f"commander {results['commander']}, horizon {results['horizon']}, update"
        f" {results['update']}"
    )
    for group, row in (results.get("posterior_comparison") or {}).items():
        nuts = row["nuts_l2_posterior_mean"]
        print(
            f"L2 to theta* at game end, {group}: thetabar {row['l2_theta_bar_by_decile'][-1]:.3f},"
            f" exact posterior mean {row['l2_exact_by_decile'][-1]:.3f} ({row['games']} games);"
            f" NUTS posterior mean {'n/a' if nuts is None else f'{nuts:.3f}'}"
            f" (thetabar {row['nuts_l2_theta_bar'] or float('nan'):.3f},"
            f" {len(row['nuts_games'])} games)"
        )
    for group, spread in (results.get("forecast_spread") or {}).items():
        if spread:
            print(f"forecast spread over plans, {group}: {_spread_text(spread)}")
    for row in results.get("variants") or []:
        print(
            f"{row['commander']} commander, horizon {row['horizon']}: L2 at 100% (mean, SD)"
            f" proposal {_mean_sd(row, 'proposal')}, explanation {_mean_sd(row, 'explanation')},"
            f" ritualized {_mean_sd(row, 'ritualized')}; explanation - proposal"
            f" {_effect_text(row)}"
        )
        if row.get("forecast_spread"):
            print(f"  forecast spread over plans: {_spread_text(row['forecast_spread'])}")
    for row in results.get("noise_sweep") or []:
        print(_sweep_text(row))


def _mean_sd(row: dict, group: str) -> str:
    sd = row.get(f"sd_{group}")
    return f"{row[f'l2_{group}']:.3f} ({'n/a' if sd is None else f'{sd:.3f}'})"


def _effect_text(row: dict) -> str:
    """ "d_L2 [95% CI], d = ..., t = ..., p = ..." of a comparison row (n/a where undefined)."""
    ci = "n/a" if row.get("ci95") is None else f"{row['ci95'][0]:+.3f}, {row['ci95'][1]:+.3f}"
    d = "n/a" if row.get("d") is None else f"{row['d']:+.2f}"
    return f"{row['difference']:+.3f} [95% CI {ci}], d = {d}, {_t_and_p(row)}"


def _sweep_text(row: dict) -> str:
    return (
        f"noise sweep, horizon {row['horizon']}, ratio {row['ratio']:g}: L2 at 100% proposal"
        f" {_mean_sd(row, 'proposal')}, explanation {_mean_sd(row, 'explanation')};"
        f" explanation - proposal {_effect_text(row)}"
    )


def _spread_text(spread: dict) -> str:
    """Plan-to-plan SD per fluent and the correlations between fluents (``forecast_spread``)."""
    sd = ", ".join(f"{name} {value:.3f}" for name, value in spread["sd"].items())
    r = ", ".join(
        f"{pair} {'n/a' if value is None else f'{value:+.2f}'}"
        for pair, value in spread["r"].items()
    )
    return f"SD {sd}; r {r} ({spread['rounds']} rounds)"


def _t_and_p(row: dict) -> str:
    """ "t = ..., p = ..." of a t-test row, n/a where the test was degenerate (null)."""
    t = "n/a" if row["t"] is None else f"{row['t']:.2f}"
    p = "n/a" if row["p"] is None else f"{row['p']:.3f}"
    return f"t = {t}, p = {p}"


def _figure(args) -> int:
    """`scout figure RUN... --png PATH`: the noise sweep of finished study runs, drawn."""
    # pyplot 0.55 s, the figures (JAX) 1.6 s; `howwhy --help` imports this module
    from howwhy.studies.scout.figures import plot_noise_effect, pool_sweeps

    sweeps, seeds, sizes = [], {}, set()
    for folder in args.folders:
        results, seed = _sweep_results(folder)
        if seed in seeds:
            raise UsageError(
                f"{folder} and {seeds[seed]} are runs of the same seed {seed}: the same"
                " participants would count twice"
            )
        seeds[seed] = folder
        sizes.add(results.get("participants_per_format"))
        sweeps.append(results["noise_sweep"])
        for row in results["noise_sweep"]:
            print(f"seed {seed}: {_sweep_text(row)}")
    rows = sweeps[0]
    if len(sweeps) > 1:
        rows = pool_sweeps(sweeps)
        for row in rows:
            print(f"pooled over {row['runs']} runs: {_sweep_text(row)}")
    n = "/".join(str(size) for size in sorted(sizes, key=str))
    title = f"SYNTHETIC commanders: noisy commander, {n} participants per format"
    if len(sweeps) > 1:
        title += f" and seed, seeds {', '.join(str(seed) for seed in seeds)} pooled"
    save_figure(
        plot_noise_effect(rows, title, sweeps if len(sweeps) > 1 else ()), args.png, "--png"
    )
    return 0


def _sweep_results(folder: Path) -> tuple[dict, object]:
    """A study run's results with a noise sweep, and its seed; UsageError otherwise."""
    path = folder / "scout-alignment" / "results.json"
    try:
        results = json.loads(path.read_text(encoding="utf-8"))
        seed = json.loads((folder / "config.json").read_text(encoding="utf-8"))["options"]["seed"]
    except OSError as error:
        raise UsageError(f"{error.filename}: cannot read ({error.strerror})") from None
    except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError):
        raise UsageError(f"{folder}: not a study run folder (no readable results)") from None
    rows = results.get("noise_sweep") if isinstance(results, dict) else None
    if not rows:
        raise UsageError(f"{path}: no noise sweep in this run (run `scout study --noise-sweep`)")
    if not all(isinstance(row, dict) and "difference" in row for row in rows):
        raise UsageError(f"{path}: its noise sweep has no effect sizes; rerun it with --resume")
    return results, seed


def _analyze(args) -> int:
    # the analysis (scipy.stats, JAX): 1 s; `howwhy --help` imports this module
    from howwhy.studies.scout.analysis import analyze, read_log, summary_json

    try:
        records = read_log(args.log)
        analysis = analyze(records)
    except OSError as error:
        raise UsageError(f"{args.log}: cannot read ({error.strerror})") from None
    except ValueError as error:
        raise UsageError(str(error)) from None
    payload = summary_json(analysis)
    posteriors = _posteriors(records, args.seed) if args.posterior else None
    if args.json:
        if posteriors is not None:
            payload["posterior"] = posteriors
        print_json(payload)
        return 0
    _print_analysis(payload)
    for participant, result in (posteriors or {}).items():
        print(
            f"NUTS posterior over theta, {participant}: mean "
            + ", ".join(f"{w:.3f}" for w in result["posterior_mean"])
            + f" (L2 to theta* {result['l2_posterior_mean_to_theta_star']:.3f}; thetabar's "
            f"{result['l2_theta_bar_to_theta_star']:.3f}; max R-hat {result['max_rhat']:.3f})"
        )
    return 0


def _posteriors(records, seed: int) -> dict:
    """NUTS posterior over theta per game that logged its forecasts (own chains per game)."""
    # the posterior (numpyro): 2 s (see _analyze)
    from howwhy.studies.run.seeds import derive_seed
    from howwhy.studies.scout.analysis import split_games
    from howwhy.studies.scout.posterior import value_posterior, value_posterior_inputs

    results = {}
    for participant, game in split_games(records).items():
        try:
            value_posterior_inputs(game)
        except ValueError:
            continue  # no proposal with a forecast in this game
        stream = derive_seed(seed, "scout-analyze", "nuts", participant)
        results[participant], _, _ = value_posterior(game, stream)
    return results


def _print_analysis(payload: dict) -> None:
    """Figure 4.6's table, the t-tests and the other measures of a results payload."""
    label = {"synthetic": "SYNTHETIC commanders", "human": "human participants"}.get(
        payload["data"], "logged games"
    )
    print(f"L2(thetabar, theta*) by percent of game ({label})")
    print("format        n  " + " ".join(f"{d:>6d}%" for d in DECILES))
    for group, means in payload["l2"].items():
        print(f"{group:12s} {payload['n'][group]:2d}  " + " ".join(f"{m:7.3f}" for m in means))
    notes = []
    for name, tests in payload["ttests"].items():
        cells = " ".join("    n/a" if t["t"] is None else f"{t['t']:7.2f}" for t in tests)
        print(f"t {name:25s} {cells}")
        cells = " ".join("    n/a" if t["p"] is None else f"{t['p']:7.3f}" for t in tests)
        print(f"p {name:25s} {cells}")
        for note in dict.fromkeys(t["note"] for t in tests if "note" in t):
            notes.append(f"{name} n/a: {note}")
    anova = payload.get("anova_final_l2")
    if anova and anova["F"] is not None:
        p = "n/a" if anova["p"] is None else f"{anova['p']:.3f}"
        print(f"ANOVA of L2 at game end: F = {anova['F']:.3f}, p = {p}")
    elif anova:
        notes.append(f"ANOVA of L2 at game end n/a: {anova.get('note', 'F is undefined')}")
    for key in ("score", "value_error", "behavior_accuracy", "satisfaction"):
        values = ", ".join(
            f"{g} {'n/a' if v is None else f'{v:.3f}'}" for g, v in payload[key].items()
        )
        print(f"{key}: {values}")
    notes += [
        f"{key} {note.replace('null for', 'n/a for', 1)}"
        for key, note in payload.get("notes", {}).items()
    ]
    for note in notes:
        print(f"note: {note}")


def _map(args) -> int:
    # the sim: 0.3-0.4 s, pyplot (only with --png) 0.3 s more; `howwhy --help` imports this module
    from howwhy.sims.scout import GameConfig, new_game
    from howwhy.sims.scout.render import LEGEND, ascii_map, plot_map

    state = new_game(GameConfig(), args.seed)
    print(ascii_map(state, truth=True))
    print(LEGEND)
    if args.png:
        save_figure(plot_map(state, f"map seed {args.seed}"), args.png, "--png")
    return 0
