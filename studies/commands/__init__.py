"""One module per `howwhy` subcommand.

A subcommand module defines ``HELP`` (one line), ``configure(parser)`` (adds its options; keep
imports light here so that `howwhy --help` stays fast) and ``run(args) -> int`` (the exit code).
"""


class UsageError(Exception):
    """A bad option or input file: `howwhy` prints it on one line and exits 2."""
