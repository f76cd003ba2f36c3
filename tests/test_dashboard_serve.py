"""``rehab-app serve`` as a user runs it (the README's first command): a subprocess that
prints its URL, serves viser's page, binds loopback by default, and stops cleanly on Ctrl-C."""

from __future__ import annotations

import os
import pathlib
import queue
import re
import signal
import socket
import subprocess
import sys
import threading
import urllib.error
import urllib.parse
import urllib.request

import pytest

from tests.conftest import interactive_signals
from tests.dashboard_helpers import REPO, free_port, listening_addresses, sessions_folder

SCRIPT = pathlib.Path(sys.executable).with_name("rehab-app")
URL = re.compile(r"rehab_app dashboard: (http://\S+)")


def port_of(link: str) -> int:
    return urllib.parse.urlsplit(link).port


def open_link(link: str):
    """Open ``link`` as a browser does: follow the redirect, keeping the cookie it sets."""
    opener = urllib.request.build_opener(urllib.request.HTTPCookieProcessor())
    return opener.open(link, timeout=30)
START_TIMEOUT_S = 60.0


class Served:
    """``rehab-app serve …`` running in a subprocess, its output read line by line."""

    def __init__(self, *args: str, env: dict[str, str] | None = None) -> None:
        command = [str(SCRIPT)] if SCRIPT.exists() else [sys.executable, "-m", "rehab_app.cli"]
        self.proc = subprocess.Popen(
            [*command, "serve", *args], cwd=REPO, stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})},
            preexec_fn=interactive_signals(),
        )
        self.lines: queue.Queue[str] = queue.Queue()
        self.stdout: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.stdout.append(line)
            self.lines.put(line)

    def url(self) -> str:
        """Wait for the printed URL."""
        while True:
            try:
                line = self.lines.get(timeout=START_TIMEOUT_S)
            except queue.Empty:
                raise AssertionError(f"no URL printed: {''.join(self.stdout)}") from None
            match = URL.search(line)
            if match:
                return match.group(1)

    def interrupt(self) -> tuple[int, str, str]:
        """Ctrl-C; the exit code, stdout and stderr."""
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(timeout=60)  # stdout stays with the reader thread
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
        assert self.proc.stderr is not None
        stderr = self.proc.stderr.read()
        self._reader.join(timeout=10)
        return self.proc.returncode, "".join(self.stdout), stderr


@pytest.fixture
def folders(tmp_path) -> list[str]:
    return ["--sessions", str(sessions_folder(tmp_path)), "--runs", str(tmp_path / "runs")]


@pytest.mark.slow
def test_serve_prints_its_url_serves_the_page_and_stops_cleanly_on_ctrl_c(folders):
    port = free_port()
    served = Served("--port", str(port), *folders)
    try:
        url = served.url()
        assert re.fullmatch(rf"http://127\.0\.0\.1:{port}/\?token=[\w-]{{43}}", url), url
        with open_link(url) as response:  # redirected, with the cookie
            page = response.read().decode("utf-8", "replace")
        assert response.status == 200 and "<title>rehab_app</title>" in page
        assert response.url == f"http://127.0.0.1:{port}/"  # the token is not left in the bar
        with pytest.raises(urllib.error.HTTPError) as refused:
            urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=30)
        assert refused.value.code == 403 and b"access link" in refused.value.read()
        assert listening_addresses(port) == {"127.0.0.1"}, "loopback only by default"
    finally:
        code, stdout, stderr = served.interrupt()
    assert code == 0, stderr
    assert "dashboard stopped" in stdout
    assert "Traceback" not in stderr and "Traceback" not in stdout
    assert "warning" not in stderr.lower()


@pytest.mark.slow
def test_serve_reports_the_port_it_really_got(folders):
    served = Served("--port", "0", *folders)
    try:
        url = served.url()
        port = port_of(url)
        assert port > 0 and listening_addresses(port) == {"127.0.0.1"}
    finally:
        code, _, stderr = served.interrupt()
    assert code == 0, stderr


@pytest.mark.slow
def test_a_busy_port_is_skipped_and_the_url_says_which_port_it_got(folders):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        taken = busy.getsockname()[1]
        served = Served("--port", str(taken), *folders)
        try:
            url = served.url()
            port = port_of(url)
            assert port != taken and listening_addresses(port) == {"127.0.0.1"}
            with open_link(url) as response:
                assert response.status == 200
        finally:
            code, _, stderr = served.interrupt()
    assert code == 0, stderr


@pytest.mark.slow
def test_serving_on_all_interfaces_warns_and_still_wants_the_token(folders):
    served = Served("--host", "0.0.0.0", "--port", str(free_port()), *folders)
    try:
        url = served.url()
        port = port_of(url)
        assert "0.0.0.0" in listening_addresses(port)
        assert "?token=" in url
        with pytest.raises(urllib.error.HTTPError) as refused:
            urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=30)
        assert refused.value.code == 403
    finally:
        code, _, stderr = served.interrupt()
    assert code == 0, stderr
    assert "warning: listening on 0.0.0.0" in stderr and "not encrypted" in stderr


@pytest.mark.slow
def test_the_token_can_be_chosen_in_the_environment_or_switched_off_on_loopback(folders):
    token = "clinic-Xq4vR9tL2mB7wK3zN8pF5jD1hS6gY0c"
    served = Served("--port", "0", *folders, env={"REHAB_APP_TOKEN": token})
    try:
        url = served.url()
        assert url.endswith(f"/?token={token}")
        with open_link(url) as response:
            assert response.status == 200
    finally:
        code, _, stderr = served.interrupt()
    assert code == 0, stderr
    served = Served("--port", "0", "--no-token", *folders)
    try:
        url = served.url()
        assert "token" not in url
        with urllib.request.urlopen(url, timeout=30) as response:
            assert response.status == 200
    finally:
        code, _, stderr = served.interrupt()
    assert code == 0, stderr


@pytest.mark.parametrize(("args", "expected"), [
    (["--host", "0.0.0.0", "--no-token"], "--no-token = True: is only allowed with a loopback"),
    pytest.param(["--token", "short"], "--token: must be 16–256 characters",
                 marks=pytest.mark.slow),
    pytest.param(["--token", "a" * 16], "--token: must be hard to guess: at least 128 bits",
                 marks=pytest.mark.slow),
    pytest.param(["--token", "a-long-enough-token", "--no-token"],
                 "--no-token = True: cannot go with", marks=pytest.mark.slow),
])
def test_unsafe_or_malformed_token_options_are_one_line_of_error(folders, args, expected):
    proc = subprocess.run([sys.executable, "-m", "rehab_app.cli", "serve", "--port", "0", *args,
                           *folders], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith(f"rehab-app: error: {expected}"), proc.stderr
    assert proc.stderr.count("\n") == 1


@pytest.mark.slow
def test_a_host_that_cannot_be_bound_is_one_line_of_error(folders):
    proc = subprocess.run(
        [sys.executable, "-m", "rehab_app.cli", "serve", "--host", "203.0.113.7",
         "--port", "0", *folders], cwd=REPO, capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 2
    assert proc.stderr.startswith("rehab-app: error: --host = '203.0.113.7'")
    assert "Traceback" not in proc.stderr
