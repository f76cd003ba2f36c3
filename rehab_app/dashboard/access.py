"""Who may open the dashboard and drive the arm.

viser has no authentication: anyone who reaches its port gets the page and a websocket
that starts, changes and stops sessions, and any web page open in a browser on this
machine can reach a loopback port. The dashboard is therefore guarded like a Jupyter
server:

- **a token per launch** (random, or ``--token`` / ``REHAB_APP_TOKEN``): the printed URL
  carries it as ``?token=…``; the first request with it is redirected to the same page
  without it and sets an ``HttpOnly``, ``SameSite=Strict`` cookie, which the page's
  websocket then presents. A request with neither is refused (403), the page saying where
  the link is. Scripts (and tests) may put ``?token=…`` on the websocket URL instead.
- **the page's own origin**: a browser's websocket must come from the page served here
  (``Origin`` equal to ``http://`` + the request's ``Host``). A page from any other
  origin — another site, or viser's client copied to ``http://127.0.0.2:<port>`` — is
  refused even when the browser holds the cookie.
- **this machine's names** when bound to loopback: ``Host`` must be ``localhost`` or a
  loopback address, so a DNS-rebound name cannot reach the server.
- **no framing, no cross-site connections**: every response says ``X-Frame-Options:
  DENY`` and ``Content-Security-Policy: frame-ancestors 'none'``; the page may open
  connections only to its own origin (``connect-src 'self'``), so a crafted
  ``?websocket=`` link cannot point it at another server.

viser offers no hook for the HTTP handshake, so :func:`guarded` wraps the
``process_request`` viser passes to ``websockets`` while the server is being created
(under a lock; the wrapper refuses to let the server start unguarded if viser ever stops
calling ``websockets.asyncio.server.serve``). :class:`Gate` itself is plain: a request in,
a refusal (or ``None``) out, tested directly and through a real server.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hmac
import http
import http.cookies
import ipaddress
import math
import os
import re
import secrets
import threading
import urllib.parse
from collections.abc import Callable, Iterator, Mapping
from typing import Any

from rehab_app.errors import WHOLE, InvalidInputError

TOKEN_ENV = "REHAB_APP_TOKEN"
"""Environment variable that sets the token (instead of a random one per launch)."""

TOKEN_PATTERN = re.compile(r"[A-Za-z0-9._~-]{16,256}")
"""A token is 16–256 URL-safe characters (it goes into URLs and a cookie unescaped)."""

TOKEN_BITS = 128
"""The least a chosen token must hold, by :func:`token_bits` (a random one holds 256)."""

HOST_PATTERN = re.compile(
    r"(?P<name>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9](?:[A-Za-z0-9.-]*[A-Za-z0-9])?)"
    r"(?::(?P<port>[0-9]{1,5}))?")
"""A ``Host`` header as RFC 9110 has it for this server: a name or an IPv4 address, or an
IPv6 address in brackets, then an optional port; nothing else (no user part, no path)."""

REDIRECT_PATH = re.compile(r"/|(?:/[A-Za-z0-9._~-]+)+/?")
"""A path the link may be redirected to: on this server, so never ``//host`` (nor
``/\\host``, which browsers read the same way) and nothing escaped."""

SECURITY_HEADERS = {
    "X-Frame-Options": "DENY",
    "Content-Security-Policy": "frame-ancestors 'none'; connect-src 'self' blob: data:",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
}
"""Sent with every HTTP response of the dashboard."""

REFUSED_PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>rehab_app: access link needed</title>
</head><body style="font-family: sans-serif; max-width: 40em; margin: 3em auto">
<h1>rehab_app</h1>
<p>{reason}</p>
<p>Open the dashboard with the link <code>rehab-app serve</code> printed when it started
(it ends in <code>?token=…</code>), or ask the person who started it.</p>
</body></html>
"""


def is_loopback(host: str) -> bool:
    """Whether ``host`` (a name or an address) is only reachable from this machine."""
    host = host.strip("[]").lower()
    if host == "localhost" or host.endswith(".localhost"):
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def new_token() -> str:
    """A random token (256 bits)."""
    return secrets.token_urlsafe(32)


TOKEN_CLASSES = (26, 26, 10, 4)
"""How many characters a token may draw from: lower-case, upper-case, digits, ``._~-``."""


