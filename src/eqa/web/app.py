"""``eqa web``: the tele-operation (Drive) and viewer (Watch) pages and their JSON API.

Routes (docs/API.md; FastAPI's OpenAPI page is at ``/docs``):

- ``GET /`` and ``GET /drive``: the Drive page; ``GET /watch``: the Watch page;
- ``POST /api/episodes`` ``{"operator", "split"}``: a new episode and its bearer token;
- ``GET /api/episodes/{id}``: its state (to continue after a reload), token required;
- ``POST /api/episodes/{id}/act`` ``{"action": "forward" | "left" | "right" | "stop"}``;
- ``POST /api/episodes/{id}/answer`` ``{"answer"}`` once it is done;
- ``GET /api/questions?split=``, ``GET /api/rows``, ``GET /api/humans?question=``,
  ``GET /api/watch?question=&spawn=&row=[&episode=]``: for the viewer.

A missing token gets 401, a wrong one 403 (nothing is written); a malformed body 422; acting on a
finished episode 409; a body over 4 KiB 413.
"""

from __future__ import annotations

from importlib import resources
from typing import Annotated

from fastapi import FastAPI, Header, Query, Request
from fastapi import Path as PathParam
from fastapi.responses import HTMLResponse, JSONResponse
from pydantic import BaseModel, ConfigDict, Field

from eqa.web.service import DriveService, EpisodeError, WatchService

MAX_BODY = 4096


class NewEpisode(BaseModel):
    """``POST /api/episodes``."""

    model_config = ConfigDict(extra="forbid")
    operator: str = Field(min_length=1, max_length=40, pattern=r"^[\w .'-]+$")
    split: str = Field(default="test", pattern=r"^[a-z]{1,16}$")


class Act(BaseModel):
    """``POST /api/episodes/{id}/act``."""

    model_config = ConfigDict(extra="forbid")
    action: str = Field(pattern=r"^(forward|left|right|stop)$")


class Answer(BaseModel):
    """``POST /api/episodes/{id}/answer``."""

    model_config = ConfigDict(extra="forbid")
    answer: str = Field(min_length=1, max_length=64)


EPISODE_ID = r"^[0-9a-f]{16}$"


def _token(authorization: str | None) -> str | None:
    if not authorization:
        return None
    scheme, _, value = authorization.partition(" ")
    return value.strip() if scheme.lower() == "bearer" and value.strip() else None


def page(name: str) -> str:
    """The HTML of one of the app's pages (package data)."""
    return resources.files("eqa.web").joinpath("pages", name).read_text()


def create_app(drive: DriveService) -> FastAPI:
    """The app over a :class:`DriveService` (which owns the data and the database)."""
    watch = WatchService(drive)
    app = FastAPI(
        title="eqa web",
        description="Drive the EQA agent, record demonstrations, watch agents.",
        version="1",
    )

    @app.middleware("http")
    async def limit_body(request: Request, call_next):
        length = request.headers.get("content-length")
        if length is not None and (not length.isdigit() or int(length) > MAX_BODY):
            return JSONResponse({"detail": f"request body over {MAX_BODY} bytes"}, 413)
        if request.method == "POST" and length is None:
            body = await request.body()
            if len(body) > MAX_BODY:
                return JSONResponse({"detail": f"request body over {MAX_BODY} bytes"}, 413)
        response = await call_next(request)
        response.headers["X-Content-Type-Options"] = "nosniff"
        response.headers["Content-Security-Policy"] = (
            "default-src 'self'; img-src 'self' data:; style-src 'self' 'unsafe-inline'; "
            "script-src 'self' 'unsafe-inline'"
        )
        return response

    @app.exception_handler(EpisodeError)
    async def episode_error(request: Request, e: EpisodeError):
        return JSONResponse({"detail": str(e)}, e.status)

    @app.get("/", response_class=HTMLResponse, include_in_schema=False)
    @app.get("/drive", response_class=HTMLResponse, include_in_schema=False)
    def drive_page():
        return page("drive.html")

    @app.get("/watch", response_class=HTMLResponse, include_in_schema=False)
    def watch_page():
        return page("watch.html")

    @app.post("/api/episodes")
    def new_episode(body: NewEpisode, user_agent: Annotated[str | None, Header()] = None):
        """Hand out the least-covered episode this operator has not driven."""
        return drive.start(body.operator.strip(), body.split, user_agent or "")

    @app.get("/api/episodes/{episode_id}")
    def episode_state(
        episode_id: Annotated[str, PathParam(pattern=EPISODE_ID)],
        authorization: Annotated[str | None, Header()] = None,
    ):
        """Where the episode stands (continue it after a reload)."""
        return drive.state(episode_id, _token(authorization))

    @app.post("/api/episodes/{episode_id}/act")
    def act(
        episode_id: Annotated[str, PathParam(pattern=EPISODE_ID)],
        body: Act,
        authorization: Annotated[str | None, Header()] = None,
    ):
        """One action, committed before the reply."""
        return drive.act(episode_id, _token(authorization), body.action)

    @app.post("/api/episodes/{episode_id}/answer")
    def answer(
        episode_id: Annotated[str, PathParam(pattern=EPISODE_ID)],
        body: Answer,
        authorization: Annotated[str | None, Header()] = None,
    ):
        """The person's answer, once the episode is done; returns the result and the map."""
        return drive.answer(episode_id, _token(authorization), body.answer)

    @app.get("/api/questions")
    def questions(split: Annotated[str, Query(pattern=r"^[a-z]{1,16}$")] = "test"):
        """The split's questions and their spawns (for the viewer)."""
        tasks = drive.tasks(split)
        spawns: dict[str, list[str]] = {}
        for q, sp in tasks:
            spawns.setdefault(q, []).append(sp)
        return [
            {"id": q, "question": drive.questions[q]["question"], "spawns": sp}
            for q, sp in spawns.items()
        ]

    @app.get("/api/rows")
    def rows():
        """The rows the viewer can replay."""
        return watch.rows()

    @app.get("/api/humans")
    def humans(question: Annotated[str, Query(max_length=64)]):
        """The finished recorded episodes of a question."""
        return watch.human_episodes(question)

    @app.get("/api/watch")
    def watch_episode(
        question: Annotated[str, Query(max_length=64)],
        spawn: Annotated[str, Query(pattern=r"^T(10|30|50)$")],
        row: Annotated[str, Query(max_length=32)],
        episode: Annotated[str | None, Query(pattern=EPISODE_ID)] = None,
    ):
        """One episode of a row, step by step: frames, poses, map, answers, attention."""
        return watch.watch(question, spawn, row, episode)

    return app
