"""`howwhy serve`: the study server for human participants (OpenLock, scout game, trust survey)."""

from __future__ import annotations

import contextlib
import os
import sys
from pathlib import Path

from howwhy.studies.cli import UsageError, integer, real
from howwhy.studies.run.locks import LockHeld, exclusive_lock

HELP = (
    "run the study server: participants' pages and the JSON API (OpenLock, scout game, trust"
    " survey)"
)
DESCRIPTION = (
    HELP + "\n\n  howwhy serve --data study-data                 then send participants "
    "http://HOST:PORT/openlock or /scout"
    "\n  howwhy serve --data study-data --study study.toml"
    "\n\nThe database is DATA/studies.sqlite (SQLite, WAL mode). It stores random participant "
    "IDs; the\nrecruitment platform's IDs when the study link carries them (Prolific's "
    "PROLIFIC_PID, STUDY_ID,\nSESSION_ID; MTurk's workerId, assignmentId, hitId; or pid), so "
    "that participants can be paid\nand a returning one resumes; conditions, statuses, the "
    "server's and the browser's timestamps,\nand the answers given; no names, addresses or "
    "browser details. One server at a time uses a\n--data folder (DATA/server.lock); `howwhy "
    "participants export` and backups may read it while it\nruns. Admin routes (/api/admin/...) "
    "need the header 'Authorization: Bearer TOKEN': the token\ncomes from --admin-token-file, "
    "or $HOWWHY_ADMIN_TOKEN, or is generated and printed. For\nparticipants outside this "
    "machine, put the server behind a TLS proxy."
)
LOOPBACK = ("127.0.0.1", "localhost", "::1")
TOKEN_VARIABLE = "HOWWHY_ADMIN_TOKEN"
LOCK_FILE = "server.lock"


def configure(parser):
    parser.add_argument(
        "--data", type=Path, required=True, metavar="DIR", help="folder of the study database"
    )
    parser.add_argument(
        "--study",
        type=Path,
        metavar="FILE",
        help="a study file (TOML): which studies run, consent and debrief texts, completion "
        "codes and redirects, conditions and their targets, abandonment, pilots, the scout "
        "bonus; `howwhy participants example --out DIR` writes a documented one per study. "
        "--stimuli and --scout-rounds given beside it override its values",
    )
    parser.add_argument(
        "--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)"
    )
    parser.add_argument(
        "--port", type=integer(0, 65535), default=8000, help="port (default 8000; 0: any free)"
    )
    token = parser.add_mutually_exclusive_group()
    token.add_argument(
        "--admin-token-file",
        type=Path,
        metavar="FILE",
        help=f"read the admin token from FILE (its first line); or set ${TOKEN_VARIABLE}",
    )
    token.add_argument(
        "--admin-token",
        help="the admin token itself (visible to other users of this machine in the process "
        "list: prefer --admin-token-file or $" + TOKEN_VARIABLE + ")",
    )
    parser.add_argument(
        "--stimuli",
        type=Path,
        metavar="DIR",
        help="a `howwhy bottle stimuli` folder: opens the trust survey at /trust",
    )
    parser.add_argument(
        "--scout-rounds",
        type=integer(1, 60, "the simulated study plays 60 rounds at most"),
        metavar="N",
        help="rounds of the scout game at /scout for new participants (default 60, the "
        "simulated study's; fewer for a pilot or a test; the game still ends early when a scout "
        "reaches the destination)",
    )
    parser.add_argument(
        "--creation-limit",
        type=integer(0, 100_000),
        default=30,
        metavar="N",
        help="new participants a minute per client address, in bursts of up to N (default 30; "
        "0: no limit); past it, 429 with Retry-After",
    )
    parser.add_argument(
        "--origin",
        action="append",
        default=[],
        metavar="URL",
        help="the public origin of the pages (https://study.example.org) when the server sits "
        "behind a proxy under another name; repeat for several; default: the origin each "
        "request's Host header names. POSTs from other origins get 403",
    )
    parser.add_argument(
        "--forwarded-allow-ips",
        metavar="IPS",
        help="comma-separated addresses of reverse proxies whose X-Forwarded-For/-Proto "
        "headers are trusted (the client address of --creation-limit is then the forwarded "
        "one); default: none trusted",
    )
    parser.add_argument(
        "--root-path",
        default="",
        metavar="PATH",
        help="the sub-path a reverse proxy serves the app under (/study for "
        "https://example.org/study/openlock), when the proxy strips it before forwarding; "
        "the pages use relative links and work under any path",
    )
    parser.add_argument(
        "--busy-timeout",
        type=real(0.01, 600),
        default=10.0,
        metavar="SECONDS",
        help="how long a write waits while another program (a backup, an sqlite3 shell) holds "
        "the database's write lock, before answering 503 with Retry-After (default 10)",
    )


