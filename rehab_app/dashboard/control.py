"""Who drives the arm from the dashboard, and the emergency stop's latch.

- **One operator, any number of viewers.** Each browser tab is a client. A tab that
  connects while nobody operates becomes the operator; every other tab watches. Only the
  operator edits, starts, pauses, stops and acknowledges; every tab can press the
  emergency stop. A viewer takes control at once if there is no operator; otherwise the
  operator is asked and either hands over or keeps control; an operator who does not
  answer within :data:`TAKEOVER_TIMEOUT_S` (the screen left unattended) hands over.
- **The watchdog.** A screen that is connected is not yet alive: a frozen tab, a
  suspended laptop or a pulled cable keep the socket open for a while. The page's script
  proves it is alive with a heartbeat (:mod:`rehab_app.dashboard.heartbeat`), and each
  tab's last sign of life is kept: its heartbeat, or, before the first, when it connected
  (the grace a page needs to load). While a session runs, the time since the operator
  left, or since the operator's last sign of life, is counted; past the session's
  ``operator_timeout_s`` the dashboard stops the session (:meth:`Control.watchdog`), saying
  which. A viewer's heartbeat keeps nothing alive but that viewer.
- **The emergency stop latches.** Pressing it (with or without a session) latches a
  state that only the operator can clear, with **Acknowledge emergency stop**, once the
  arm is at rest: until then nothing can be started.

Plain logic with the time passed in: :class:`rehab_app.dashboard.state.DashboardState`
calls it under its lock and turns refusals into messages.
"""

from __future__ import annotations

import dataclasses
import threading

from rehab_app.errors import SessionStateError

TAKEOVER_TIMEOUT_S = 10.0
"""An operator who does not answer a request for control within this long hands over."""

SILENT_WARNING_S = 1.5
"""An operator screen silent this long (three heartbeats missed) is shown as not
responding to the other screens."""

GONE = "no operator screen connected"
SILENT = "operator screen not responding"


def client_name(client_id: int | None) -> str:
    """How a tab is named in messages and in the record."""
    return "this computer" if client_id is None else f"screen {client_id + 1}"


@dataclasses.dataclass(frozen=True)
class Latch:
    """The emergency stop was pressed, by ``by`` (a client, or ``None``), at ``t``
    (monotonic seconds)."""

    t: float
    by: int | None


@dataclasses.dataclass(frozen=True)
class Takeover:
    """``by`` asked the operator for control at ``t``."""

    by: int
    t: float


