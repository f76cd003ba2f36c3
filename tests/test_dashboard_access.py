"""Only whoever holds the launch's link drives the arm: the token, the page's own origin,
this machine's names, no framing (:mod:`rehab_app.dashboard.access`).

The gate is tested directly on requests, then through a real dashboard with raw websocket
and HTTP clients, then in Chromium: a page of another origin that runs viser's own client
against the dashboard (with the browser holding the cookie) gets no connection.
"""

from __future__ import annotations

import http.client
import http.server
import threading
import time

import msgspec
import pytest
import viser
from websockets.datastructures import Headers
from websockets.exceptions import InvalidStatus
from websockets.http11 import Request
from websockets.sync.client import connect

from rehab_app.bench.ws_clients import CAMERA_MESSAGE
from rehab_app.dashboard import Dashboard
from rehab_app.dashboard.access import (
    SECURITY_HEADERS,
    TOKEN_ENV,
    Access,
    Gate,
    check_token,
    is_loopback,
    new_token,
    token_bits,
)
from rehab_app.dashboard.desk import DEMO
from rehab_app.errors import InvalidInputError
from tests.dashboard_helpers import CHROMIUM, CHROMIUM_ARGS, free_port, require_chromium

TOKEN = "kZ3q-Rw8xTv1_Lp6Yb0nJm4Hd9Fs2Gc7Qe5"
PORT = 8123


def request(path: str = "/", host: str = f"127.0.0.1:{PORT}", websocket: bool = False,
            **headers: str) -> Request:
    h = Headers({"Host": host})
    if websocket:
        h["Upgrade"] = "websocket"
    for name, value in headers.items():
        h[name.replace("_", "-")] = value
    return Request(path, h)


def cookie(token: str = TOKEN, port: int = PORT) -> str:
    return f"rehab_app_token_{port}={token}"


@pytest.fixture
def gate() -> Gate:
    return Gate(Access(TOKEN, "127.0.0.1"))


# -- the gate, request by request ---------------------------------------------------------------


def test_a_request_without_the_token_is_refused_with_a_page_that_says_where_the_link_is(gate):
    response = gate.check(request(), PORT)
    assert response.status_code == 403
    assert b"access link" in response.body and b"rehab-app serve" in response.body
    assert response.headers["Cache-Control"] == "no-store"
    assert gate.refused == 1


def test_the_link_sets_a_cookie_and_redirects_to_the_page_without_the_token(gate):
    response = gate.check(request(f"/?websocket=ws%3A%2F%2Fx&token={TOKEN}"), PORT)
    assert response.status_code == 302
    assert response.headers["Location"] == "/?websocket=ws%3A%2F%2Fx"
    set_cookie = response.headers["Set-Cookie"]
    assert set_cookie.startswith(f"{cookie()};")
    assert "HttpOnly" in set_cookie and "SameSite=Strict" in set_cookie
    assert gate.check(request(Cookie=cookie()), PORT) is None
    assert gate.check(request(Cookie=f"other=1; {cookie()}"), PORT) is None


@pytest.mark.parametrize("path", [
    "/\\evil.example", "//evil.example", "/%5Cevil.example", "/%2F%2Fevil.example",
    "/\\/evil.example", "/./\\evil.example", "/a//evil.example", "/%0d%0aSet-Cookie:x",
    "http://evil.example/", "evil.example", "/@evil.example",
])
def test_the_link_redirects_only_to_a_path_of_this_server(gate, path):
    """``/\\evil.example`` is ``//evil.example`` to a browser: another server. Whatever
    the link's path, the redirect stays here (the page, for anything but a plain path)."""
    response = gate.check(request(f"{path}?token={TOKEN}&websocket=ws%3A%2F%2Fx"), PORT)
    assert response.status_code == 302
    assert response.headers["Location"] == "/?websocket=ws%3A%2F%2Fx"


