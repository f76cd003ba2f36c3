"""The operator screen's heartbeat (:mod:`rehab_app.dashboard.heartbeat`): the page's
script and the dashboard agree on it, and a tab's heartbeats are what keep it alive.

The watchdog's logic is tested in ``test_dashboard_control.py``; a silent but connected
client in ``test_dashboard_server.py``; a suspended Chromium in
``test_dashboard_browser.py``.
"""

from __future__ import annotations

import re
import time

import pytest

from rehab_app.dashboard.heartbeat import HEARTBEAT_LABEL, HEARTBEAT_PERIOD_S
from rehab_app.dashboard.page import STATIC, page_html
from rehab_app.safety import SafetyConfig
from tests.dashboard_helpers import Tab, dashboard_with_tabs, wait_until

SCRIPT = (STATIC / "page.js").read_text(encoding="utf-8")


def test_the_page_sends_the_heartbeat_the_dashboard_listens_for():
    assert f'const HEARTBEAT = "{HEARTBEAT_LABEL}";' in SCRIPT
    (period_ms,) = re.findall(r"const HEARTBEAT_MS = (\d+);", SCRIPT)
    assert int(period_ms) == round(HEARTBEAT_PERIOD_S * 1000)
    assert SCRIPT in page_html().decode("utf-8")


def test_the_heartbeat_comes_at_least_twice_in_the_shortest_watchdog_time():
    shortest = SafetyConfig.model_fields["operator_timeout_s"].metadata
    least = min(m.ge for m in shortest if getattr(m, "ge", None) is not None)
    assert HEARTBEAT_PERIOD_S <= least / 2


@pytest.mark.slow
def test_a_tabs_heartbeats_are_its_signs_of_life_and_a_silent_tab_has_none(tmp_path):
    with dashboard_with_tabs(tmp_path, tabs=1) as (dashboard, tab):
        control = dashboard.state.control
        wait_until(lambda: tab.beats >= 3, what="three heartbeats")
        first = control.seen[tab.client_id]
        wait_until(lambda: control.seen[tab.client_id] > first, what="the next heartbeat")
        silent = Tab(dashboard, heartbeat=False)
        try:
            since = control.seen[silent.client_id]
            time.sleep(4 * HEARTBEAT_PERIOD_S)
            assert control.seen[silent.client_id] == since, "connected is not alive"
            assert control.seen[tab.client_id] > since
        finally:
            silent.close()
        assert silent.client_id not in control.seen
