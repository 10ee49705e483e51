"""`howwhy participants export`: the study server's database as the analyses' input files."""

from __future__ import annotations

import sys
from pathlib import Path

from howwhy.studies.cli import UsageError

HELP = "export the study server's data (OpenLock attempts or action log, trust responses)"
DESCRIPTION = (
    HELP + "\n\n  howwhy participants export --data study-data --study openlock --out attempts.csv"
    "\n  howwhy openlock analyze attempts.csv --json"
)
STUDIES = ("openlock", "trust")


def configure(parser):
    commands = parser.add_subparsers(dest="participants_command", metavar="COMMAND", required=True)
    export = commands.add_parser(
        "export",
        help="write one study's data in the format its analysis reads",
        description=(
            "openlock, --format csv (default): one row per participant and finished room, in "
            "the columns of `howwhy openlock study`'s attempts.csv (ablation 'human', agent the "
            "participant ID), participants who finished every room only unless "
            "--include-unfinished. openlock, --format jsonl: one JSON line per acknowledged "
            "action {participant, seq, action, condition, schema, room, attempt, time}. trust: "
            "the responses CSV `howwhy bottle analyze` reads; participants who failed the "
            "recognition check are left out unless --include-excluded (then marked in the "
            "'excluded' column)."
        ),
    )
    export.add_argument("--data", type=Path, required=True, metavar="DIR", help="`serve --data`")
    export.add_argument("--study", choices=STUDIES, required=True, help="which study")
    export.add_argument("--out", type=Path, required=True, help="file to write")
    export.add_argument(
        "--format", choices=("csv", "jsonl"), default="csv", help="csv (default) or jsonl"
    )
    export.add_argument(
        "--include-unfinished",
        action="store_true",
        help="openlock csv: also the finished rooms of participants who did not finish",
    )
    export.add_argument(
        "--include-excluded",
        action="store_true",
        help="trust: keep participants who failed the recognition check (marked excluded)",
    )


def run(args) -> int:
    from howwhy.studies.openlock.human import ATTEMPT_COLUMNS
    from howwhy.studies.participants import export
    from howwhy.studies.run import atomic

    try:
        database = export.open_database(args.data)
    except ValueError as error:
        raise UsageError(str(error)) from None
    try:
        if args.study == "openlock" and args.format == "jsonl":
            records = export.openlock_action_records(database)
            text = "".join(atomic.json_text(r, indent=None) + "\n" for r in records)
            count = f"{len(records)} actions"
        elif args.study == "openlock":
            rows = export.openlock_attempt_rows(database, args.include_unfinished)
            text = atomic.csv_text(rows, ATTEMPT_COLUMNS)
            count = f"{len(rows)} rooms of {len({r['agent'] for r in rows})} participants"
        elif args.format == "jsonl":
            raise UsageError("--format jsonl is the OpenLock action log; trust exports csv")
        else:
            rows, columns = export.trust_response_rows(database, args.include_excluded)
            text = atomic.csv_text(rows, columns)
            count = (
                f"{len(rows)} answers of {len({r['participant_id'] for r in rows})} participants"
            )
    finally:
        database.close()
    try:
        atomic.write_text(args.out, text)
    except OSError as error:
        raise UsageError(f"--out {args.out}: cannot write ({error.strerror})") from None
    print(f"{args.out}: {count}", file=sys.stderr)
    return 0
