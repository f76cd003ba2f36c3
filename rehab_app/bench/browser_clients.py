"""Headless Chromium tabs on the dashboard, run in their own process by the live benchmark.

``python -m rehab_app.bench.browser_clients URL N`` opens ``N`` tabs of Debian's Chromium
(``/usr/bin/chromium``, driven by Playwright) on the dashboard's page, waits until each has
drawn the 3D view, prints ``connected N`` and keeps them rendering until its standard input
is closed; then it prints one JSON line. Each tab renders WebGL in software, as a
machine without a graphics card does. :class:`rehab_app.bench.live.ClientProcess` runs it.
"""

from __future__ import annotations

import json
import sys

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync"]


def main(url: str, n: int) -> None:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        pages = []
        for _ in range(n):
            page = browser.new_page(viewport={"width": 1280, "height": 720})
            page.goto(url)
            pages.append(page)
        for page in pages:
            page.wait_for_function("() => window.__viserSceneTree !== undefined", timeout=120_000)
        print(f"connected {n}", flush=True)
        sys.stdin.read()  # until the benchmark closes our input
        browser.close()
    print(json.dumps({"tabs": n}), flush=True)


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]))
