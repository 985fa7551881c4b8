"""Call a ROS service with a deadline; a missing or silent server is a typed error.

Two forms, for the two places a node calls services:

- :func:`call`: blocking, for a thread that is NOT the one spinning the client's node (a
  MultiThreadedExecutor callback in another callback group, a test, a CLI).
- :func:`call_async`: a coroutine, for an ``async`` callback on any executor: it awaits the
  answer and times out on a steady-clock timer, so the executor keeps serving other
  callbacks meanwhile (and sim time, which may stall, never decides the deadline).

Errors name the service (or ``what``) and the deadline in seconds.
"""

from __future__ import annotations

import threading
import time
from typing import Any

from rclpy.callback_groups import CallbackGroup
from rclpy.client import Client
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.task import Future

from sgi_common.errors import SgiError

__all__ = ['ServiceCallFailed', 'ServiceError', 'ServiceTimeout', 'ServiceUnavailable', 'call',
           'call_async']

#: How often call_async looks whether a server has appeared, s.
READY_POLL_S = 0.02


class ServiceError(SgiError):
    """A service call did not produce an answer; ``service`` says which."""

    def __init__(self, service: str, message: str) -> None:
        self.service = service
        super().__init__(message)


class ServiceUnavailable(ServiceError, TimeoutError):
    """No server for the service within the deadline."""

    def __init__(self, service: str, timeout_s: float) -> None:
        self.timeout_s = timeout_s
        super().__init__(service, f'{service}: service not available within {timeout_s:g} s')


class ServiceTimeout(ServiceError, TimeoutError):
    """The server took the request but gave no answer within the deadline."""

    def __init__(self, service: str, timeout_s: float) -> None:
        self.timeout_s = timeout_s
        super().__init__(service, f'{service}: no answer within {timeout_s:g} s')


class ServiceCallFailed(ServiceError):
    """The call ended without a response (the future holds an exception or nothing)."""

    def __init__(self, service: str, cause: BaseException | None) -> None:
        self.cause = cause
        super().__init__(service, f'{service}: call failed ({cause!r})')


def _check_timeout(timeout_s: float) -> float:
    if isinstance(timeout_s, bool) or not isinstance(timeout_s, (int, float)) \
            or not timeout_s > 0 or timeout_s == float('inf'):
        raise ValueError(f'timeout_s must be a finite number > 0 s, got {timeout_s!r}')
    return float(timeout_s)


def _result(future: Future, what: str) -> Any:
    result = future.result()
    if result is None:
        raise ServiceCallFailed(what, future.exception())
    return result


def call(client: Client, request: Any, timeout_s: float, what: str | None = None) -> Any:
    """Send ``request`` and return the response within ``timeout_s`` (s, wall time).

    Blocks the calling thread: the client's node must be spun by another thread. Raises
    ServiceUnavailable, ServiceTimeout or ServiceCallFailed.
    """
    timeout_s = _check_timeout(timeout_s)
    what = what or client.srv_name
    deadline = time.monotonic() + timeout_s
    if not client.wait_for_service(timeout_sec=timeout_s):
        raise ServiceUnavailable(what, timeout_s)
    future = client.call_async(request)
    answered = threading.Event()
    future.add_done_callback(lambda _future: answered.set())
    if not answered.wait(max(0.0, deadline - time.monotonic())):
        client.remove_pending_request(future)
        raise ServiceTimeout(what, timeout_s)
    return _result(future, what)


async def call_async(node: Node, client: Client, request: Any, timeout_s: float,
                     what: str | None = None,
                     callback_group: CallbackGroup | None = None,
                     resend_after_s: float | None = None) -> Any:
    """Await the response to ``request`` within ``timeout_s`` (s, steady time).

    For an ``async`` callback of ``node``. ``callback_group`` is the group of the deadline
    timers: it must be able to run while the awaiting callback is pending (a reentrant
    group, or another group than the caller's). ``resend_after_s`` (s): send the request
    again each time no answer came for that long, until ``timeout_s``; only for requests
    the server may see twice. A server is "ready" once it hears the client's requests, which
    can be before its answers reach the client (Fast DDS waits only briefly for the client's
    reply reader), so a first answer can be lost. Raises ServiceUnavailable, ServiceTimeout
    or ServiceCallFailed.
    """
    timeout_s = _check_timeout(timeout_s)
    if resend_after_s is not None:
        resend_after_s = _check_timeout(resend_after_s)
    what = what or client.srv_name
    steady = Clock(clock_type=ClockType.STEADY_TIME)
    deadline = time.monotonic() + timeout_s

    def steady_future(seconds: float) -> tuple[Future, Any]:
        future = Future()

        def expire() -> None:
            if not future.done():
                future.set_result(False)

        timer = node.create_timer(seconds, expire, callback_group=callback_group, clock=steady)
        return future, timer

    while not client.service_is_ready():
        if time.monotonic() >= deadline:
            raise ServiceUnavailable(what, timeout_s)
        pause, timer = steady_future(READY_POLL_S)
        await pause
        node.destroy_timer(timer)
    while True:
        call_future = client.call_async(request)
        left_s = deadline - time.monotonic()
        wait_s = left_s if resend_after_s is None else min(left_s, resend_after_s)
        outcome, timer = steady_future(max(0.001, wait_s))

        def answered(_call: Future, outcome: Future = outcome) -> None:
            if not outcome.done():
                outcome.set_result(True)

        call_future.add_done_callback(answered)
        in_time = await outcome
        node.destroy_timer(timer)
        if in_time:
            return _result(call_future, what)
        client.remove_pending_request(call_future)
        call_future.cancel()
        if time.monotonic() >= deadline - 0.001:
            raise ServiceTimeout(what, timeout_s)
