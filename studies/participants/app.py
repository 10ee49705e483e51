"""The ASGI application of `howwhy serve`: pages, one API router per study, the admin routes.

``create_app(data, admin_token)`` opens (or creates) ``data/studies.sqlite`` and returns a
FastAPI app. Participant pages and their scripts are static files shipped in the package
(``static/``): no CDN, since participants' browsers may not reach one.
"""

from __future__ import annotations

import html
import json
import secrets
from importlib import resources
from pathlib import Path

from fastapi import FastAPI, Header
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse
from fastapi.staticfiles import StaticFiles

from howwhy.studies.participants import errors, openlock, scout
from howwhy.studies.participants.database import Database
from howwhy.studies.participants.errors import ApiError

MAX_BODY_BYTES = 4096  # the largest valid request is under 100 bytes


def static_folder() -> Path:
    return Path(str(resources.files("howwhy.studies.participants") / "static"))


class BodyLimit:
    """ASGI middleware: a request body over ``limit`` bytes gets 413 before the app sees it.

    The body is read here (at most ``limit`` + one chunk) and handed on whole, so a chunked
    upload without Content-Length is bounded too."""

    def __init__(self, app, limit: int = MAX_BODY_BYTES):
        self.app, self.limit = app, limit

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or scope["method"] in ("GET", "HEAD"):
            return await self.app(scope, receive, send)
        declared = dict(scope["headers"]).get(b"content-length")
        if declared is not None and (not declared.isdigit() or int(declared) > self.limit):
            return await self._refuse(send)
        body, more = b"", True
        while more:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            body += message.get("body", b"")
            more = message.get("more_body", False)
            if len(body) > self.limit:
                return await self._refuse(send)
        delivered = False

        async def replay():
            nonlocal delivered
            if delivered:
                return await receive()
            delivered = True
            return {"type": "http.request", "body": body, "more_body": False}

        return await self.app(scope, replay, send)

    async def _refuse(self, send):
        content = json.dumps(
            {"error": f"request body too large (at most {self.limit} bytes)"}
        ).encode()
        await send(
            {
                "type": "http.response.start",
                "status": 413,
                "headers": [
                    (b"content-type", b"application/json"),
                    (b"content-length", str(len(content)).encode()),
                    (b"connection", b"close"),
                ],
            }
        )
        await send({"type": "http.response.body", "body": content})


def _index_page(studies: dict[str, str]) -> str:
    items = "\n".join(
        f'<li><a href="/{name}">{html.escape(title)}</a></li>' for name, title in studies.items()
    )
    return (
        '<!doctype html><html lang="en"><head><meta charset="utf-8"><title>howwhy studies</title>'
        '<link rel="stylesheet" href="/static/style.css">'
        '<link rel="icon" href="/static/favicon.svg" type="image/svg+xml"></head><body><main>'
        f"<h1>Studies open</h1><ul>{items}</ul></main></body></html>"
    )


def create_app(
    data: str | Path,
    admin_token: str | None = None,
    stimuli: str | Path | None = None,
    seed: int | None = None,
    scout_rounds: int | None = None,
) -> FastAPI:
    """The study server on the database in ``data``; ``stimuli`` (a `howwhy bottle stimuli`
    folder) opens the trust survey; ``seed`` makes assignments reproducible (tests);
    ``scout_rounds`` caps the scout game's rounds of new participants (default the simulated
    study's 60: a shorter game is for tests and pilots)."""
    database = Database(data)
    token = admin_token or secrets.token_urlsafe(24)
    app = FastAPI(title="howwhy study server", docs_url=None, redoc_url=None, openapi_url=None)
    app.state.database = database
    app.state.admin_token = token
    errors.install(app)
    studies = {"openlock": "OpenLock: escape the room (about 30 minutes)"}
    openlock_study = openlock.OpenLockStudy(database, seed=seed)
    app.state.openlock = openlock_study
    app.include_router(openlock.router(openlock_study))
    scout_study = scout.ScoutStudy(database, seed=seed, max_rounds=scout_rounds)
    app.state.scout = scout_study
    app.include_router(scout.router(scout_study))
    studies["scout"] = "Command robot scouts: guide them across a map (about 30 minutes)"
    scout.warm_up()
    trust_study = None
    if stimuli is not None:
        from howwhy.studies.participants import trust

        trust_study = trust.TrustStudy(database, stimuli, seed=seed)
        app.state.trust = trust_study
        app.include_router(trust.router(trust_study))
        studies["trust"] = "The robot that opens medicine bottles: watch and rate (15 minutes)"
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

    @app.get("/api/admin/summary")
    async def admin_summary(authorization: str | None = Header(default=None)) -> JSONResponse:
        expected = f"Bearer {token}"
        if authorization is None or not secrets.compare_digest(
            authorization.encode(), expected.encode()
        ):
            raise ApiError(401, "admin routes need the header 'Authorization: Bearer TOKEN'")
        summary = {
            "openlock": await openlock_study.summary(),
            "scout": await scout_study.summary(),
        }
        if trust_study is not None:
            summary["trust"] = await trust_study.summary()
        return JSONResponse(summary)

    app.mount("/static", StaticFiles(directory=pages), name="static")
    app.add_middleware(BodyLimit)
    return app