def token_bits(token: str) -> float:
    """A low estimate of the secret in ``token``, in bits: log2 of its alphabet for each
    of its characters that is not predictable from the one before.

    - A token that repeats a shorter one (``abcabcabc``) counts as that shorter one; a
      character that repeats the previous one or follows it in sequence (``aa``, ``ab``,
      ``98``) counts for nothing.
    - The alphabet is that of the kinds of character it uses (lower-case, upper-case,
      digits, ``._~-``: :data:`TOKEN_CLASSES`), but no larger than the number of
      different characters in it says: ``n`` characters drawn at random from ``A`` hold
      about ``A (1 - exp(-n / A))`` different ones, so a long token of few different
      characters is drawn from few.
    """
    period = next(p for p in range(1, len(token) + 1)
                  if all(token[i] == token[i - p] for i in range(p, len(token))))
    unit = token[:period]
    new = sum(1 for i, c in enumerate(unit) if i == 0 or abs(ord(c) - ord(unit[i - 1])) > 1)
    kinds = (str.islower, str.isupper, str.isdigit, lambda c: c in "._~-")
    alphabet = float(sum(size for size, kind in zip(TOKEN_CLASSES, kinds, strict=True)
                         if any(kind(c) for c in unit)))
    different = len(set(unit))
    if different < len(unit):  # else it could be any alphabet: the kinds' is the bound
        low, high = float(different), alphabet
        for _ in range(60):  # the alphabet in which n draws give that many, by bisection
            mid = (low + high) / 2
            low, high = (mid, high) if mid * -math.expm1(-len(unit) / mid) < different \
                else (low, mid)
        alphabet = min(alphabet, high)
    return new * math.log2(alphabet) if alphabet > 1 else 0.0


def check_token(token: str, field: str = "--token") -> str:
    """``token`` if it can be a token, else :class:`InvalidInputError` naming ``field``
    (the token itself is never shown: it is a secret)."""
    if not isinstance(token, str) or not TOKEN_PATTERN.fullmatch(token):
        got = f"{len(token)} characters" if isinstance(token, str) else type(token).__name__
        raise InvalidInputError.single(
            field, WHOLE, "must be 16–256 characters, each a letter, a digit or one of "
            f". _ ~ - (got {got}, not shown)")
    bits = token_bits(token)
    if bits < TOKEN_BITS:
        raise InvalidInputError.single(
            field, WHOLE, f"must be hard to guess: at least {TOKEN_BITS} bits of randomness, "
            f"e.g. 40 random letters and digits (this one has about {bits:.0f}, not shown; "
            "make one with: python -c \"import secrets; print(secrets.token_urlsafe(32))\", "
            "or leave it out for a new random one per launch)")
    return token


@dataclasses.dataclass(frozen=True)
class Access:
    """How the dashboard is guarded.

    Attributes:
        token: What a client must present, or ``None`` for no token (only allowed when
            bound to loopback: other pages are still refused by their origin).
        host: The address the server binds.
    """

    token: str | None
    host: str = "127.0.0.1"

    def __post_init__(self) -> None:
        if self.token is None and not is_loopback(self.host):
            raise InvalidInputError.single(
                "--no-token", True, f"is only allowed with a loopback --host (127.0.0.1, "
                f"localhost or ::1), not {self.host}: anyone on the network could drive the "
                "arm")
        if self.token is not None:
            check_token(self.token)

    @classmethod
    def from_options(cls, host: str, token: str | None = None, no_token: bool = False,
                     environ: Mapping[str, str] | None = None) -> Access:
        """The access of ``serve``: ``--no-token``, else ``--token``, else
        ``REHAB_APP_TOKEN``, else a new random token."""
        if no_token:
            if token is not None:
                raise InvalidInputError.single("--no-token", True, "cannot go with --token")
            return cls(None, host)
        if token is not None:
            return cls(check_token(token), host)
        chosen = (os.environ if environ is None else environ).get(TOKEN_ENV)
        if chosen:
            return cls(check_token(chosen, TOKEN_ENV), host)
        return cls(new_token(), host)

    def cookie_name(self, port: int) -> str:
        """Cookies are shared by every port of a host: one name per port."""
        return f"rehab_app_token_{port}"

    def url(self, base: str) -> str:
        """``base`` with the token, the link to open."""
        if self.token is None:
            return base
        return f"{base}/?token={self.token}"


def _header(request: Any, name: str) -> str | None:
    return request.headers.get(name)


