"""The pump claim contract between the controller and whatever drives the pump (ROS-free).

Only the armed controller may switch the pump on (decision 008). At arm the controller calls
the pump owner's ``pump/claim`` service (``std_srvs/SetBool``, ``data`` true) and gets a
session id back in the answer's ``message``; while armed it publishes a
:class:`PumpHeartbeat` on ``controller/heartbeat`` every :data:`HEARTBEAT_PERIOD_S`; at disarm
it calls ``pump/claim`` with ``data`` false, which ends the session and turns the pump off.
The bridge (and sim_node in simulation) serves the service and watches the heartbeat; a
heartbeat silent for longer than the bridge's ``controller_heartbeat_timeout_s`` ends the
session the same way.

The record is JSON on ``std_msgs/String`` (decision 005):
``{"session": "<hex>", "node": "/<namespace>/<name>", "armed": true}``.
"""

from __future__ import annotations

from dataclasses import dataclass
import json
from typing import Any

from sgi_common.errors import SgiError

CLAIM_SERVICE = 'pump/claim'
#: Period of the controller's heartbeat while armed, s (steady time, also on sim time).
HEARTBEAT_PERIOD_S = 0.1
#: Prefix of a successful claim's answer; the session id follows it.
SESSION_PREFIX = 'session '


class HeartbeatError(SgiError, ValueError):
    """A ``controller/heartbeat`` message that is not a heartbeat record."""


@dataclass(frozen=True, slots=True)
class PumpHeartbeat:
    """One heartbeat: the claim session, the claimant's fully qualified node name, armed."""

    session: str
    node: str
    armed: bool = True

    def to_json(self) -> str:
        return json.dumps({'session': self.session, 'node': self.node, 'armed': self.armed},
                          separators=(',', ':'))

    @classmethod
    def from_json(cls, text: str) -> PumpHeartbeat:
        """Parse a heartbeat; anything else raises :class:`HeartbeatError` naming why."""
        try:
            data: Any = json.loads(text)
        except (ValueError, RecursionError) as exc:
            raise HeartbeatError(f'heartbeat is not JSON: {text[:80]!r} ({exc})') from None
        if not isinstance(data, dict):
            raise HeartbeatError(f'heartbeat is not a JSON object: {text[:80]!r}')
        session, node, armed = data.get('session'), data.get('node'), data.get('armed', True)
        if not isinstance(session, str) or not session:
            raise HeartbeatError(f'heartbeat session {session!r} is not a non-empty string')
        if not isinstance(node, str) or not node.startswith('/'):
            raise HeartbeatError(f'heartbeat node {node!r} is not a fully qualified name')
        if not isinstance(armed, bool):
            raise HeartbeatError(f'heartbeat armed {armed!r} is not a bool')
        return cls(session, node, armed)


def claim_answer(session: str) -> str:
    """The ``message`` of a granted claim."""
    return f'{SESSION_PREFIX}{session}'


def session_from_answer(message: str) -> str | None:
    """The session id in a granted claim's ``message`` (None if it carries none)."""
    if not message.startswith(SESSION_PREFIX):
        return None
    session = message[len(SESSION_PREFIX):].split()[0] if message[len(SESSION_PREFIX):] else ''
    return session or None


def fully_qualified(namespace: str, name: str) -> str:
    """``/ns/name`` from a node's namespace (``/`` or ``/ns``) and name."""
    namespace = namespace.rstrip('/')
    return f'{namespace}/{name}' if namespace else f'/{name}'
