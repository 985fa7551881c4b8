"""Who may switch the intruder's pump on: the claim session and its checks (ROS-free).

Decision 008. The controller claims the pump at arm (``pump/claim``), proves it is alive and
armed with a heartbeat (``controller/heartbeat``, :mod:`sgi_common.control.pump_claim`), and
releases the claim at disarm. :class:`PumpAuthority` is the bridge's book of that session,
time-injected (``now_s`` is the host's monotonic clock) so every rule is unit-tested here:

- a claim is granted when no live session exists and ``pump/command`` has publishers of at
  most one node; it returns a new random session id;
- a session lives while heartbeats with its id and ``armed`` true arrive within
  ``heartbeat_timeout_s`` (a claim is given that long for its first heartbeat);
- a nonzero duty is accepted only while a session lives AND every publisher of
  ``pump/command`` belongs to the claimant's node (the node the heartbeat names; before the
  first heartbeat, the single publishing node) AND the DDS layer has matched no more writers
  than the ROS graph shows (a writer the graph does not list yet could be anyone's);
- a duty of 0 is always accepted: switching the pump off is never refused.

It does not authenticate: a process that takes the controller's node name on the same domain,
or anything with raw DDS access, passes these checks (there is no DDS security here).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
import secrets

from sgi_common.control.pump_claim import PumpHeartbeat

#: Refusal reasons of nonzero commands (the keys of :attr:`PumpAuthority.refused`).
NOT_CLAIMED = 'not_claimed'
FOREIGN_PUBLISHER = 'foreign_publisher'
GRAPH_UNSETTLED = 'graph_unsettled'


@dataclass(slots=True)
class Session:
    """One claim: its id, the claimant node once a heartbeat named it, times (monotonic s)."""

    session_id: str
    claimed_s: float
    node: str | None = None
    last_heartbeat_s: float | None = None


@dataclass(frozen=True, slots=True)
class SessionEnd:
    """A session that ended: which, and why (for the log line and the pump-off)."""

    session_id: str
    node: str | None
    reason: str


class PumpAuthority:
    """The bridge's pump session: claim, heartbeat, release, expiry and the command check."""

    def __init__(self, heartbeat_timeout_s: float) -> None:
        if not heartbeat_timeout_s > 0:
            raise ValueError(f'heartbeat_timeout_s {heartbeat_timeout_s!r} must be > 0')
        self.heartbeat_timeout_s = float(heartbeat_timeout_s)
        self.session: Session | None = None
        #: Nonzero commands refused, by reason.
        self.refused: Counter = Counter()
        self.accepted = 0
        self.claims_refused = 0
        self.heartbeats_ignored = 0
        self.sessions_expired = 0

    # -- session ---------------------------------------------------------------------------
    def claim(self, now_s: float, publisher_nodes: set[str]) -> tuple[str | None, str]:
        """Grant a claim: ``(session_id, message)``, or ``(None, why not)``."""
        self.expire(now_s)
        if self.session is not None:
            self.claims_refused += 1
            owner = self.session.node or 'a node that has not sent its first heartbeat'
            return None, (f'the pump is claimed by {owner} (session '
                          f'{self.session.session_id}, alive)')
        if len(publisher_nodes) > 1:
            self.claims_refused += 1
            return None, ('pump/command has publishers in several nodes: '
                          f'{", ".join(sorted(publisher_nodes))}; only the controller may '
                          'publish it')
        self.session = Session(secrets.token_hex(8), now_s)
        return self.session.session_id, 'granted'

    def release(self, reason: str = 'released') -> SessionEnd | None:
        """End the session (disarm, or the bridge stopping); None if there was none."""
        session, self.session = self.session, None
        if session is None:
            return None
        return SessionEnd(session.session_id, session.node, reason)

    def heartbeat(self, beat: PumpHeartbeat, now_s: float) -> SessionEnd | None:
        """Take one heartbeat; returns the session's end if it says disarmed."""
        session = self.session
        if session is None or beat.session != session.session_id:
            self.heartbeats_ignored += 1
            return None
        if session.node is not None and beat.node != session.node:
            self.heartbeats_ignored += 1  # same id from another node: not the claimant
            return None
        if not beat.armed:
            return self.release(f'{beat.node} says it is disarmed')
        session.node = beat.node
        session.last_heartbeat_s = now_s
        return None

    def expire(self, now_s: float) -> SessionEnd | None:
        """End the session if its heartbeat is overdue (call periodically)."""
        session = self.session
        if session is None:
            return None
        last = session.last_heartbeat_s if session.last_heartbeat_s is not None \
            else session.claimed_s
        if now_s - last <= self.heartbeat_timeout_s:
            return None
        self.sessions_expired += 1
        what = 'no heartbeat' if session.last_heartbeat_s is None else 'heartbeat silent'
        return self.release(f'{what} for {now_s - last:.2f} s (> '
                            f'{self.heartbeat_timeout_s:g} s): the controller is gone')

    @property
    def live(self) -> bool:
        return self.session is not None

    # -- commands --------------------------------------------------------------------------
    def judge(self, duty: float, now_s: float, publisher_nodes: set[str],
              graph_writers: int, matched_writers: int) -> str | None:
        """Why a ``pump/command`` of ``duty`` is refused (None: accept it).

        ``publisher_nodes``: fully qualified names of the nodes publishing ``pump/command``
        (the ROS graph); ``graph_writers``: how many publishers the graph lists;
        ``matched_writers``: how many the bridge's subscription is matched with (DDS).
        """
        if duty == 0.0:
            self.accepted += 1
            return None
        self.expire(now_s)
        reason: str | None = None
        session = self.session
        if session is None:
            reason = NOT_CLAIMED
        elif matched_writers > graph_writers:
            reason = GRAPH_UNSETTLED
        elif session.node is not None:
            if publisher_nodes - {session.node}:
                reason = FOREIGN_PUBLISHER
        elif len(publisher_nodes) != 1:
            reason = FOREIGN_PUBLISHER
        if reason is None:
            self.accepted += 1
        else:
            self.refused[reason] += 1
        return reason

    def describe(self) -> str:
        """One phrase for /diagnostics."""
        session = self.session
        if session is None:
            return 'none'
        return f'{session.node or "(first heartbeat pending)"} session {session.session_id}'


def explain(reason: str, duty: float, publisher_nodes: set[str], claimant: str | None) -> str:
    """A log line for a refused command."""
    if reason == NOT_CLAIMED:
        return (f'pump/command {duty:g} refused: no controller holds the pump claim (arm the '
                'controller; only it may switch the pump on)')
    if reason == GRAPH_UNSETTLED:
        return (f'pump/command {duty:g} refused: a pump/command writer is matched that the '
                'ROS graph does not list yet (its node is unknown)')
    others = sorted(publisher_nodes - ({claimant} if claimant else set()))
    return (f'pump/command {duty:g} refused: pump/command is also published by '
            f'{", ".join(others) or "several nodes"}, not only by the claimant '
            f'{claimant or "(pending)"}')