class Gate:
    """Decides whether one HTTP request (page or websocket handshake) goes on."""

    def __init__(self, access: Access) -> None:
        self.access = access
        self.installed = False
        self.refused = 0
        """Requests refused so far."""

    def wrap(self, inner: Callable[..., Any] | None) -> Callable[..., Any]:
        """``process_request`` for ``websockets``: refuse, or let ``inner`` (viser's file
        server) answer, with :data:`SECURITY_HEADERS` on every response."""
        self.installed = True

        def process_request(connection: Any, request: Any) -> Any:
            port = connection.local_address[1]
            response = self.check(request, port)
            if response is None and inner is not None:
                response = inner(connection, request)
            if response is not None:
                for name, value in SECURITY_HEADERS.items():
                    response.headers[name] = value
            return response

        return process_request

    def check(self, request: Any, port: int) -> Any:
        """A refusal or a redirect for ``request``, or ``None`` to let it through."""
        host = _header(request, "Host") or ""
        hostname = _hostname(host)
        if hostname is None:
            return self._refuse(request, f"host {host!r} is not a host name")
        if is_loopback(self.access.host) and not is_loopback(hostname):
            return self._refuse(request, f"host {host!r} is not this machine")
        websocket = (_header(request, "Upgrade") or "").lower() == "websocket"
        origin = _header(request, "Origin")
        if websocket and origin is not None and \
                origin.lower() not in (f"http://{host}".lower(), f"https://{host}".lower()):
            return self._refuse(request, f"connections from pages of {origin!r} are refused")
        if self.access.token is None:
            return None
        path, query = _split(request.path)
        offered = query.get("token")
        if offered is not None:
            if not _same(offered, self.access.token):
                return self._refuse(request, "the access link's token is wrong")
            if websocket:
                return None
            return _redirect(path, query, self.access.cookie_name(port), self.access.token)
        cookie = _cookie(request, self.access.cookie_name(port))
        if cookie is not None and _same(cookie, self.access.token):
            return None
        return self._refuse(request, "this dashboard needs its access link")

    def _refuse(self, request: Any, reason: str) -> Any:
        from websockets.datastructures import Headers
        from websockets.http11 import Response

        self.refused += 1
        status = http.HTTPStatus.FORBIDDEN
        if (_header(request, "Upgrade") or "").lower() == "websocket":
            body = f"refused: {reason}\n".encode()
            kind = "text/plain; charset=utf-8"
        else:
            text = reason[0].upper() + reason[1:] + "."
            body = REFUSED_PAGE.format(reason=_escape(text)).encode()
            kind = "text/html; charset=utf-8"
        headers = Headers({"Content-Type": kind, "Content-Length": str(len(body)),
                           "Cache-Control": "no-store"})
        return Response(status.value, status.phrase, headers, body)


def _hostname(host: str) -> str | None:
    """The name in a ``Host`` header (brackets kept off an IPv6 address), or ``None`` if
    it is not exactly a name and an optional port (``evil.example@127.0.0.1`` is not)."""
    match = HOST_PATTERN.fullmatch(host)
    if match is None or (match["port"] is not None and not 0 < int(match["port"]) <= 65535):
        return None
    return match["name"].strip("[]")


def _split(path: str) -> tuple[str, dict[str, str]]:
    """The path of a request (``/`` unless it is a plain path of this server, see
    :data:`REDIRECT_PATH`) and its query."""
    raw, _, query = path.partition("#")[0].partition("?")
    return (raw if REDIRECT_PATH.fullmatch(raw) else "/",
            dict(urllib.parse.parse_qsl(query, keep_blank_values=True)))


def _same(a: str, b: str) -> bool:
    return hmac.compare_digest(a.encode("utf-8", "replace"), b.encode("utf-8", "replace"))


def _cookie(request: Any, name: str) -> str | None:
    jar = http.cookies.SimpleCookie()
    for header in request.headers.get_all("Cookie"):
        with contextlib.suppress(http.cookies.CookieError):
            jar.load(header)
    morsel = jar.get(name)
    return None if morsel is None else morsel.value


def _redirect(path: str, query: dict[str, str], cookie: str, token: str) -> Any:
    from websockets.datastructures import Headers
    from websockets.http11 import Response

    rest = {k: v for k, v in query.items() if k != "token"}
    location = path + ("?" + urllib.parse.urlencode(rest) if rest else "")
    headers = Headers({
        "Location": location,
        "Set-Cookie": f"{cookie}={token}; Path=/; HttpOnly; SameSite=Strict",
        "Content-Length": "0",
        "Cache-Control": "no-store",
    })
    status = http.HTTPStatus.FOUND
    return Response(status.value, status.phrase, headers, b"")


def _escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


_INSTALLING = threading.Lock()


@contextlib.contextmanager
def guarded(gate: Gate,
            inner: Callable[[Callable[..., Any] | None], Callable[..., Any]] | None = None,
            ) -> Iterator[None]:
    """Create the viser server inside this block: its websockets server then answers
    through ``gate`` (and, behind it, ``inner`` wrapped around viser's own answers).
    Raises ``RuntimeError`` afterwards if no server was guarded (a viser that no longer
    calls ``websockets.asyncio.server.serve``): the dashboard must not run unguarded."""
    import websockets.asyncio.server as ws_server

    with _INSTALLING:
        original = ws_server.serve

        def serve(*args: Any, process_request: Any = None, **kwargs: Any) -> Any:
            if inner is not None:
                process_request = inner(process_request)
            return original(*args, process_request=gate.wrap(process_request), **kwargs)

        ws_server.serve = serve  # type: ignore[assignment,misc]
        try:
            yield
        finally:
            ws_server.serve = original  # type: ignore[misc]
    if not gate.installed:
        raise RuntimeError("the dashboard's access control could not be installed in viser's "
                           "server; refusing to serve without it")


__all__ = [
    "SECURITY_HEADERS",
    "TOKEN_ENV",
    "Access",
    "Gate",
    "check_token",
    "guarded",
    "is_loopback",
    "new_token",
    "token_bits",
]
