"""The ASGI application of `howwhy serve`: pages, one API router per study, the admin routes.

``create_app(data, admin_token)`` opens (or creates) ``data/studies.sqlite`` and returns a
FastAPI app. Participant pages and their scripts are static files shipped in the package
(``static/``): no CDN, since participants' browsers may not reach one.
"""

from __future__ import annotations

import asyncio
import html
import secrets
from importlib import resources
from pathlib import Path

from fastapi import FastAPI, Header, Query
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, PlainTextResponse, Response
from fastapi.staticfiles import StaticFiles

from howwhy.studies.participants import (
    errors,
    export,
    guards,
    openlock,
    scout,
    study_file,
    tables,
    trust,
)
from howwhy.studies.participants.database import DEFAULT_BUSY_TIMEOUT, Database
from howwhy.studies.participants.enrolment import ExclusionBody
from howwhy.studies.participants.errors import ApiError
from howwhy.studies.participants.status import EXCLUDED
from howwhy.studies.participants.study_file import ServerSettings
from howwhy.studies.run import atomic

DEFAULT_CREATION_LIMIT = 30  # new participants a minute per client address (burst as many)


def static_folder() -> Path:
    return Path(str(resources.files("howwhy.studies.participants") / "static"))


def _index_page(studies: dict[str, str]) -> str:
    # relative links: the app may sit under a sub-path behind a proxy
    items = "\n".join(
        f'<li><a href="{name}">{html.escape(title)}</a></li>' for name, title in studies.items()
    )
    return (
        '<!doctype html><html lang="en"><head><meta charset="utf-8"><title>howwhy studies</title>'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        '<link rel="stylesheet" href="static/style.css">'
        '<link rel="icon" href="static/favicon.svg" type="image/svg+xml"></head><body><main>'
        f"<h1>Studies open</h1><ul>{items}</ul></main></body></html>"
    )


TITLES = {
    "openlock": "OpenLock: escape the room (about 30 minutes)",
    "scout": "Command robot scouts: guide them across a map (about 30 minutes)",
    "trust": "The robot that opens medicine bottles: watch and rate (15 minutes)",
}


