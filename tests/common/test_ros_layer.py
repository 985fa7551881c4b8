"""sgi_common.ros with real rclpy nodes in this process: parameters, service calls, diagnostics."""

from __future__ import annotations

import threading

from fixtures.processes import wait_until
import pytest

pytestmark = pytest.mark.ros



def _specs():
    from sgi_common.params import ParamSpec

    return (ParamSpec('period_s', 0.5, 'Period', 's', 0.05, 60.0),
            ParamSpec('duty', 1.0, 'Duty', '', 0.0, 1.0, min_exclusive=True),
            ParamSpec('url', 'http://x', 'Board', read_only=True,
                      validator=lambda v: None if v.startswith('http') else 'must be http'),
            ParamSpec('mode', 'off', 'Mode', choices=('off', 'on'), dynamic_typing=True,
                      convert=lambda v: ('on' if v else 'off') if isinstance(v, bool) else v))


def _node(ros_node, name: str, overrides: dict | None = None):
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    params = [Parameter(k, value=v) for k, v in (overrides or {}).items()]
    return Node(name, context=ros_node.context, parameter_overrides=params)


def test_declare_gives_checked_values_and_descriptors(ros_node):
    from sgi_common.ros.parameters import declare

    node = _node(ros_node, 'declare_ok', {'period_s': 2.0, 'mode': True})
    try:
        values = declare(node, _specs())
        assert values == {'period_s': 2.0, 'duty': 1.0, 'url': 'http://x', 'mode': 'on'}
        period = node.describe_parameter('period_s')
        assert period.description == 'Period [s]'
        assert period.floating_point_range[0].from_value == 0.05
        assert period.floating_point_range[0].to_value == 60.0
        assert node.describe_parameter('url').read_only
        assert node.describe_parameter('mode').dynamic_typing
    finally:
        node.destroy_node()


@pytest.mark.parametrize('name, value, words', [
    ('period_s', 100.0, 'period_s=100.0: must be 0.05 <= x <= 60 s'),
    ('duty', 0.0, 'duty=0.0: must be 0 < x <= 1'),
    ('url', 'ftp://x', "url='ftp://x': must be http"),
    ('period_s', 'fast', "period_s='fast': must be a float"),
    ('mode', 'sometimes', 'must be one of off | on'),
])
def test_a_bad_start_value_raises_param_value_error(ros_node, name, value, words):
    from sgi_common.params import ParamValueError
    from sgi_common.ros.parameters import declare

    node = _node(ros_node, 'declare_bad', {name: value})
    try:
        with pytest.raises(ParamValueError) as caught:
            declare(node, _specs())
        assert words in str(caught.value) and caught.value.name == name
    finally:
        node.destroy_node()


def test_sets_are_checked_then_the_node_rule_decides(ros_node):
    from rclpy.parameter import Parameter
    from sgi_common.ros.parameters import declare, on_set_check

    node = _node(ros_node, 'on_set')
    seen: list[dict] = []

    def rule(changes: dict) -> str | None:
        seen.append(changes)
        return 'frozen while armed' if changes.get('period_s') == 7.0 else None

    try:
        declare(node, _specs())
        on_set_check(node, _specs(), rule)
        # Out of the ROS range: rclpy's own check refuses it first (with the value).
        outside = node.set_parameters([Parameter('duty', value=1.5)])[0]
        assert not outside.successful and '1.5' in outside.reason
        # Inside the ROS range but at the spec's exclusive bound: refused by the spec.
        bad = node.set_parameters([Parameter('duty', value=0.0)])[0]
        assert not bad.successful and 'duty=0.0: must be 0 < x <= 1' in bad.reason
        frozen = node.set_parameters([Parameter('period_s', value=7.0)])[0]
        assert not frozen.successful and frozen.reason == 'frozen while armed'
        ok = node.set_parameters([Parameter('period_s', value=3.0)])[0]
        assert ok.successful and node.get_parameter('period_s').value == 3.0
        assert seen == [{'period_s': 7.0}, {'period_s': 3.0}]  # only checked values reach it
    finally:
        node.destroy_node()


def test_service_call_with_a_deadline(ros_node):
    from sgi_common.ros import service
    from std_srvs.srv import Trigger

    node = ros_node.node
    release = threading.Event()

    def answer(_request, response):
        response.success, response.message = True, 'done'
        return response

    def stall(_request, response):
        release.wait(10.0)  # holds the executor thread: no answer within the deadline
        return response

    node.create_service(Trigger, 'test_answer', answer)
    try:
        reply = service.call(node.create_client(Trigger, 'test_answer'), Trigger.Request(), 5.0)
        assert reply.success and reply.message == 'done'
        with pytest.raises(service.ServiceUnavailable, match='test_nobody: service not '
                           'available within 0.2 s'):
            service.call(node.create_client(Trigger, 'test_nobody'), Trigger.Request(), 0.2)
        node.create_service(Trigger, 'test_stall', stall)
        client = node.create_client(Trigger, 'test_stall')
        assert client.wait_for_service(timeout_sec=5.0)
        with pytest.raises(service.ServiceTimeout, match='no answer within 0.3 s'):
            service.call(client, Trigger.Request(), 0.3, what='stalling trigger')
    finally:
        release.set()
    with pytest.raises(ValueError, match='timeout_s'):
        service.call(node.create_client(Trigger, 'test_answer'), Trigger.Request(), 0.0)


def test_async_service_call_in_a_coroutine(ros_node):
    from sgi_common.ros import service
    from std_srvs.srv import Trigger

    node = ros_node.node
    node.create_service(Trigger, 'test_async_answer',
                        lambda _req, resp: setattr(resp, 'message', 'hi') or resp)
    outcomes: list = []

    async def caller(name: str, timeout_s: float) -> None:
        client = node.create_client(Trigger, name)
        try:
            outcomes.append((await service.call_async(node, client, Trigger.Request(),
                                                      timeout_s)).message)
        except service.ServiceError as error:
            outcomes.append(error)

    ros_node.executor.create_task(caller, 'test_async_answer', 5.0)
    assert wait_until(lambda: len(outcomes) == 1, 10.0)
    ros_node.executor.create_task(caller, 'test_async_nobody', 0.2)
    assert wait_until(lambda: len(outcomes) == 2, 10.0)
    assert outcomes[0] == 'hi'
    assert isinstance(outcomes[1], service.ServiceUnavailable)


def test_diagnostics_helpers():
    from sgi_common.ros import diagnostics

    status = diagnostics.diagnostic_status('sgi: x', 'WARN', 'slow', {'rate Hz': 500,
                                                                      'fault': None},
                                           hardware_id='hw')
    assert status.level == diagnostics.WARN and status.name == 'sgi: x'
    assert [(kv.key, kv.value) for kv in status.values] == [('rate Hz', '500'),
                                                           ('fault', 'None')]
    array = diagnostics.diagnostic_array(1_500_000_001, [status])
    assert (array.header.stamp.sec, array.header.stamp.nanosec) == (1, 500_000_001)
    assert diagnostics.level(2) == diagnostics.ERROR == diagnostics.level(b'\x02')
    with pytest.raises(ValueError, match='FATAL'):
        diagnostics.level('FATAL')
