"""`howwhy scout`: play the robot scout game, run the value-alignment study, analyse logs."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from howwhy.studies.cli import UsageError, add_run_options, run_options, run_study_command
from howwhy.studies.scout.names import COMMANDERS, DECILES, GROUPS, QUESTIONS

HELP = "chapter 4: the robot scout game, value alignment and explanations"
DESCRIPTION = (
    HELP + "\n\n  howwhy scout play      command the scouts yourself in the terminal (reads stdin)"
    "\n  howwhy scout study     the 3-format study on SYNTHETIC commanders (figure 4.6)"
    "\n  howwhy scout analyze   the study's analysis of any JSON Lines game log"
    "\n  howwhy scout map       print (and draw) a seeded map"
)
# The key a person types for each sub-goal of ``howwhy.sims.scout.names.SUBGOALS``, in order.
SUBGOAL_KEYS = "dver"


def configure(parser):
    sub = parser.add_subparsers(dest="scout_command", required=True, metavar="ACTION")
    play = sub.add_parser("play", help="command the scouts: accept/reject their proposals")
    play.add_argument("--seed", type=int, default=0, help="map and scout seed (default 0)")
    play.add_argument(
        "--format",
        default="explanation",
        choices=GROUPS,
        help="what the scouts show you (default explanation)",
    )
    play.add_argument(
        "--theta",
        default="0.1,0.4,0.1,0.4",
        help="your value function: weights of time, devices, explored, resources"
        " (comma-separated, sum 1; default 0.1,0.4,0.1,0.4)",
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

    study = sub.add_parser("study", help="the value-alignment study on SYNTHETIC commanders")
    study.add_argument(
        "--participants",
        type=int,
        default=35,
        help="synthetic participants per explanation format (default 35)",
    )
    study.add_argument(
        "--commander",
        choices=COMMANDERS,
        default="boltzmann",
        help="synthetic commander: Boltzmann-rational (default) or the "
        "cooperative level-2 teacher of eq. 4.5",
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
        "--seed", type=int, default=0, help="seed of the NUTS chains of --posterior (default 0)"
    )

    show = sub.add_parser("map", help="print a seeded map as the scouts see it and as it is")
    show.add_argument("--seed", type=int, default=0, help="map seed (default 0)")
    show.add_argument("--png", type=Path, help="also draw it into this PNG file")


def run(args) -> int:
    return {"play": _play, "study": _study, "analyze": _analyze, "map": _map}[args.scout_command](
        args
    )


def parse_theta(text: str, source: str = "--theta"):
    import numpy as np

    from howwhy.sims.scout.world import check_value_function

    try:
        values = np.array([float(v) for v in text.split(",")])
    except ValueError:
        raise UsageError(f"{source} {text!r}: expected 4 comma-separated numbers") from None
    try:
        return check_value_function(values, f"{source} {text!r}")
    except ValueError as error:
        raise UsageError(str(error)) from None


class TerminalCommander:
    """A person at the terminal: prompts on stdout, answers read line by line from stdin."""

    def __init__(self, theta_star, question: str | None, truth: bool, stdin=None, stdout=None):
        self.theta_star = theta_star
        self.question = question
        self.truth = truth
        self.stdin = stdin or sys.stdin
        self.out = stdout or sys.stdout

    def _ask(self, prompt: str, parse):
        """Ask until ``parse`` accepts the line; EOF ends the game (GameOver)."""
        while True:
            print(prompt, end=" ", file=self.out, flush=True)
            line = self.stdin.readline()
            if not line:
                raise GameOver("stdin ended")
            try:
                return parse(line.strip())
            except ValueError as error:
                print(f"  {error}", file=self.out)

    def feedback(self, view) -> list[int]:
        from howwhy.sims.scout.names import FLUENTS, SUBGOALS
        from howwhy.sims.scout.render import LEGEND, ascii_map

        state = view.state
        print(f"\n=== round {view.round} ===", file=self.out)
        print(ascii_map(state, truth=self.truth), file=self.out)
        print(LEGEND, file=self.out)
        weights = ", ".join(f"{f} {w:.2f}" for f, w in zip(FLUENTS, self.theta_star, strict=True))
        print(
            f"your value function: {weights}   score {state.score(self.theta_star):.1f}",
            file=self.out,
        )
        lines = view.explanations or [
            f"Scout {i + 1} proposes: {SUBGOALS[g]}" for i, g in enumerate(view.proposal)
        ]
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
                _parse_percentages,
            )
            return {"value": value}
        from howwhy.sims.scout.names import SUBGOALS

        k = len(executed)
        keys = ", ".join(f"{key} {name}" for key, name in zip(SUBGOAL_KEYS, SUBGOALS, strict=True))
        predicted = self._ask(
            f"predict each scout's next sub-goal ({k} letters: {keys}):",
            lambda s: _parse_subgoals(s, k),
        )
        return {"behavior": predicted}


class GameOver(Exception):
    """The person stopped answering (end of stdin)."""


def _parse_feedback(text: str, k: int) -> list[int]:
    letters = text.replace(" ", "").lower()
    if len(letters) != k or any(c not in "yn" for c in letters):
        raise ValueError(f"answer {text!r}: need {k} letters, each y or n")
    return [int(c == "y") for c in letters]


def _parse_score(text: str) -> int:
    if text not in ("1", "2", "3", "4", "5"):
        raise ValueError(f"score {text!r}: need a whole number from 1 to 5")
    return int(text)


def _parse_percentages(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise ValueError(f"estimate {text!r}: need 4 comma-separated numbers") from None
    if len(values) != 4 or any(v < 0 for v in values) or abs(sum(values) - 100) > 1:
        raise ValueError(f"estimate {text!r}: need 4 non-negative percentages summing to 100")
    return [v / 100 for v in values]


def _parse_subgoals(text: str, k: int) -> list[str]:
    from howwhy.sims.scout.names import SUBGOALS

    letters = text.replace(" ", "").lower()
    if len(letters) != k or any(c not in SUBGOAL_KEYS for c in letters):
        raise ValueError(f"prediction {text!r}: need {k} letters from {', '.join(SUBGOAL_KEYS)}")
    return [SUBGOALS[SUBGOAL_KEYS.index(c)] for c in letters]


def _play(args) -> int:
    from howwhy.studies.run import atomic
    from howwhy.studies.run.seeds import derive_seed
    from howwhy.studies.scout.game import play_game

    theta = parse_theta(args.theta)
    question = None if args.question == "none" else args.question
    commander = TerminalCommander(theta, question, args.truth)
    log_text = ""
    if args.log:
        try:
            log_text = args.log.read_text(encoding="utf-8") if args.log.exists() else ""
            atomic.write_text(args.log, log_text)  # fail now, not after the first round
        except OSError as error:
            raise UsageError(f"--log {args.log}: cannot write ({error.strerror})") from None

    def on_round(record, state):
        nonlocal log_text
        if args.log:  # the log grows by one line per round, rewritten whole (never half)
            log_text += json.dumps(record) + "\n"
            atomic.write_text(args.log, log_text)
        print(
            f"scouts now pursue: {', '.join(record['executed'])}; score {record['score']:.1f}",
            file=commander.out,
        )

    records = []
    try:
        records = play_game(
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
    except GameOver:
        print("\ngame stopped: no more answers on stdin", file=commander.out)
    if records:
        final = records[-1]
        print(
            f"\ngame over after {final['round']} rounds: score {final['score']:.1f}; the scouts"
            f" believed your value function is "
            + ", ".join(f"{w:.2f}" for w in final["theta_bar"]),
            file=commander.out,
        )
    return 0


def _study(args) -> int:
    """The registered study scout-alignment in a run folder; prints its results.json."""
    from howwhy.studies.run import atomic
    from howwhy.studies.run.registry import all_studies

    if args.participants < 2:
        raise UsageError(f"--participants must be at least 2, got {args.participants}")
    study = all_studies()["scout-alignment"]
    options = run_options(
        args,
        study_options={"participants": args.participants, "commander": args.commander},
        prefix="scout-",
    )
    run_study_command(options, [study], quiet=args.quiet)
    folder = options.out / study.name
    if args.log:
        try:
            atomic.write_text(args.log, (folder / "games.jsonl").read_text(encoding="utf-8"))
        except OSError as error:
            raise UsageError(f"--log {args.log}: cannot write ({error.strerror})") from None
    results = json.loads((folder / "results.json").read_text())
    if args.json:
        print(json.dumps(results))
    else:
        _print_analysis(results)
    return 0


def _analyze(args) -> int:
    from howwhy.studies.scout.analysis import analyze, read_log, summary_json

    if args.seed < 0:
        raise UsageError(f"--seed must be a non-negative integer, got {args.seed}")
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
        print(json.dumps(payload))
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
    synthetic = payload["data"] == "synthetic"
    label = "SYNTHETIC commanders" if synthetic else "logged games"
    print(f"L2(thetabar, theta*) by percent of game ({label})")
    print("format        n  " + " ".join(f"{d:>6d}%" for d in DECILES))
    for group, means in payload["l2"].items():
        print(f"{group:12s} {payload['n'][group]:2d}  " + " ".join(f"{m:7.3f}" for m in means))
    for name, tests in payload["ttests"].items():
        cells = " ".join("    n/a" if t["t"] is None else f"{t['t']:7.2f}" for t in tests)
        print(f"t {name:25s} {cells}")
        cells = " ".join("    n/a" if t["p"] is None else f"{t['p']:7.3f}" for t in tests)
        print(f"p {name:25s} {cells}")
    for key in ("score", "value_error", "behavior_accuracy", "satisfaction"):
        values = ", ".join(
            f"{g} {'n/a' if v is None else f'{v:.3f}'}" for g, v in payload[key].items()
        )
        print(f"{key}: {values}")


def _map(args) -> int:
    from howwhy.sims.scout import GameConfig, new_game
    from howwhy.sims.scout.render import LEGEND, ascii_map, plot_map
    from howwhy.studies.run import atomic

    state = new_game(GameConfig(), args.seed)
    print(ascii_map(state, truth=True))
    print(LEGEND)
    if args.png:
        import matplotlib.pyplot as plt

        fig = plot_map(state, f"map seed {args.seed}")
        try:
            atomic.write_figure(args.png, fig)
        except OSError as error:
            raise UsageError(f"--png {args.png}: cannot write ({error.strerror})") from None
        finally:
            plt.close(fig)
    return 0
