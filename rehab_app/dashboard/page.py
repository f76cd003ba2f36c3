"""The dashboard's page: viser's client with rehab_app's title, script and style.

viser serves one ``index.html`` (its whole client). This module serves the same page
with the title ``rehab_app`` and two small additions inlined in its ``<head>``:
``static/page.js`` (Escape presses the emergency stop from anywhere; a refused value
marks its input invalid; viser's misleading upload notices hidden) and
``static/page.css`` (a large emergency stop; viser's developer menus, where the arm or
the panel with the emergency stop could be hidden, not offered). Everything else is
served by viser as it is.
"""

from __future__ import annotations

import functools
import gzip
import http
import pathlib
from collections.abc import Callable
from typing import Any

import viser

STATIC = pathlib.Path(__file__).resolve().parent / "static"
TITLE = "rehab_app"
PAGE_PATHS = ("/", "/index.html")


@functools.lru_cache(maxsize=1)
def page_html() -> bytes:
    """viser's ``index.html`` with the title and the additions."""
    original = (pathlib.Path(viser.__file__).parent / "client" / "build" / "index.html")
    html = original.read_text(encoding="utf-8")
    if "<title>Viser</title>" not in html or "</head>" not in html:
        raise RuntimeError("viser's index.html has changed: cannot add the dashboard's "
                           "title, script and style")
    style = (STATIC / "page.css").read_text(encoding="utf-8")
    script = (STATIC / "page.js").read_text(encoding="utf-8")
    html = html.replace("<title>Viser</title>", f"<title>{TITLE}</title>", 1)
    html = html.replace("</head>", f"<style>{style}</style>\n<script>{script}</script>\n"
                        "</head>", 1)
    return html.encode("utf-8")


@functools.lru_cache(maxsize=1)
def page_gzip() -> bytes:
    return gzip.compress(page_html())


def serving(inner: Callable[..., Any] | None) -> Callable[..., Any]:
    """``process_request`` for ``websockets``: the page itself from here, the rest (the
    websocket, other files) from ``inner`` (viser's)."""
    from websockets.datastructures import Headers
    from websockets.http11 import Response

    def process_request(connection: Any, request: Any) -> Any:
        upgrade = (request.headers.get("Upgrade") or "").lower() == "websocket"
        path = request.path.partition("?")[0]
        if not upgrade and path in PAGE_PATHS:
            zipped = "gzip" in (request.headers.get("Accept-Encoding") or "")
            body = page_gzip() if zipped else page_html()
            headers = Headers({"Content-Type": "text/html; charset=utf-8",
                               "Content-Length": str(len(body)),
                               "Content-Encoding": "gzip" if zipped else "identity",
                               "Cache-Control": "no-store"})
            return Response(http.HTTPStatus.OK.value, "OK", headers, body)
        return inner(connection, request) if inner is not None else None

    return process_request


__all__ = ["PAGE_PATHS", "TITLE", "page_html", "serving"]