def test_a_plain_path_of_this_server_is_kept_by_the_redirect(gate):
    response = gate.check(request(f"/index.html?token={TOKEN}"), PORT)
    assert response.headers["Location"] == "/index.html"
    response = gate.check(request(f"/assets/x-1.js?token={TOKEN}#frag"), PORT)
    assert response.headers["Location"] == "/assets/x-1.js"


@pytest.mark.parametrize("presented", [
    {"path": "/?token=wrong-token-0123456789"},
    {"path": f"/?token={TOKEN}x"},
    {"Cookie": cookie("wrong-token-0123456789")},
    {"Cookie": cookie(port=PORT + 1)},  # another dashboard's cookie on this host
    {"Cookie": "rehab_app_token_8123"},  # malformed
])
def test_a_wrong_token_or_another_ports_cookie_is_refused(gate, presented):
    assert gate.check(request(**presented), PORT).status_code == 403


@pytest.mark.parametrize("origin", [
    "http://evil.example", "http://127.0.0.2:8123", "http://127.0.0.1:8124", "null",
    "http://localhost:8123",  # another name of this machine is another origin
])
def test_a_websocket_from_another_origin_is_refused_even_with_the_cookie(gate, origin):
    response = gate.check(request(websocket=True, Cookie=cookie(), Origin=origin), PORT)
    assert response.status_code == 403
    assert b"refused: connections from pages of" in response.body


def test_the_pages_own_websocket_and_a_script_with_the_token_go_through(gate):
    page = request(websocket=True, Cookie=cookie(), Origin=f"http://127.0.0.1:{PORT}")
    assert gate.check(page, PORT) is None
    assert gate.check(request(f"/?token={TOKEN}", websocket=True), PORT) is None
    assert gate.check(request(websocket=True), PORT).status_code == 403


@pytest.mark.parametrize("host", ["evil.example:8123", "192.0.2.1:8123", "", "127.0.0.1.nip.io"])
def test_a_loopback_server_answers_only_to_this_machines_names(gate, host):
    """A DNS-rebound name reaching 127.0.0.1 is refused, token or not."""
    assert gate.check(request(f"/?token={TOKEN}", host=host), PORT).status_code == 403


@pytest.mark.parametrize("host", [
    "evil.example@127.0.0.1:8123", "127.0.0.1:8123@evil.example", "user:pw@localhost:8123",
    "127.0.0.1:8123/evil.example", "127.0.0.1:99999", "127.0.0.1:8123:8123", "127.0.0.1:",
    " 127.0.0.1:8123", "127.0.0.1:8123 evil.example", "[::1", "::1:8123", "localhost.",
])
def test_a_host_header_that_is_not_exactly_a_name_and_a_port_is_refused(gate, host):
    """``evil.example@127.0.0.1`` names 127.0.0.1 to a URL parser, but it is no host name:
    nothing but ``name[:port]`` is read as this machine."""
    response = gate.check(request(f"/?token={TOKEN}", host=host), PORT)
    assert response.status_code == 403
    assert b"not a host name" in response.body


def test_a_server_on_the_network_refuses_a_malformed_host_too():
    gate = Gate(Access(TOKEN, "0.0.0.0"))
    for host in ("evil.example@clinic-pc.local:8123", "clinic-pc.local:8123/x", ""):
        assert gate.check(request(host=host, Cookie=cookie()), PORT).status_code == 403
    assert gate.check(request(host="[fe80::1]:8123", Cookie=cookie()), PORT) is None


@pytest.mark.parametrize("host", ["localhost:8123", "127.0.0.1:8123", "[::1]:8123",
                                  "127.0.0.5:8123"])
def test_every_loopback_name_is_this_machine(gate, host):
    assert gate.check(request(f"/?token={TOKEN}", host=host), PORT).status_code == 302


def test_a_server_on_the_network_takes_any_name_but_still_wants_the_token():
    gate = Gate(Access(TOKEN, "0.0.0.0"))
    assert gate.check(request(host="clinic-pc.local:8123", Cookie=cookie()), PORT) is None
    assert gate.check(request(host="clinic-pc.local:8123"), PORT).status_code == 403


