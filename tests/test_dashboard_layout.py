"""Where the plots go for a window's width (the browser test sees it on real pages)."""

from __future__ import annotations

import pytest

from rehab_app.dashboard.layout import (
    CONTROLS_WIDTH_PX,
    LAYOUTS,
    placement_for,
    placement_for_window,
    window_width,
)

WIDE, NARROW, STACKED = (row[1:] for row in LAYOUTS)


def canvas(window_px: int, placement) -> int:
    """The 3D view's width in a window ``window_px`` wide with the plots at ``placement``."""
    beside = placement[1] if placement[0] == "left" else 0
    return window_px - CONTROLS_WIDTH_PX - beside


@pytest.mark.parametrize("window, wanted", [(1920, WIDE), (1280, WIDE), (1200, WIDE),
                                            (1199, NARROW), (1024, NARROW), (960, NARROW),
                                            (959, STACKED), (768, STACKED), (390, STACKED)])
@pytest.mark.parametrize("current", [WIDE, NARROW, STACKED], ids=["wide", "narrow", "stacked"])
def test_the_placement_depends_on_the_window_not_on_the_current_one(window, wanted, current):
    assert placement_for(canvas(window, current), current) == wanted
    assert placement_for_window(window) == wanted


@pytest.mark.parametrize("text, width", [("768", 768), (" 1280 ", 1280), ("1", 1),
                                         ("100000", 100000), ("", None), ("0", None),
                                         ("-5", None), ("12.5", None), ("wide", None),
                                         ("100001", None), ("1e3", None), ("²", None),
                                         ("٣٠٠", None)])
def test_only_a_plausible_width_from_the_page_is_taken(text, width):
    assert window_width(text) == width


def test_the_3d_view_keeps_320_px_or_more_beside_the_plots():
    for least, where, size in LAYOUTS:
        if where == "left":
            assert canvas(least, (where, size)) >= 320
