"""Where a tab's plots go: docked left of the 3D view, or stacked under the safety panel.

The choice follows the width of the tab's window in CSS pixels. The page's script
(``static/page.js``) keeps a hidden input of the tab, :data:`WINDOW_WIDTH_LABEL`, at
``window.innerWidth``. Without the script (or until it has reported), the width is
estimated from the 3D view's width, which viser reports with every camera update: that
is in the canvas's device pixels (times the screen's pixel ratio and a rendering scale
viser adapts to the frame rate), right only on a screen of ratio 1. The window is then
that width plus the controls and, while they are docked on the left, the plots.
"""

from __future__ import annotations

import threading

import viser

from rehab_app.dashboard import panels

CONTROLS_WIDTH_PX = 320  # viser's "medium" control width (20 em)
LAYOUTS = (  # (smallest window width, where the plots go, their width or height)
    (1200, "left", 440),
    (960, "left", 320),
    (0, "stacked", 270),
)
"""The plots beside the 3D view while it keeps 320 px or more (440 in a window 1200 px
wide); narrower windows stack them under the safety panel."""

Placement = tuple[str, int]  # where the plots go ("left" or "stacked"), their width or height

WINDOW_WIDTH_LABEL = "Window width (px)"
"""The hidden input's label, by which the page's script finds it (the same text there)."""
MAX_WINDOW_PX = 100_000


def placement_for_window(window_px: int) -> Placement:
    """The plots' placement in a window ``window_px`` CSS pixels wide."""
    return next((where, size) for least, where, size in LAYOUTS if window_px >= least)


def placement_for(canvas_px: int, current: Placement) -> Placement:
    """The plots' placement for a 3D view ``canvas_px`` wide while they are at ``current``."""
    beside = current[1] if current[0] == "left" else 0
    return placement_for_window(canvas_px + CONTROLS_WIDTH_PX + beside)


def window_width(text: str) -> int | None:
    """The page's report of its width, or ``None`` for anything but a plausible width."""
    text = text.strip()
    if not (text.isascii() and text.isdigit()) or not 0 < int(text) <= MAX_WINDOW_PX:
        return None
    return int(text)


class WindowLayout:
    """The placement of one tab's plot panel, kept up with its window's width."""

    def __init__(self, plots: viser.PanelHandle, safety: viser.PanelHandle) -> None:
        self.plots = plots
        self.safety = safety
        self.placement: Placement = LAYOUTS[0][1:]
        self.window_px: int | None = None  # as the page reports it
        self._lock = threading.Lock()  # viser calls back from its thread pool

    def follow(self, camera: viser.CameraHandle) -> None:
        """Estimate from the 3D view's width now and on every later report, until the page
        reports its own width. Call it as soon as the plot panel exists: docking it resizes
        the 3D view, and the browser's report of that may come while the rest of the tab
        is still being built. viser connects a tab on its first report, so ``camera``
        always holds one; the latest is used here in case it came before the callback."""
        camera.on_update(lambda camera: self._canvas(camera.image_width))
        self._canvas(camera.image_width)

    def listen(self, gui: viser.GuiApi, folder: viser.GuiFolderHandle) -> None:
        """Add the input the page's script reports the window's width in (in ``folder``;
        the script hides it)."""
        with folder:
            report = gui.add_text(WINDOW_WIDTH_LABEL, initial_value="")
        report.on_update(lambda event: self._window(report.value))

    def _canvas(self, canvas_px: int) -> None:
        with self._lock:
            if self.window_px is None:
                self._place(placement_for(canvas_px, self.placement))

    def _window(self, text: str) -> None:
        width = window_width(text)
        if width is None:
            return
        with self._lock:
            self.window_px = width
            self._place(placement_for_window(width))

    def _place(self, wanted: Placement) -> None:
        if wanted == self.placement:
            return
        self.placement = wanted
        where, size = wanted
        if where == "left":
            self.plots.dock_left()
            self.plots.set_width(size)
        else:
            self.plots.dock_below(self.safety)
            self.plots.set_height(size)
        self.safety.set_height(panels.SAFETY_PANEL_HEIGHT_PX)