class Control:
    """The operator, the viewers, a pending request for control, the latch."""

    def __init__(self) -> None:
        self.clients: list[int] = []
        self.operator: int | None = None
        self.takeover: Takeover | None = None
        self.latch: Latch | None = None
        self.operator_left_at: float | None = None
        """When the last operator tab left (monotonic s); ``None`` while one is connected."""
        self.seen: dict[int, float] = {}
        """Each connected tab's last sign of life (monotonic s): its last heartbeat, or
        when it connected."""
        self._seen_lock = threading.Lock()  # heartbeats do not wait for the state's lock

    # -- tabs ---------------------------------------------------------------------------------

    def connect(self, client: int, now: float) -> bool:
        """A tab connected; returns whether it became the operator (nobody operated)."""
        if client not in self.clients:
            self.clients.append(client)
            self.alive(client, now)
        if self.operator is None:
            self._hand_to(client)
            return True
        return False

    def disconnect(self, client: int, now: float) -> None:
        if client in self.clients:
            self.clients.remove(client)
        with self._seen_lock:
            self.seen.pop(client, None)
        if self.takeover is not None and self.takeover.by == client:
            self.takeover = None
        if self.operator == client:
            pending = self.takeover
            self.operator = None
            self.takeover = None
            self.operator_left_at = now
            if pending is not None and pending.by in self.clients:
                self._hand_to(pending.by)  # it asked, and is there

    def alive(self, client: int, now: float) -> None:
        """A sign of life from ``client`` (its heartbeat): safe to call without the
        state's lock, from any thread; a tab that is not connected is ignored."""
        with self._seen_lock:
            if client in self.clients:
                self.seen[client] = max(now, self.seen.get(client, now))

    def is_operator(self, client: int | None) -> bool:
        """``None`` is a caller that is not a browser (a test, a script): always allowed."""
        return client is None or client == self.operator

    def check(self, client: int | None, what: str) -> None:
        """Raise :class:`SessionStateError` unless ``client`` may ``what``."""
        if not self.is_operator(client):
            who = ("nobody" if self.operator is None
                   else client_name(self.operator))
            raise SessionStateError(
                f"only the operator can {what}: {who} operates; press Take control first")

    # -- control ------------------------------------------------------------------------------

    def take_control(self, client: int, now: float) -> bool:
        """``client`` asks for control: granted at once (``True``) if nobody operates,
        else the operator is asked (``False``; see :meth:`answer`)."""
        if client == self.operator:
            return True
        if client not in self.clients:
            raise SessionStateError(f"{client_name(client)} is not connected")
        if self.operator is None:
            self._hand_to(client)
            return True
        self.takeover = Takeover(client, now)
        return False

    def answer(self, operator: int, hand_over: bool, asked: int | None = None) -> int | None:
        """The operator's answer to the pending request; returns the new operator if
        control passed. ``asked`` is the tab the operator was asked about: an answer to a
        request that another one has replaced since is ignored."""
        pending = self.takeover
        if pending is None or operator != self.operator:
            return None
        if asked is not None and pending.by != asked:
            return None
        self.takeover = None
        if hand_over and pending.by in self.clients:
            self._hand_to(pending.by)
            return pending.by
        return None

    def expire(self, now: float) -> int | None:
        """A request the operator left unanswered for :data:`TAKEOVER_TIMEOUT_S` is
        granted; returns the new operator if so."""
        pending = self.takeover
        if pending is None or now - pending.t < TAKEOVER_TIMEOUT_S:
            return None
        self.takeover = None
        if pending.by in self.clients:
            self._hand_to(pending.by)
            return pending.by
        return None

    def _hand_to(self, client: int) -> None:
        self.operator = client
        self.operator_left_at = None
        self.takeover = None

    # -- the watchdog -------------------------------------------------------------------------

    def without_operator_s(self, now: float) -> float | None:
        """How long no operator tab has been connected, or ``None`` if one is."""
        if self.operator is not None or self.operator_left_at is None:
            return None
        return now - self.operator_left_at

    def operator_silent_s(self, now: float) -> float | None:
        """How long the operator tab has given no sign of life, or ``None`` if none
        operates."""
        operator = self.operator
        if operator is None:
            return None
        with self._seen_lock:
            seen = self.seen.get(operator)
        return 0.0 if seen is None else max(0.0, now - seen)

    def watchdog(self, now: float, timeout_s: float) -> str | None:
        """Why a running session must stop now (the operator left, or its screen has
        been silent, for ``timeout_s``), or ``None``."""
        gone = self.without_operator_s(now)
        if gone is not None and gone >= timeout_s:
            return f"{GONE} for {timeout_s:g} s"
        silent = self.operator_silent_s(now)
        if silent is not None and silent >= timeout_s:
            return f"{SILENT} for {timeout_s:g} s"
        return None

    def watchdog_expired(self, now: float, timeout_s: float) -> bool:
        return self.watchdog(now, timeout_s) is not None

    # -- the emergency stop -------------------------------------------------------------------

    def press_emergency_stop(self, client: int | None, now: float) -> None:
        """Latch (the first press counts; later ones change nothing)."""
        if self.latch is None:
            self.latch = Latch(now, client)

    def acknowledge(self, client: int | None, arm_at_rest: bool) -> None:
        """Clear the latch (the operator, once the arm is at rest)."""
        if self.latch is None:
            return
        self.check(client, "acknowledge the emergency stop")
        if not arm_at_rest:
            raise SessionStateError("the arm is still being stopped: acknowledge once it "
                                    "is at rest")
        self.latch = None

    def check_can_start(self) -> None:
        if self.latch is not None:
            raise SessionStateError("the emergency stop was pressed: press Acknowledge "
                                    "emergency stop before starting again")


__all__ = ["GONE", "SILENT", "SILENT_WARNING_S", "TAKEOVER_TIMEOUT_S", "Control", "Latch",
           "Takeover", "client_name"]