def test_without_a_token_other_pages_are_still_refused():
    gate = Gate(Access(None, "127.0.0.1"))
    assert gate.check(request(), PORT) is None
    assert gate.check(request(websocket=True, Origin="http://evil.example"), PORT) is not None
    assert gate.check(request(host="evil.example:8123"), PORT) is not None


def test_no_token_is_refused_off_loopback_and_tokens_are_checked():
    with pytest.raises(InvalidInputError, match="--no-token = True: is only allowed with a "
                                                "loopback --host"):
        Access(None, "0.0.0.0")
    with pytest.raises(InvalidInputError, match="cannot go with --token"):
        Access.from_options("127.0.0.1", token=TOKEN, no_token=True)
    for bad in ("short", "x" * 257, "has space in it 0123", "semi;colon-0123456789", "ü" * 20):
        with pytest.raises(InvalidInputError, match="--token: must be 16–256 characters") \
                as info:
            check_token(bad)
        assert bad not in str(info.value)  # a secret is never echoed
    assert Access.from_options("127.0.0.1", environ={TOKEN_ENV: TOKEN}).token == TOKEN
    with pytest.raises(InvalidInputError, match=TOKEN_ENV):
        Access.from_options("127.0.0.1", environ={TOKEN_ENV: "short"})
    assert not TOKEN.isalnum()
    first = Access.from_options("127.0.0.1", environ={}).token
    second = Access.from_options("127.0.0.1", environ={}).token
    assert first != second and len(first) >= 43  # 256 random bits per launch


@pytest.mark.parametrize("weak", [
    "a" * 16, "a" * 256, "ab" * 20, "abcdefghijklmnop" * 4, "0123456789abcdefghijklmnopqrstuv",
    "aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaab", "azzazaazzaazazazazzazaazzaazazazazzazaazzaazazaz",
    "password-password-password", "t0ken-for-the-tests-0123456789", "Abcdefghijklmnopqrstuvwxyz0",
])
def test_a_chosen_token_that_is_easy_to_guess_is_refused_saying_what_is_required(weak):
    with pytest.raises(InvalidInputError, match="--token: must be hard to guess: at least 128 "
                                                "bits") as info:
        Access.from_options("127.0.0.1", token=weak)
    assert weak not in str(info.value)  # a secret is never echoed
    assert "secrets.token_urlsafe(32)" in str(info.value)
    with pytest.raises(InvalidInputError, match=f"{TOKEN_ENV}: must be hard to guess"):
        Access.from_options("127.0.0.1", environ={TOKEN_ENV: weak})


def test_random_tokens_are_hard_enough_to_guess():
    import random
    import string

    rng = random.Random(7)
    letters_digits = string.ascii_letters + string.digits
    for _ in range(300):
        assert token_bits(new_token()) >= 128
        chosen = "".join(rng.choice(letters_digits) for _ in range(40))
        assert Access.from_options("127.0.0.1", token=chosen).token == chosen
    assert token_bits("a" * 16) < 8 and token_bits("ab" * 50) < 8


@pytest.mark.parametrize(("host", "loopback"), [
    ("127.0.0.1", True), ("127.1.2.3", True), ("::1", True), ("[::1]", True),
    ("localhost", True), ("LOCALHOST", True), ("0.0.0.0", False), ("::", False),
    ("192.168.1.10", False), ("example.com", False), ("", False),
])
def test_is_loopback(host, loopback):
    assert is_loopback(host) is loopback


# -- a real dashboard ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    root = tmp_path_factory.mktemp("access")
    dashboard = Dashboard(port=0, sessions_dir=root / "sessions", runs_dir=root / "runs",
                          tick_hz=0, access=Access(TOKEN, "127.0.0.1"), patient=DEMO)
    yield dashboard
    dashboard.close()


def ws_url(dashboard: Dashboard, query: str = "") -> str:
    return f"ws://127.0.0.1:{dashboard.port}/{query}"


