"""What the browser tests share: Chromium launched by Playwright, a dashboard page
opened and ready, and finding and filling its controls by their labels.

Importing this skips the importing test module when Playwright is not installed.
"""

from __future__ import annotations

import os
import pathlib
import signal

import pytest

from tests.dashboard_helpers import (
    ARTIFACTS,
    CHROMIUM,
    CHROMIUM_ARGS,
    require_chromium,
    wait_until,
)

playwright_api = pytest.importorskip("playwright.sync_api")
expect = playwright_api.expect
expect.set_options(timeout=30_000)

ESTOP = "Emergency stop (Esc)"
LAG_FAULT_S = 5.0
"""The test rigs tolerate a starved loop: software-rendering Chromium tabs take both cores
of a small machine (loop timing is measured without browsers elsewhere)."""


def launch(p):
    """Debian's Chromium, headless (skips without it)."""
    require_chromium()
    return p.chromium.launch(executable_path=str(CHROMIUM), headless=True,
                             args=CHROMIUM_ARGS)


def open_page(browser, link: str, viewport: dict[str, int], scale: float = 1.0):
    """A new page on the dashboard at ``link``, once its emergency stop is there
    (``scale``: the screen's pixel ratio, 2 on most tablets)."""
    page = browser.new_page(viewport=viewport, device_scale_factor=scale)
    page.goto(link)
    expect(page.get_by_role("button", name=ESTOP)).to_be_enabled(timeout=60_000)
    webgl = page.locator(".mantine-Notification-root").filter(has_text="Software WebGL")
    if webgl.count():
        webgl.get_by_role("button").click()
    return page


def button(scope, name: str):
    return scope.get_by_role("button", name=name, exact=True)


def field(scope, label: str):
    """An input by its label (role queries skip the hidden tab)."""
    return scope.get_by_role("textbox", name=label, exact=True)


def click_until(target, done, what: str, timeout_s: float = 10.0) -> None:
    """Click ``target`` until the server shows ``done()`` within ``timeout_s`` (a click on
    a page that has just loaded, or during a panel's opening animation, can be lost:
    it is clicked once more)."""
    for attempt in range(2):
        target.click()
        try:
            wait_until(done, timeout_s, what=what)
            return
        except AssertionError:
            if attempt:
                raise


def type_into(scope, label: str, text: str) -> None:
    box = field(scope, label)
    box.fill(text)
    box.press("Tab")


def screenshot(page, name: str) -> None:
    """Save a screenshot once folder and tab animations have finished."""
    page.wait_for_function("() => document.getAnimations().length === 0")
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / name))


# -- the browser's processes --------------------------------------------------------------------


def _children() -> dict[int, list[int]]:
    """Every process's children, from /proc."""
    children: dict[int, list[int]] = {}
    for entry in pathlib.Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:  # the parent is the 2nd field after the command's closing parenthesis
            parent = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue  # gone meanwhile
        children.setdefault(parent, []).append(int(entry.name))
    return children


def process_tree(root: int) -> set[int]:
    """``root`` and all its descendants."""
    children, found, todo = _children(), set(), [root]
    while todo:
        pid = todo.pop()
        if pid not in found:
            found.add(pid)
            todo.extend(children.get(pid, ()))
    return found


def launch_own(browser):
    """Another Chromium, of the same Playwright as ``browser``, and the process id of its
    main process (found as the one process started by the launch whose parent was not)."""
    before = process_tree(os.getpid())
    other = browser.browser_type.launch(executable_path=str(CHROMIUM), headless=True,
                                        args=CHROMIUM_ARGS)
    new = process_tree(os.getpid()) - before
    children = _children()
    roots = [pid for pid in new if not any(pid in children.get(p, ()) for p in new)]
    if len(roots) != 1:
        other.close()
        raise AssertionError(f"cannot tell the new browser's process among {sorted(new)}")
    return other, roots[0]


def signal_tree(root: int, signum: signal.Signals) -> set[int]:
    """Send ``signum`` to ``root`` and its descendants (a suspended or resumed machine);
    returns the processes signalled."""
    tree = process_tree(root)
    for pid in tree:
        try:
            os.kill(pid, signum)
        except ProcessLookupError:
            pass
    return tree
