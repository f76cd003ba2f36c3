"""Where a tab's plots go: docked left of the 3D view, or stacked under the safety panel.

The choice follows the width of the tab's window, which the browser tells only indirectly:
viser reports the 3D view's width with every camera update (on connecting, on each resize
of the view). The window is that width plus the controls and, while they are docked on
the left, the plots.
"""

from __future__ import annotations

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


def placement_for(canvas_px: int, current: Placement) -> Placement:
    """The plots' placement for a 3D view ``canvas_px`` wide while they are at ``current``."""
    window = canvas_px + CONTROLS_WIDTH_PX + (current[1] if current[0] == "left" else 0)
    return next((where, size) for least, where, size in LAYOUTS if window >= least)


class WindowLayout:
    """The placement of one tab's plot panel, kept up with its window's width."""

    def __init__(self, plots: viser.PanelHandle, safety: viser.PanelHandle) -> None:
        self.plots = plots
        self.safety = safety
        self.placement: Placement = LAYOUTS[0][1:]

    def follow(self, camera: viser.CameraHandle) -> None:
        """Arrange on every report of the browser (the first comes on connecting; docking
        the plots resizes the 3D view, which brings another)."""
        camera.on_update(lambda camera: self.arrange(camera.image_width))

    def arrange(self, canvas_px: int) -> None:
        """Place the plots for a 3D view ``canvas_px`` wide (see :data:`LAYOUTS`)."""
        wanted = placement_for(canvas_px, self.placement)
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
