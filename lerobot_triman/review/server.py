"""The review editor's HTTP app (Starlette): JSON API, the page and its assets, and the dataset's video files.

Every route needs the session token: `?token=` in the URL (the page's address as printed), then the cookie the
page sets, or an `X-Review-Token` header. Video files are served with byte ranges (LeRobot v3 keeps several
episodes per mp4; the page seeks to the episode's `from_timestamp`) and only from the dataset's `videos/` folder.
Errors are JSON `{"error": message}` with a 4xx status; an unexpected failure is a 500 with its one-line cause,
never a traceback.
"""

import json
import secrets
from importlib import resources

from starlette.applications import Starlette
from starlette.exceptions import HTTPException
from starlette.middleware import Middleware
from starlette.requests import Request
from starlette.responses import FileResponse, HTMLResponse, JSONResponse, Response
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles

from lerobot_triman.processors.annotate.sidecar_file import SidecarFileError
from lerobot_triman.processors.annotate.templates import TemplateError

from .session import Conflict, NotFound, ReviewError, ReviewSession, problem_json

HEADER = "x-review-token"
STATIC = resources.files("lerobot_triman.review") / "static"


class TokenMiddleware:
    """Refuses (403, JSON) any request without the session token; `?token=` on a page load sets the cookie."""

    def __init__(self, app, token: str):
        self.app, self.token = app, token

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        request = Request(scope)
        given = request.query_params.get("token") or request.headers.get(HEADER) or request.cookies.get(cookie(request))
        if not given or not secrets.compare_digest(given.encode(), self.token.encode()):
            response = JSONResponse(
                {"error": "missing or wrong token: open the address lerobot-dats-review printed (with ?token=...)"},
                status_code=403,
            )
            return await response(scope, receive, send)
        return await self.app(scope, receive, send)


def cookie(request: Request) -> str:
    """The token cookie's name, one per port: browsers share cookies across the ports of a host, so two servers
    on one machine must not overwrite each other's."""
    return f"lerobot_dats_review_{request.url.port or 80}"


def create_app(session: ReviewSession, token: str) -> Starlette:
    async def page(request: Request) -> Response:
        response = HTMLResponse((STATIC / "index.html").read_text(encoding="utf-8"))
        response.set_cookie(cookie(request), token, httponly=True, samesite="strict")
        response.headers["Cache-Control"] = "no-store"
        return response

    async def episodes(request: Request) -> Response:
        return JSONResponse({**session.episodes(), "templates": session.templates()})

    async def episode(request: Request) -> Response:
        return JSONResponse(session.episode(_index(request)))

    async def check(request: Request) -> Response:
        body = await _body(request, "line")
        result = session.check(_index(request), body["line"])
        return JSONResponse({"problems": [problem_json(p) for p in result.problems], "preview": result.preview})

    async def save(request: Request) -> Response:
        body = await _body(request, "line", "version")
        return JSONResponse(session.save(_index(request), body["line"], body["version"]))

    async def save_template(request: Request) -> Response:
        body = await _body(request, "episode_index", "line", "name")
        index = body["episode_index"]
        if not isinstance(index, int) or isinstance(index, bool):
            raise ReviewError("'episode_index' must be an integer")
        return JSONResponse(
            session.save_template(index, body["line"], body["name"], bool(body.get("overwrite"))), status_code=201
        )

    async def apply_template(request: Request) -> Response:
        body = await _body(request, "version")
        return JSONResponse(session.apply_template(request.path_params["name"], body["version"]))

    async def media(request: Request) -> Response:
        path = session.media_path(request.path_params["path"])
        return FileResponse(path, media_type="video/mp4" if path.suffix == ".mp4" else None)

    routes = [
        Route("/", page),
        Route("/api/episodes", episodes),
        Route("/api/episodes/{index}", episode),
        Route("/api/episodes/{index}", save, methods=["PUT"]),
        Route("/api/episodes/{index}/check", check, methods=["POST"]),
        Route("/api/templates", save_template, methods=["POST"]),
        Route("/api/templates/{name}/apply", apply_template, methods=["POST"]),
        Route("/media/{path:path}", media),
        Mount("/static", StaticFiles(directory=str(STATIC)), name="static"),
    ]
    handlers = {
        NotFound: _error(404),
        Conflict: _error(409),
        ReviewError: _error(400),
        TemplateError: _error(400),
        SidecarFileError: _error(409),
        HTTPException: _http_error,
        Exception: _internal_error,
    }
    return Starlette(routes=routes, middleware=[Middleware(TokenMiddleware, token=token)], exception_handlers=handlers)


def _index(request: Request) -> int:
    try:
        return int(request.path_params["index"])
    except ValueError:
        raise NotFound(f"'{request.path_params['index']}' is not an episode index") from None


async def _body(request: Request, *keys: str) -> dict:
    """The JSON object body with `keys` (writes are JSON only, so a plain HTML form of another site cannot post)."""
    if request.headers.get("content-type", "").split(";")[0].strip() != "application/json":
        raise ReviewError("send the request body as application/json")
    try:
        body = json.loads(await request.body())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ReviewError(f"the request body is not valid JSON ({exc})") from None
    if not isinstance(body, dict):
        raise ReviewError(f"the request body must be a JSON object with {list(keys)}")
    if missing := [k for k in keys if k not in body]:
        raise ReviewError(f"the request body lacks {missing}")
    return body


def _error(status: int):
    async def handler(request: Request, exc: Exception) -> Response:
        return JSONResponse({"error": str(exc)}, status_code=status)

    return handler


async def _http_error(request: Request, exc: HTTPException) -> Response:
    return JSONResponse({"error": exc.detail}, status_code=exc.status_code, headers=exc.headers)


async def _internal_error(request: Request, exc: Exception) -> Response:
    return JSONResponse({"error": f"internal error: {type(exc).__name__}: {exc}"}, status_code=500)
