"""The operator screen's proof that it is alive: a heartbeat from the page.

A websocket that is open says little: a frozen tab, a suspended laptop or a pulled cable
keep it open until TCP gives up, minutes later, and the ``websockets`` library answers the
protocol's pings by itself. So the page's script (``static/page.js``) sends a heartbeat
every :data:`HEARTBEAT_PERIOD_S`: a new value in a hidden input of the tab,
:data:`HEARTBEAT_LABEL`, and the watchdog (:mod:`rehab_app.dashboard.control`) counts from
the operator's last one.

Two things keep the heartbeat honest and steady:

- it is timed in a worker of its own but sent from the page's main thread, so a page
  whose script is stuck sends none; and it is handed straight to the worker that holds
  viser's websocket, not through viser's input throttle, which keeps only the newest of
  the messages it holds back (a heartbeat there could replace a keystroke or a click);
- a worker's timer is not slowed in a hidden tab, where the page's own timers run at
  most once a second, and once a minute after five minutes hidden.

Here, the heartbeat is taken on viser's event loop (an ``async`` callback), never queued
behind the GUI callbacks of the thread pool.
"""

from __future__ import annotations

from collections.abc import Callable

import viser

HEARTBEAT_LABEL = "Screen heartbeat"
"""The hidden input's label, by which the page's script finds it (the same text there)."""

HEARTBEAT_PERIOD_S = 0.5
"""How often the page sends its heartbeat (``HEARTBEAT_MS`` in ``static/page.js``): ten
in the device's watchdog time of 5 s, and still two in the shortest a session may set."""


def listen(gui: viser.GuiApi, folder: viser.GuiFolderHandle,
           beat: Callable[[], None]) -> viser.GuiTextHandle:
    """Add the input the page's heartbeat comes in (in ``folder``; the script hides it);
    ``beat`` is called on each."""
    with folder:
        handle = gui.add_text(HEARTBEAT_LABEL, initial_value="")

    async def on_beat(event: viser.GuiEvent) -> None:
        beat()

    handle.on_update(on_beat)
    return handle


__all__ = ["HEARTBEAT_LABEL", "HEARTBEAT_PERIOD_S", "listen"]