def viser_connect(url: str, **kwargs):
    return connect(url, subprotocols=[f"viser-v{viser.__version__}"], open_timeout=30,
                   max_size=None, **kwargs)


def clients_after(dashboard: Dashboard, seconds: float = 0.5) -> int:
    time.sleep(seconds)
    return len(dashboard.server.get_clients())


def test_a_client_without_the_token_cannot_connect(served):
    before = clients_after(served, 0.0)
    with pytest.raises(InvalidStatus) as info:
        viser_connect(ws_url(served))
    assert info.value.response.status_code == 403
    assert clients_after(served) == before


def test_a_client_with_the_token_connects_and_one_from_another_origin_does_not(served):
    before = clients_after(served, 0.0)
    with pytest.raises(InvalidStatus):
        viser_connect(ws_url(served, f"?token={TOKEN}"),
                      additional_headers={"Origin": "http://evil.example"})
    assert clients_after(served) == before
    with viser_connect(ws_url(served, f"?token={TOKEN}")) as ws:
        ws.recv(timeout=30)  # viser sends the GUI and the scene
        ws.send(msgspec.msgpack.encode(CAMERA_MESSAGE))  # then counts the client as connected
        deadline = time.monotonic() + 30
        while len(served.server.get_clients()) == before and time.monotonic() < deadline:
            time.sleep(0.05)
        assert len(served.server.get_clients()) == before + 1


def test_every_response_forbids_framing(served):
    for headers in ({}, {"Cookie": cookie(port=served.port)}):
        conn = http.client.HTTPConnection("127.0.0.1", served.port, timeout=30)
        conn.request("GET", "/", headers=headers)
        response = conn.getresponse()
        response.read()
        conn.close()
        assert response.status == (200 if headers else 403)
        for name, value in SECURITY_HEADERS.items():
            assert response.getheader(name) == value
        assert "frame-ancestors 'none'" in response.getheader("Content-Security-Policy")


# -- in a browser ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def browser():
    require_chromium()
    playwright_api = pytest.importorskip("playwright.sync_api")
    with playwright_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), headless=True,
                                    args=CHROMIUM_ARGS)
        yield browser
        browser.close()


class _ViserPage(http.server.BaseHTTPRequestHandler):
    """Serves viser's own client, as another origin could."""

    def do_GET(self) -> None:
        from pathlib import Path

        body = (Path(viser.__file__).parent / "client" / "build" / "index.html").read_bytes()
        self.send_response(200)
        self.send_header("Content-Type", "text/html; charset=utf-8")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, *args) -> None:
        pass


@pytest.mark.browser
def test_a_page_of_another_origin_gets_no_connection_even_with_the_cookie(served, browser):
    """viser's client served from ``http://127.0.0.2:<port>`` and pointed at the dashboard
    (``?websocket=``) by a browser that has opened the dashboard's link."""
    other = http.server.ThreadingHTTPServer(("127.0.0.2", free_port()), _ViserPage)
    threading.Thread(target=other.serve_forever, daemon=True).start()
    context = browser.new_context()
    try:
        mine = context.new_page()
        mine.goto(served.link)
        assert mine.url == f"http://127.0.0.1:{served.port}/"
        deadline = time.monotonic() + 60
        while not served.server.get_clients() and time.monotonic() < deadline:
            time.sleep(0.1)
        connected = len(served.server.get_clients())
        assert connected >= 1
        refused = served.gate.refused
        evil = context.new_page()
        evil.goto(f"http://127.0.0.2:{other.server_address[1]}/"
                  f"?websocket=ws://127.0.0.1:{served.port}")
        deadline = time.monotonic() + 60
        while served.gate.refused == refused and time.monotonic() < deadline:
            time.sleep(0.1)
        assert served.gate.refused > refused  # it tried, and was refused
        assert clients_after(served, 2.0) == connected
        tokenless = browser.new_page()
        tokenless.goto(f"http://127.0.0.1:{served.port}/")
        assert "needs its access link" in tokenless.content()
        tokenless.close()
    finally:
        context.close()
        other.shutdown()