def _token(args) -> tuple[str, bool]:
    """The admin token and whether it was chosen by the user (else generated, then printed)."""
    import secrets  # with hashlib: 4 ms of `howwhy --help`'s 60

    if args.admin_token_file is not None:
        try:
            token = args.admin_token_file.read_text().splitlines()[0].strip()
        except (OSError, IndexError) as error:
            reason = getattr(error, "strerror", None) or "it is empty"
            raise UsageError(f"--admin-token-file {args.admin_token_file}: {reason}") from None
        if not token:
            raise UsageError(f"--admin-token-file {args.admin_token_file}: the first line is empty")
        return token, True
    if args.admin_token is not None:
        print(
            "warning: --admin-token is visible to other users in the process list; prefer "
            f"--admin-token-file or ${TOKEN_VARIABLE}",
            file=sys.stderr,
        )
        return args.admin_token, True
    if os.environ.get(TOKEN_VARIABLE):
        return os.environ[TOKEN_VARIABLE], True
    return secrets.token_urlsafe(24), False


def run(args) -> int:
    token, chosen = _token(args)
    with _one_server(args.data):
        _serve(args, token, chosen)
    return 0


@contextlib.contextmanager
def _one_server(data: Path):
    """Hold the lock that keeps a second server off ``data`` (a UsageError naming the holder);
    exports and backups do not take it."""
    lock = exclusive_lock(data / LOCK_FILE)
    try:
        data.mkdir(parents=True, exist_ok=True)
        lock.__enter__()
    except LockHeld as held:
        raise UsageError(
            f"--data {data}: another `howwhy serve` (process {held.holder}) is using this "
            "folder; stop it, or give this server a folder of its own"
        ) from None
    except OSError as error:
        raise UsageError(f"--data {data}: cannot use the folder ({error.strerror})") from None
    try:
        yield
    finally:
        lock.__exit__(None, None, None)


def _settings(args):
    """The study file's settings (None without one), with what the command line overrides
    said on stderr."""
    if args.study is None:
        return None
    # OpenLock's names (they register the gymnasium env) and the participant studies: 1 s;
    # `howwhy --help` imports this module
    from howwhy.sims.openlock.names import CONDITIONS
    from howwhy.studies.participants import study_file
    from howwhy.studies.participants.scout import CONDITIONS as SCOUT_CELLS
    from howwhy.studies.participants.trust import GROUPS

    cells = {"openlock": CONDITIONS, "scout": SCOUT_CELLS, "trust": GROUPS}
    try:
        settings = study_file.load(args.study, cells)
    except study_file.StudyFileError as error:
        raise UsageError(str(error)) from None
    trust, scout = settings.studies.get("trust"), settings.studies.get("scout")
    overrides = [
        (args.stimuli, trust, "stimuli", "--stimuli", "trust.stimuli"),
        (args.scout_rounds, scout, "rounds", "--scout-rounds", "scout.rounds"),
    ]
    for given, study, key, option, name in overrides:
        if given is None:
            continue
        if study is None:
            raise UsageError(f"{option}: the study file {args.study} runs no {name.split('.')[0]}")
        if getattr(study, key) is not None:
            print(
                f"note: {option} {given} overrides the study file's {name} = {getattr(study, key)}",
                file=sys.stderr,
            )
    return settings


def _serve(args, token: str, chosen: bool) -> None:
    # uvicorn and the study server: 0.7 s; `howwhy --help` imports this module
    import uvicorn

    from howwhy.studies.participants.app import create_app
    from howwhy.studies.participants.database import SchemaError

    settings = _settings(args)
    try:
        app = create_app(
            args.data,
            admin_token=token,
            stimuli=args.stimuli,
            scout_rounds=args.scout_rounds,
            busy_timeout=args.busy_timeout,
            creation_limit=args.creation_limit or None,
            origins=tuple(args.origin),
            settings=settings,
        )
    except SchemaError as error:
        raise UsageError(f"--data {args.data}: {error}") from None
    except (OSError, ValueError) as error:
        raise UsageError(str(error)) from None
    for warning in app.state.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    shown = f"[{args.host}]" if ":" in args.host else args.host
    print(f"study database: {args.data / 'studies.sqlite'}", file=sys.stderr)
    print(f"participants: http://{shown}:{args.port}/", file=sys.stderr)
    if not chosen:
        print(f"admin token: {token}", file=sys.stderr)
    if args.host not in LOOPBACK:
        print(
            "warning: listening beyond this machine without TLS; put a TLS proxy in front",
            file=sys.stderr,
        )
    uvicorn.run(
        app,
        host=args.host,
        port=args.port,
        log_level="warning",
        access_log=False,
        server_header=False,
        proxy_headers=args.forwarded_allow_ips is not None,
        forwarded_allow_ips=args.forwarded_allow_ips or "",
        root_path=args.root_path,
    )
