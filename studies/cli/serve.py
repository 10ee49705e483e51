"""`howwhy serve`: the study server for human participants (OpenLock, scout game, trust survey)."""

from __future__ import annotations

import sys
from pathlib import Path

from howwhy.studies.cli import UsageError, integer

HELP = (
    "run the study server: participants' pages and the JSON API (OpenLock, scout game, trust"
    " survey)"
)
DESCRIPTION = (
    HELP + "\n\n  howwhy serve --data study-data                 then send participants "
    "http://HOST:PORT/openlock"
    " or /scout"
    "\n\nThe database is DATA/studies.sqlite (SQLite, WAL mode): random participant IDs, "
    "conditions,\ntimestamps and answers only. Admin routes (GET /api/admin/summary) need the "
    "header\n'Authorization: Bearer TOKEN'; without --admin-token a token is generated and "
    "printed.\nFor participants outside this machine, put the server behind a TLS proxy."
)
LOOPBACK = ("127.0.0.1", "localhost", "::1")


def configure(parser):
    parser.add_argument(
        "--data", type=Path, required=True, metavar="DIR", help="folder of the study database"
    )
    parser.add_argument(
        "--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)"
    )
    parser.add_argument(
        "--port", type=integer(0, 65535), default=8000, help="port (default 8000; 0: any free)"
    )
    parser.add_argument(
        "--admin-token", help="token for the admin routes (default: generated and printed)"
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


def run(args) -> int:
    import secrets

    import uvicorn

    from howwhy.studies.participants.app import create_app
    from howwhy.studies.participants.database import SchemaError

    token = args.admin_token or secrets.token_urlsafe(24)
    try:
        app = create_app(
            args.data, admin_token=token, stimuli=args.stimuli, scout_rounds=args.scout_rounds
        )
    except SchemaError as error:
        raise UsageError(f"--data {args.data}: {error}") from None
    except (OSError, ValueError) as error:
        raise UsageError(str(error)) from None
    shown = f"[{args.host}]" if ":" in args.host else args.host
    print(f"study database: {args.data / 'studies.sqlite'}", file=sys.stderr)
    print(f"participants: http://{shown}:{args.port}/", file=sys.stderr)
    if not args.admin_token:
        print(f"admin token: {token}", file=sys.stderr)
    if args.host not in LOOPBACK:
        print(
            "warning: listening beyond this machine without TLS; put a TLS proxy in front",
            file=sys.stderr,
        )
    uvicorn.run(app, host=args.host, port=args.port, log_level="warning", access_log=False)
    return 0
