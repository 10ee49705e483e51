"""`howwhy participants`: the study server's data (export, backup) and example study files."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

from howwhy.studies.cli import UsageError, print_json
from howwhy.studies.run import atomic

HELP = "the study server's data: export it for the analyses, back it up; example study files"
DESCRIPTION = (
    HELP + "\n\n  howwhy participants export --data study-data --study openlock --out attempts.csv"
    "\n  howwhy openlock analyze attempts.csv --json"
    "\n  howwhy participants export --data study-data --study scout --out games.jsonl"
    "\n  howwhy scout analyze games.jsonl --json"
    "\n  howwhy participants export --data study-data --study scout --bonus --study-file "
    "scout.toml --out bonus.csv"
    "\n  howwhy participants backup --data study-data --out backup.sqlite"
    "\n  howwhy participants example --out my-study"
)
STUDIES = ("openlock", "scout", "trust")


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
            "action {participant, seq, action, condition, schema, room, attempt, time}. scout "
            "(always JSON Lines): one line per round of each game, the log `howwhy scout "
            "analyze` reads, rebuilt by replaying the logged feedback through algorithm 1 "
            "(source 'human'; the last round of a game carries the end-of-game survey), "
            "participants who finished the game and survey only unless --include-unfinished; "
            "with --bonus, a CSV of each finished participant's platform ID, score and bonus "
            "under the study file's rule. trust: the responses CSV `howwhy bottle analyze` "
            "reads. Every row also has status, exclusion_reason, pilot, platform and "
            "platform_id. Left out unless asked for: pilots (--include-pilot) and excluded "
            "participants (--include-excluded; for trust, marked in an 'excluded' column); "
            "never those who declined. A participant whose logged events do not replay (a "
            "damaged database row) is left out and listed with the reason in OUT.damaged.json."
        ),
    )
    export.add_argument("--data", type=Path, required=True, metavar="DIR", help="`serve --data`")
    export.add_argument("--study", choices=STUDIES, required=True, help="which study")
    export.add_argument("--out", type=Path, required=True, help="file to write")
    export.add_argument(
        "--table",
        choices=(
            "events",
            "participants",
            "attempts",
            "actions",
            "games",
            "rounds",
            "responses",
            "bonus",
        ),  # fmt: skip
        help="which table (each writes NAME.codebook.json and .md beside --out): events and "
        "participants (every study); attempts, actions (openlock); games, rounds, bonus "
        "(scout); responses (trust). Default: the study's analysis table",
    )
    export.add_argument(
        "--format",
        choices=("csv", "jsonl"),
        help="openlock: csv (the attempts table, default) or jsonl (actions); scout: jsonl "
        "only (games); trust: csv only (responses)",
    )
    export.add_argument(
        "--include-unfinished",
        action="store_true",
        help="openlock csv: also the finished rooms of participants who did not finish; scout:"
        " also the rounds of games not finished",
    )
    export.add_argument(
        "--include-excluded",
        action="store_true",
        help="keep excluded participants (trust: those who failed the recognition check, "
        "marked in an 'excluded' column; any study: those the experimenter excluded)",
    )
    export.add_argument(
        "--include-pilot", action="store_true", help="keep pilot participants (tagged pilot)"
    )
    export.add_argument(
        "--pseudonymise",
        action="store_true",
        help="write platform IDs as salted hashes (HMAC-SHA256; the salt stays in "
        "DATA/pseudonym.salt, so the same ID gives the same pseudonym in every export)",
    )
    export.add_argument(
        "--bonus",
        action="store_true",
        help="scout: write the bonus table (platform ID, score, bonus) instead of the games; "
        "needs --study-file with a [scout.bonus] rule",
    )
    export.add_argument(
        "--study-file", type=Path, metavar="FILE", help="the study file `serve --study` used"
    )
    export.add_argument(
        "--json",
        action="store_true",
        help="print a summary of what was written on stdout: {study, table, format, out, rows, "
        "participants, codebook: [json, md], damaged: {file, participants} or null} (the "
        "one-line notes stay on stderr)",
    )
    backup = commands.add_parser(
        "backup",
        help="copy the study database while the server runs (SQLite's online backup)",
        description="A consistent copy of DATA/studies.sqlite, taken page by page through "
        "SQLite's online backup API while `howwhy serve` keeps writing (it does not take the "
        "server's lock); the copy is checked (quick_check) and written atomically.",
    )
    backup.add_argument("--data", type=Path, required=True, metavar="DIR", help="`serve --data`")
    backup.add_argument("--out", type=Path, required=True, help="the copy to write (.sqlite)")
    example = commands.add_parser(
        "example",
        help="write the documented example study files (one per study) into a folder",
        description="openlock.toml, scout.toml and trust.toml with their consent and debrief "
        "Markdown, every key explained in comments; edit them, then `howwhy serve --data DIR "
        "--study DIR/openlock.toml`.",
    )
    example.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder to write")


def run(args) -> int:
    if args.participants_command == "example":
        return _example(args)
    if args.participants_command == "backup":
        return _backup(args)
    return _export(args)


def _example(args) -> int:
    # the study file (markdown_it, dataclasses): 30 ms of `howwhy --help`'s 60, which imports
    # this module
    from howwhy.studies.participants.study_file import example_folder

    source = example_folder()
    names = sorted(p.name for p in source.iterdir() if p.suffix in (".toml", ".md"))
    existing = [name for name in names if (args.out / name).exists()]
    if existing:
        raise UsageError(f"--out {args.out}: {existing[0]} is already there (nothing written)")
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        for name in names:
            shutil.copyfile(source / name, args.out / name)
    except OSError as error:
        raise UsageError(f"--out {args.out}: cannot write ({error.strerror})") from None
    print(
        f"{args.out}: {', '.join(n for n in names if n.endswith('.toml'))} and their texts",
        file=sys.stderr,
    )
    return 0


def _backup(args) -> int:
    # the database (sqlite3, asyncio): 25 ms (see _example)
    from howwhy.studies.participants.backup import BackupError, backup

    try:
        pages = backup(args.data, args.out)
    except BackupError as error:
        raise UsageError(str(error)) from None
    print(f"{args.out}: a copy of {args.data} ({pages} pages)", file=sys.stderr)
    return 0


def _export(args) -> int:
    # the export and its tables (fastapi, numba, the OpenLock sim): 0.45-0.6 s (see _example)
    from howwhy.studies.participants import export, tables

    table = _table(args)
    bonus = _bonus_rule(args) if table.name == "bonus" else None
    try:
        database = export.open_database(args.data)
    except ValueError as error:
        raise UsageError(str(error)) from None
    damaged: list[dict] = []  # participants whose log does not replay: left out, listed
    selection = export.Selection(
        include_unfinished=args.include_unfinished,
        include_excluded=args.include_excluded,
        include_pilot=args.include_pilot,
        pseudonym=export.pseudonymiser(args.data) if args.pseudonymise else None,
        damaged=damaged,
    )
    try:
        if bonus is not None:
            rows = export.scout_bonus_rows(database, bonus, selection)
        else:
            rows = table.build(database, args.study, selection)
    finally:
        database.close()
    if table.format == "jsonl":
        text = "".join(atomic.json_text(r, indent=None) + "\n" for r in rows)
    else:
        columns = list(table.column_names)
        extra = [k for r in rows[:1] for k in r if k not in columns]  # e.g. trust's "excluded"
        text = atomic.csv_text(rows, [c for c in (*columns, *extra) if not rows or c in rows[0]])
    sidecar = damaged_file(args.out)
    codebook = args.out.parent / f"{table.name}.codebook"
    try:
        atomic.write_text(args.out, text)
        atomic.write_json(codebook.with_suffix(".codebook.json"), tables.codebook(table))
        atomic.write_text(codebook.with_suffix(".codebook.md"), tables.codebook_markdown(table))
        if damaged:
            atomic.write_json(sidecar, {"study": args.study, "damaged": damaged})
        elif sidecar.exists():
            sidecar.unlink()  # from an earlier export of a database since repaired
    except OSError as error:
        raise UsageError(f"--out {args.out}: cannot write ({error.strerror})") from None
    participants = {r.get("participant", r.get("agent", r.get("participant_id"))) for r in rows}
    print(
        f"{args.out}: table {table.name}, {len(rows)} rows of {len(participants)} participants "
        f"(codebook: {codebook}.json/.md)",
        file=sys.stderr,
    )
    if damaged:
        print(
            f"{sidecar}: {len(damaged)} participants left out, their logs do not replay: "
            + "; ".join(f"{d['participant']} ({d['reason']})" for d in damaged[:3])
            + (" ..." if len(damaged) > 3 else ""),
            file=sys.stderr,
        )
    if args.json:
        print_json(
            {
                "study": args.study,
                "table": table.name,
                "format": table.format,
                "out": str(args.out),
                "rows": len(rows),
                "participants": len(participants),
                "codebook": [f"{codebook}.json", f"{codebook}.md"],
                "damaged": {"file": str(sidecar), "participants": len(damaged)}
                if damaged
                else None,
            },
            indent=2,
        )
    return 0


def _table(args):
    """The table ``--table``, ``--format`` or ``--bonus`` name (one line for a mismatch)."""
    from howwhy.studies.participants import tables  # 0.6 s (see _export)

    if args.bonus:
        if args.table not in (None, "bonus"):
            raise UsageError(f"--bonus: writes the bonus table, not --table {args.table}")
        name = "bonus"
    elif args.table is not None:
        name = args.table
        if args.format is not None:
            raise UsageError(f"--format {args.format}: give --table or --format, not both")
    else:
        formats = {"openlock": "csv", "scout": "jsonl", "trust": "csv"}
        chosen = args.format or formats[args.study]
        if (args.study, chosen) not in tables.FORMAT_TABLES:
            raise UsageError(
                f"--format {chosen}: --study {args.study} exports {formats[args.study]} only"
            )
        name = tables.FORMAT_TABLES[args.study, chosen]
    try:
        return tables.table_for(args.study, name)
    except ValueError as error:
        raise UsageError(f"--table: {error}") from None


def _bonus_rule(args):
    """The study file's bonus rule for ``--bonus`` (None without --bonus)."""
    if not args.bonus:
        return None
    if args.study != "scout":
        raise UsageError(f"--bonus: the scout study pays by score; --study {args.study} does not")
    if args.study_file is None:
        raise UsageError("--bonus: give --study-file, the study file with the [scout.bonus] rule")
    # the scout study's server module (fastapi, numpy): 0.7 s (see _example)
    from howwhy.studies.participants import study_file
    from howwhy.studies.participants.scout import CONDITIONS

    try:
        settings = study_file.load(args.study_file, {"scout": CONDITIONS})
    except study_file.StudyFileError as error:
        raise UsageError(f"--study-file: {error}") from None
    rule = settings.study("scout").bonus
    if rule is None:
        raise UsageError(f"--study-file {args.study_file}: scout.bonus: no bonus rule there")
    return rule


def damaged_file(out: Path) -> Path:
    """Where an export lists the participants it left out as damaged: OUT.damaged.json."""
    return out.with_name(out.name + ".damaged.json")
