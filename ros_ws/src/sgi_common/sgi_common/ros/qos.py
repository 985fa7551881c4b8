"""The QoS profile of each :class:`~sgi_common.topics.QosKind`: built here and nowhere else."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from sgi_common.topics import (
    COMMAND_DEPTH,
    HANDSHAKE_DEPTH,
    LATCHED_DEPTH,
    STREAM_DEPTH,
    QosKind,
    Topic,
)

__all__ = ['QosKind', 'profile', 'topic_profile']

_PROFILES: dict[QosKind, tuple[int, ReliabilityPolicy, DurabilityPolicy]] = {
    QosKind.STREAM: (STREAM_DEPTH, ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE),
    QosKind.LATCHED: (LATCHED_DEPTH, ReliabilityPolicy.RELIABLE,
                      DurabilityPolicy.TRANSIENT_LOCAL),
    QosKind.COMMAND: (COMMAND_DEPTH, ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE),
    QosKind.HANDSHAKE: (HANDSHAKE_DEPTH, ReliabilityPolicy.RELIABLE,
                        DurabilityPolicy.VOLATILE),
    QosKind.LIVENESS: (COMMAND_DEPTH, ReliabilityPolicy.BEST_EFFORT,
                       DurabilityPolicy.VOLATILE),
}


def profile(kind: QosKind, depth: int | None = None) -> QoSProfile:
    """A new QoSProfile of ``kind`` (keep-last).

    ``depth`` overrides the kind's history depth, for a subscriber that must buffer more than
    the publisher keeps (e.g. a consumer that may stall while a 1 kHz backlog arrives); the
    reliability and durability, which decide whether endpoints match, never change.
    """
    if not isinstance(kind, QosKind):
        raise TypeError(f'QoS kind must be a QosKind, got {kind!r}')
    default_depth, reliability, durability = _PROFILES[kind]
    if depth is not None and (isinstance(depth, bool) or not isinstance(depth, int)
                              or depth < 1):
        raise ValueError(f'QoS depth must be an integer >= 1, got {depth!r}')
    return QoSProfile(history=HistoryPolicy.KEEP_LAST,
                      depth=default_depth if depth is None else depth,
                      reliability=reliability, durability=durability)


def topic_profile(topic: Topic, depth: int | None = None) -> QoSProfile:
    """:func:`profile` of ``topic``'s kind."""
    return profile(topic.qos, depth)
