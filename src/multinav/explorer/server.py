"""``multinav explore``: the explorer's page and its JSON API, served on 127.0.0.1.

Routes (the standard library's :mod:`http.server`, one thread per request, one computation at a
time):

- ``GET /``: the page (:mod:`multinav.explorer.page`);
- ``GET /api/catalog``: the scenario sets with their groups and ids, the controllers;
- ``GET /api/scenario?set=S&id=I``: a scene of a set, with its step budget;
- ``POST /api/episode``: ``{set, id, scene?, controller, filter}`` -> :func:`~multinav.explorer.playback.play`;
- ``POST /api/inspect``: the same body -> :func:`~multinav.explorer.playback.inspect` at the scene's states.

``scene`` is an edited scene (:func:`~multinav.explorer.scenes.scene_from_json`); without it the
set's scene ``id`` is used. Bad input (an unknown set, scenario or controller, weights that do not
load, a scene the layout cannot hold) answers 400 with ``{"error": reason}``, shown on the page and
logged; an unexpected failure answers 500 with its one-line reason, the traceback going to the log
alone.
"""

from __future__ import annotations

import json
import logging
import threading
import traceback
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import parse_qs, urlparse

from multinav.explorer.catalog import Catalog, CatalogError
from multinav.explorer.page import page
from multinav.explorer.playback import inspect, play
from multinav.explorer.scenes import Scene, SceneError, scene_from_json

log = logging.getLogger("multinav.explore")
MAX_BODY = 1 << 20
"""Largest request body accepted, in bytes (a scene of 50 vehicles is about 10 kB)."""


class BadRequest(ValueError):
    """A request the explorer refuses, with the reason the page shows."""


class Explorer:
    """The API's answers over one :class:`Catalog`, independent of HTTP."""

    def __init__(self, catalog: Catalog):
        self.catalog = catalog
        self._compute = threading.Lock()

    def catalog_json(self) -> dict:
        sets = {name: self.catalog.combinations(name) for name in self.catalog.set_paths()}
        controllers = [{"id": c.id, "label": c.label} for c in self.catalog.controllers()]
        world = self.catalog.params.world
        return {"sets": sets, "controllers": controllers,
                "footprint": {"length": world.vehicle_length, "width": world.vehicle_width}}  # fmt: skip

    def scenario_json(self, set_name: str, scenario_id: str) -> dict:
        scene = Scene.of(self.catalog.scenario(set_name, scenario_id))
        return {"set": set_name, "id": scenario_id, "scene": scene.to_json(),
                "max_steps": self.catalog.max_steps(scenario_id, len(scene.states))}  # fmt: skip

    def _scene(self, body: dict) -> tuple[Scene, str | None]:
        set_name, scenario_id = body.get("set"), body.get("id")
        if body.get("scene") is None:
            if not (isinstance(set_name, str) and isinstance(scenario_id, str)):
                raise BadRequest("name a scenario (set and id) or send a scene")
            return Scene.of(self.catalog.scenario(set_name, scenario_id)), scenario_id
        raw = body["scene"]
        vehicles = len(raw.get("states") or []) if isinstance(raw, dict) else 0
        layout = self.catalog.layout(scenario_id if isinstance(scenario_id, str) else None, vehicles)
        return scene_from_json(raw, layout, self.catalog.params.world), scenario_id

    def _controller(self, body: dict):
        controller = body.get("controller")
        if not isinstance(controller, str):
            raise BadRequest("name a controller")
        return self.catalog.load(controller, safety=bool(body.get("filter")))

    def episode(self, body: dict) -> dict:
        scene, scenario_id = self._scene(body)
        loaded = self._controller(body)
        with self._compute:
            out = play(loaded, scene, self.catalog.params, self.catalog.max_steps(scenario_id, len(scene.states)))
        return {"scene": scene.to_json(), **out}

    def inspect(self, body: dict) -> dict:
        scene, _ = self._scene(body)
        loaded = self._controller(body)
        with self._compute:
            return inspect(loaded, scene)


class Handler(BaseHTTPRequestHandler):
    explorer: Explorer  # set on the subclass :func:`serve` builds

    def log_message(self, format: str, *args) -> None:  # noqa: A002 (the base class's name)
        log.info("%s %s", self.address_string(), format % args)

    def _send(self, status: HTTPStatus, body: bytes, kind: str) -> None:
        self.send_response(status)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def _json(self, status: HTTPStatus, payload: dict) -> None:
        self._send(status, json.dumps(payload, separators=(",", ":")).encode(), "application/json")

    def _answer(self, compute) -> None:
        try:
            self._json(HTTPStatus.OK, compute())
        except (BadRequest, CatalogError, SceneError) as err:
            log.warning("%s: %s", self.path, err)
            self._json(HTTPStatus.BAD_REQUEST, {"error": str(err)})
        except Exception as err:  # noqa: BLE001 (the page gets one line, the log the traceback)
            log.error("%s failed:\n%s", self.path, traceback.format_exc())
            self._json(HTTPStatus.INTERNAL_SERVER_ERROR, {"error": f"internal error: {type(err).__name__}: {err}"})

    def do_GET(self) -> None:  # noqa: N802 (http.server's name)
        url = urlparse(self.path)
        query = {k: v[0] for k, v in parse_qs(url.query).items()}
        if url.path in ("/", "/index.html"):
            self._send(HTTPStatus.OK, page().encode(), "text/html; charset=utf-8")
        elif url.path == "/favicon.ico":
            self._send(HTTPStatus.NO_CONTENT, b"", "image/x-icon")
        elif url.path == "/api/catalog":
            self._answer(self.explorer.catalog_json)
        elif url.path == "/api/scenario":
            self._answer(lambda: self.explorer.scenario_json(query.get("set", ""), query.get("id", "")))
        else:
            self._json(HTTPStatus.NOT_FOUND, {"error": f"no page {url.path}"})

    def do_POST(self) -> None:  # noqa: N802
        route = {"/api/episode": self.explorer.episode, "/api/inspect": self.explorer.inspect}.get(self.path)
        if route is None:
            self._json(HTTPStatus.NOT_FOUND, {"error": f"no endpoint {self.path}"})
            return
        self._answer(lambda: route(self._body()))

    def _body(self) -> dict:
        length = int(self.headers.get("Content-Length") or 0)
        if length > MAX_BODY:
            raise BadRequest(f"request of {length} bytes is over the {MAX_BODY}-byte limit")
        try:
            body = json.loads(self.rfile.read(length) or b"{}")
        except json.JSONDecodeError as err:
            raise BadRequest(f"the request is not JSON: {err}") from None
        if not isinstance(body, dict):
            raise BadRequest("the request is not a JSON object")
        return body


def serve(root: str | Path, params, host: str = "127.0.0.1", port: int = 8765) -> ThreadingHTTPServer:
    """A server (not yet serving: call ``serve_forever``) of the explorer over the run at ``root``."""
    handler = type("ExplorerHandler", (Handler,), {"explorer": Explorer(Catalog(root, params))})
    return ThreadingHTTPServer((host, port), handler)
