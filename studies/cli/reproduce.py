"""`howwhy reproduce`: run every registered study into a run folder with report.html."""

from __future__ import annotations

from howwhy.studies.cli import (
    UsageError,
    add_run_options,
    print_json,
    run_options,
    run_study_command,
)
from howwhy.studies.run.summary import run_summary

JSON_HELP = (
    "print a summary of what was written on stdout: {run_folder, config, report, studies: "
    "{NAME: {folder, results, manifest, headline, files: [...]}}} (progress and headlines stay "
    "on stderr)"
)

HELP = "run every registered study (or --only some) and write a run folder with report.html"
DESCRIPTION = (
    HELP
    + "\n\nThe run folder holds config.json, one subfolder per study (results.json, CSV tables,"
    "\nPNG figures, arviz NetCDF posteriors) and report.html. Finished units are written"
    "\natomically; `--resume DIR` continues an interrupted run without redoing them."
    "\n\n--executor ray without --address starts a Ray here that registers and listens on"
    "\n127.0.0.1 only, stopped at the end. --address HOST:PORT joins a cluster: the driver"
    "\nnames itself 127.0.0.1 for a loopback address (HOWWHY_RAY_NODE_IP overrides), and an"
    "\naddress that does not answer within HOWWHY_RAY_CONNECT_TIMEOUT seconds (default 30)"
    "\nis refused (exit 2)."
)


def configure(parser):
    add_run_options(parser)
    parser.add_argument(
        "--only",
        metavar="NAMES",
        help="comma-separated study names to run (default: all; see --list)",
    )
    parser.add_argument("--list", action="store_true", help="list the registered studies and exit")
    parser.add_argument("--json", action="store_true", help=JSON_HELP)


def run(args) -> int:
    # the registry (dataclasses, inspect): 8 ms of `howwhy --help`'s 60, which imports this module
    from howwhy.studies.run.registry import all_studies, select_studies

    if args.list:
        for name, study in all_studies().items():
            tag = " [synthetic data]" if study.synthetic else ""
            print(f"{name:32s} {study.chapter}: {study.title}{tag}")
        return 0
    if args.only is not None:
        args.only_names = [n.strip() for n in args.only.split(",") if n.strip()]
        if not args.only_names:
            raise UsageError(f"--only {args.only!r} names no study (see --list)")
    options = run_options(args)
    try:
        studies = select_studies(options.only)
    except ValueError as error:
        raise UsageError(f"--only: {error}") from None
    results = run_study_command(options, studies, quiet=args.quiet, progress=args.progress)
    if args.json:
        print_json(run_summary(options.out, results), indent=2)
    return 0
