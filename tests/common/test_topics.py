"""sgi_common.topics: every topic once, with its type and QoS kind; sgi_common.ros.qos."""

from __future__ import annotations

import pytest
from sgi_common import topics
from sgi_common.topics import ALL_TOPICS, LATCHED_DEPTH, QosKind, by_name


def test_every_topic_is_listed_once_with_a_full_type_name():
    names = [t.name for t in ALL_TOPICS]
    assert len(names) == len(set(names))
    for topic in ALL_TOPICS:
        package, kind, message = topic.type_name.split('/')
        assert kind == 'msg' and package and message[0].isupper(), topic
        assert isinstance(topic.qos, QosKind)
    module_topics = {v for v in vars(topics).values() if isinstance(v, topics.Topic)}
    assert module_topics == set(ALL_TOPICS)


def test_lookup():
    assert by_name('imu/data_raw').qos is QosKind.STREAM
    assert by_name('/controller/state').qos is QosKind.LATCHED
    assert by_name('/diagnostics').type_name == 'diagnostic_msgs/msg/DiagnosticArray'
    with pytest.raises(KeyError, match='no_such'):
        by_name('no_such')


@pytest.mark.ros
def test_profiles():
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
    from sgi_common.ros.qos import profile, topic_profile

    latched = profile(QosKind.LATCHED)
    assert latched.depth == LATCHED_DEPTH
    assert latched.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert latched.reliability == ReliabilityPolicy.RELIABLE
    stream = topic_profile(topics.IMU, depth=5000)
    assert stream.depth == 5000 and stream.durability == DurabilityPolicy.VOLATILE
    assert profile(QosKind.LIVENESS).reliability == ReliabilityPolicy.BEST_EFFORT
    assert profile(QosKind.COMMAND).depth == 10 and profile(QosKind.HANDSHAKE).depth == 100
    # A new object each time: a caller may change its copy.
    assert profile(QosKind.STREAM) is not profile(QosKind.STREAM)
    with pytest.raises(ValueError, match='depth'):
        profile(QosKind.STREAM, depth=0)
    with pytest.raises(TypeError):
        profile('latched')
