"""The emergency stop on every screen the page allows: a phone upright and on its side,
a portrait tablet of pixel ratio 2 and a 1024 × 768 window. The stop is found by its
bounding box inside the viewport, and it is what a press at its centre reaches (nothing
covers it); pressing it latches the emergency stop. Screenshots go to
``test-artifacts/``.
"""

from __future__ import annotations

import pytest

from tests.browser import ESTOP, expect, screenshot
from tests.dashboard_helpers import wait_until
from tests.test_dashboard_browser import browser, first_state, inside, live, open_page

pytestmark = [pytest.mark.browser, pytest.mark.slow]

__all__ = ["browser", "first_state", "live"]  # fixtures

SCREENS = {  # name: (width, height, pixel ratio)
    "phone": (390, 844, 3.0),
    "phone-landscape": (844, 390, 3.0),
    "small-phone": (320, 568, 2.0),
    "low-window": (1366, 480, 1.0),
    "low-1024": (1024, 480, 1.0),
    "tablet-portrait": (768, 1024, 2.0),
    "1024x768": (1024, 768, 1.0),
}


def unclipped(page) -> float:
    """The fraction of the emergency stop's area that no scrolled ancestor cuts off."""
    return page.evaluate("""(name) => {
        const b = Array.from(document.querySelectorAll('button'))
            .find(e => e.textContent.includes(name));
        const r = b.getBoundingClientRect();
        let [l, t, rt, bt] = [r.left, r.top, r.right, r.bottom];
        if (getComputedStyle(b).position !== 'fixed') {
            for (let n = b.parentElement; n; n = n.parentElement) {
                const s = getComputedStyle(n);
                if (s.overflow === 'visible' && s.overflowY === 'visible') continue;
                const c = n.getBoundingClientRect();
                [l, t] = [Math.max(l, c.left), Math.max(t, c.top)];
                [rt, bt] = [Math.min(rt, c.right), Math.min(bt, c.bottom)];
                if (s.position === 'fixed') break;
            }
        }
        return Math.max(0, rt - l) * Math.max(0, bt - t) / (r.width * r.height);
    }""", "Emergency stop")


def reaches(page, box) -> bool:
    """Whether a press at the centre of ``box`` lands on the emergency stop."""
    return page.evaluate(
        "([x, y, name]) => !!document.elementFromPoint(x, y)?.closest('button')"
        "?.textContent.includes(name)",
        [box["x"] + box["width"] / 2, box["y"] + box["height"] / 2, "Emergency stop"])


@pytest.mark.parametrize("screen", list(SCREENS))
def test_the_emergency_stop_is_in_view_and_pressable_without_scrolling(browser, live, screen):
    width, height, scale = SCREENS[screen]
    viewport = {"width": width, "height": height}
    page = open_page(browser, live, viewport, scale)
    try:
        estop = page.get_by_role("button", name=ESTOP)
        wait_until(lambda: inside(estop.bounding_box(), viewport),
                   what=f"the emergency stop inside {width}×{height}")
        box = estop.bounding_box()
        assert box["height"] >= 44, "large enough for a finger"
        covering = page.evaluate("([x, y]) => document.elementFromPoint(x, y)?.outerHTML"
                                 ".slice(0, 200)", [box["x"] + box["width"] / 2,
                                                    box["y"] + box["height"] / 2])
        assert reaches(page, box), f"nothing covers the emergency stop: {covering}"
        assert unclipped(page) > 0.99, "no scroll area cuts it"
        screenshot(page, f"dashboard-estop-{screen}.png")
        estop.click(timeout=5_000)
        wait_until(lambda: live.state.latch is not None, what="the emergency stop")
        expect(page.get_by_text("Acknowledge to continue", exact=False).first).to_be_visible()
    finally:
        page.close()