def create_app(
    data: str | Path,
    admin_token: str | None = None,
    stimuli: str | Path | None = None,
    seed: int | None = None,
    scout_rounds: int | None = None,
    busy_timeout: float = DEFAULT_BUSY_TIMEOUT,
    creation_limit: int | None = DEFAULT_CREATION_LIMIT,
    origins: tuple[str, ...] = (),
    settings: ServerSettings | None = None,
) -> FastAPI:
    """The study server on the database in ``data``.

    ``settings``: a study file's (``study_file.load``); without one, OpenLock and the scout
    game run with the built-in texts, and ``stimuli`` (a `howwhy bottle stimuli` folder) opens
    the trust survey. ``stimuli`` and ``scout_rounds`` given beside a study file override its
    values. ``seed`` makes assignments reproducible (tests); ``scout_rounds`` caps the scout
    game's rounds of new participants (default the simulated study's 60: a shorter game is for
    tests and pilots); ``busy_timeout``: seconds a write waits for another process's database
    lock before answering 503; ``creation_limit``: new participants a minute per client (None:
    no limit); ``origins``: the public origins of the pages (default: the origin each
    request's Host header names)."""
    settings = settings or study_file.defaults(Path(stimuli) if stimuli is not None else None)
    database = Database(data, busy_timeout=busy_timeout)
    token = admin_token or secrets.token_urlsafe(24)
    app = FastAPI(title="howwhy study server", docs_url=None, redoc_url=None, openapi_url=None)
    app.state.database = database
    app.state.admin_token = token
    app.state.settings = settings
    errors.install(app)
    running: dict = {}
    if "openlock" in settings.studies:
        running["openlock"] = openlock.OpenLockStudy(
            database, seed=seed, settings=settings.study("openlock"), server=settings
        )
        app.include_router(openlock.router(running["openlock"]))
    if "scout" in settings.studies:
        rounds = scout_rounds if scout_rounds is not None else settings.study("scout").rounds
        running["scout"] = scout.ScoutStudy(
            database,
            seed=seed,
            max_rounds=rounds,
            settings=settings.study("scout"),
            server=settings,
        )
        app.include_router(scout.router(running["scout"]))
        scout.warm_up()
    if "trust" in settings.studies:
        folder = stimuli if stimuli is not None else settings.study("trust").stimuli
        if folder is None:
            raise study_file.StudyFileError(
                f"{settings.source}: trust.stimuli: the trust survey needs its stimuli folder "
                "(or give --stimuli)"
            )
        running["trust"] = trust.TrustStudy(
            database, folder, seed=seed, settings=settings.study("trust"), server=settings
        )
        app.include_router(trust.router(running["trust"]))
    for name, study in running.items():
        setattr(app.state, name, study)
    studies = {name: settings.study(name).title or TITLES[name] for name in running}
    # told once at start (`howwhy serve` prints them): their participants count as damaged
    app.state.warnings = [
        f"{name}: participants of unknown condition {condition!r} in the database are "
        "marked damaged and not counted in the balance"
        for name, study in running.items()
        for condition in study.unknown_conditions
    ]
    pages = static_folder()

    @app.get("/", response_class=HTMLResponse)
    async def index() -> str:
        return _index_page(studies)

    for name in studies:
        page = pages / f"{name}.html"
        app.add_api_route(
            f"/{name}",
            lambda page=page: FileResponse(page, media_type="text/html"),
            methods=["GET"],
        )

    app.add_api_route(
        "/admin",
        lambda: FileResponse(pages / "admin.html", media_type="text/html"),
        methods=["GET"],
    )

    def admin(authorization: str | None) -> None:
        expected = f"Bearer {token}"
        if authorization is None or not secrets.compare_digest(
            authorization.encode(), expected.encode()
        ):
            raise ApiError(401, "admin routes need the header 'Authorization: Bearer TOKEN'")

    @app.get("/api/admin/summary")
    async def admin_summary(authorization: str | None = Header(default=None)) -> JSONResponse:
        admin(authorization)
        return JSONResponse({name: await study.summary() for name, study in running.items()})

    @app.post("/api/admin/participants/{participant}/exclude")
    async def exclude(
        participant: str, body: ExclusionBody, authorization: str | None = Header(default=None)
    ) -> JSONResponse:
        """Exclude a participant with a reason: kept, never deleted; their further requests
        that would record something get 409, and their place in the balance is freed."""
        admin(authorization)
        study = database.study_of(participant)
        if study not in running:
            raise ApiError(404, "unknown participant")
        await running[study].writer.write([Database.status_row(participant, EXCLUDED, body.reason)])
        record = database.participant(participant, study)
        return JSONResponse(
            {"participant": participant, "study": study, "status": record["status"],
             "exclusion_reason": record["reason"]}
        )  # fmt: skip

    @app.get("/api/admin/tables")
    async def admin_tables(authorization: str | None = Header(default=None)) -> JSONResponse:
        """The tables each running study exports, with their codebooks."""
        admin(authorization)
        return JSONResponse(
            {
                name: [tables.codebook(t) for t in tables.TABLES.values() if name in t.studies]
                for name in running
            }
        )

    @app.get("/api/admin/codebook")
    async def admin_codebook(
        table: str = Query(max_length=32),
        format: str = Query(default="json", pattern="^(json|md)$"),
        authorization: str | None = Header(default=None),
    ):
        admin(authorization)
        if table not in tables.TABLES:
            raise ApiError(404, f"no table {table!r} (tables: {', '.join(tables.TABLES)})")
        if format == "md":
            return PlainTextResponse(
                tables.codebook_markdown(tables.TABLES[table]), media_type="text/markdown"
            )
        return JSONResponse(tables.codebook(tables.TABLES[table]))

    @app.get("/api/admin/export")
    async def admin_export(
        study: str = Query(max_length=32),
        table: str = Query(max_length=32),
        include_unfinished: bool = False,
        include_excluded: bool = False,
        include_pilot: bool = False,
        pseudonymise: bool = False,
        authorization: str | None = Header(default=None),
    ) -> Response:
        """One table of one study as the CLI writes it (CSV or JSON Lines), as a download;
        the participants left out as damaged are named in the header X-Damaged."""
        admin(authorization)
        if study not in running:
            raise ApiError(404, f"study {study!r} is not running (running: {', '.join(running)})")
        try:
            chosen = tables.table_for(study, table)
        except ValueError as error:
            raise ApiError(404, str(error)) from None
        selection = export.Selection(
            include_unfinished=include_unfinished,
            include_excluded=include_excluded,
            include_pilot=include_pilot,
            pseudonym=export.pseudonymiser(database.folder) if pseudonymise else None,
            damaged=[],
        )
        if chosen.name == "bonus":
            rule = settings.study("scout").bonus
            if rule is None:
                raise ApiError(409, "the study file has no [scout.bonus] rule")
            rows = await asyncio.to_thread(export.scout_bonus_rows, database, rule, selection)
        else:
            rows = await asyncio.to_thread(chosen.build, database, study, selection)
        if chosen.format == "jsonl":
            text = "".join(atomic.json_text(r, indent=None) + "\n" for r in rows)
            media = "application/x-ndjson"
        else:
            columns = [c for c in chosen.column_names if not rows or c in rows[0]]
            columns += [k for r in rows[:1] for k in r if k not in columns]
            text, media = atomic.csv_text(rows, columns), "text/csv"
        headers = {
            "Content-Disposition": f'attachment; filename="{study}-{chosen.name}.{chosen.format}"',
            "X-Damaged": str(len(selection.damaged)),
        }
        return Response(text, media_type=media, headers=headers)

    @app.get("/api/admin/participants")
    async def admin_participants(
        study: str = Query(max_length=32), authorization: str | None = Header(default=None)
    ) -> JSONResponse:
        admin(authorization)
        if study not in running:
            raise ApiError(404, f"study {study!r} is not running")
        selection = export.Selection(include_pilot=True, include_excluded=True)
        rows = await asyncio.to_thread(tables.participant_rows, database, study, selection)
        return JSONResponse(rows)

    @app.get("/api/admin/participants/{participant}/timeline")
    async def admin_timeline(
        participant: str, authorization: str | None = Header(default=None)
    ) -> JSONResponse:
        """The participant's events in order (the events table's rows of one participant)."""
        admin(authorization)
        study = database.study_of(participant)
        if study not in running:
            raise ApiError(404, "unknown participant")
        selection = export.Selection(
            include_unfinished=True, include_excluded=True, include_pilot=True, damaged=[]
        )
        rows = await asyncio.to_thread(tables.event_rows, database, study, selection, participant)
        return JSONResponse(
            {
                "participant": participant,
                "study": study,
                "events": rows,
                "damaged": [d for d in selection.damaged if d["participant"] == participant],
            }
        )

    app.mount("/static", StaticFiles(directory=pages), name="static")
    # the last added runs first: HEAD becomes GET, headers go on every answer, then the
    # refusals (size, origin and content type, creation rate) before any route
    if creation_limit is not None:
        app.add_middleware(guards.CreationLimit, per_minute=creation_limit, burst=creation_limit)
    app.add_middleware(guards.SameOriginJson, origins=origins)
    app.add_middleware(guards.BodyLimit)
    app.add_middleware(guards.SecurityHeaders)
    app.add_middleware(guards.HeadAsGet)
    return app
