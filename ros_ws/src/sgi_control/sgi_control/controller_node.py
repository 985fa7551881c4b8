"""controller_node: the threshold controller of the SGI (docs/interfaces.md, sgi_control).

Thin: the decisions are :class:`sgi_common.control.rule.ThresholdRule`; this node feeds it IMU
samples (``imu/data_raw``, omega_z in rad/s), ticks it on the node clock (silence timeout,
max inflation), and turns its decisions into ``pump/command`` (offboard) or into the bridge's
autonomous mode (onboard, where the firmware decides and this node checks it agrees).

Placement and mode, as armed:

- offboard, threshold: this node publishes ``pump/command`` on each change of the rule.
- onboard, threshold: set the bridge's ``autonomous.omega_start_dps/duty/latch`` parameters,
  then ``autonomous/enable`` true. The firmware switches the pump; this node only evaluates
  the rule on the same samples and compares. Settings the firmware cannot honour
  (debounce > 1, hysteresis) are refused at arm. Max inflation / IMU silence still act:
  ``autonomous/enable`` false, then ``pump/command`` 0 (a pump POST is 409 while enabled).
- mode ``on`` (either placement): the firmware has no "always on" mode, so this node makes
  sure the autonomous mode is off (onboard) and commands the pump directly at arm.
- mode ``off``: onboard, the autonomous mode is disabled; the pump is never commanded on.

The pump claim (decision 008): at arm this node claims the pump from its owner (the bridge's
``pump/claim``, or sim_node's), publishes ``controller/heartbeat`` with the session every
0.1 s of steady time while armed, and releases the claim at disarm; the bridge forwards
nonzero ``pump/command`` only from the claimant and switches the pump off when the heartbeat
stops. Every off command (disarm, IMU-silence fault, max inflation, shutdown) is checked
against ``pump/duty``, the duty the board reports: without a 0 within ``pump_off_timeout_s``,
disarm fails with the reason and /diagnostics goes ERROR.

Shutdown (SIGINT/SIGTERM): :func:`sgi_common.ros.node_runner.run_node` ends the spin loop
with the context still up, and :meth:`ControllerNode.before_shutdown` commands the pump off
(waiting for the acknowledgement and the board's duty 0), onboard disables the autonomous
mode, and releases the claim.

The onboard agreement check (does the firmware's trigger match the rule's?) is
:class:`sgi_common.control.agreement.OnboardAgreement`; the parameters are
:data:`sgi_common.control.config.PARAMETERS`.
"""

from __future__ import annotations

import threading
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.srv import SetParameters
from rclpy._rclpy_pybind11 import InvalidHandle, RCLError
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.task import Future
from sensor_msgs.msg import Imu, TimeReference
from sgi_common import topics
from sgi_common.control.agreement import OnboardAgreement, Verdict
from sgi_common.control.config import (
    CONDITION_PARAMETERS,
    PARAMETERS,
    ControllerConfig,
    config_from_values,
    onboard_limitations,
    onboard_max_on_ms,
)
from sgi_common.control.errors import ArmRefused, ConfigError
from sgi_common.control.pump_claim import (
    CLAIM_SERVICE,
    HEARTBEAT_PERIOD_S,
    PumpHeartbeat,
    session_from_answer,
)
from sgi_common.control.rule import Decision, ThresholdRule, TriggerEvent
from sgi_common.records import ControllerState, DeviceTrigger, LockstepAck, RecordError
from sgi_common.ros import diagnostics, parameters, service
from sgi_common.ros.draining import create_draining_subscription
from sgi_common.ros.node_runner import run_node
from sgi_common.ros.qos import QuietEvents, topic_profile
from std_msgs.msg import Float32, String
from std_srvs.srv import SetBool, Trigger

from sgi_control import ros_conv

#: The heartbeat stops when the executor has not run for this long, s.
HEARTBEAT_STALL_S = 1.0
TICK_PERIOD_S = 0.01          # silence / max-inflation checks; 10x finer than the default timeout
DIAGNOSTICS_PERIOD_S = 1.0
DIAGNOSTIC_NAME = 'sgi_control: controller'
#: A claim without an answer is sent again after this long, s: by then the bridge has let
#: the session of a lost answer expire (no heartbeat within its
#: controller_heartbeat_timeout_s, 1 s by default), so the second claim can be granted.
CLAIM_RESEND_S = 1.25
#: Setting the bridge's parameters is idempotent: sent again after this long without answer, s.
PARAMETERS_RESEND_S = 1.0


class ControllerNode(QuietEvents, Node):
    """Threshold controller: ``controller/arm`` / ``controller/disarm`` drive one trial."""

    def __init__(self, **node_kwargs: Any) -> None:
        # node_kwargs (context, parameter_overrides) let a benchmark host it in-process.
        super().__init__('controller_node', **node_kwargs)
        self._lock = threading.RLock()
        self._arming = False
        # Even on one thread the groups matter: a pending coroutine service keeps its group
        # busy, so the IMU path, the services and the calls they await each get their own.
        self._io_group = MutuallyExclusiveCallbackGroup()
        self._service_group = MutuallyExclusiveCallbackGroup()
        self._client_group = ReentrantCallbackGroup()

        # Start-up values are checked like later changes; a bad one stops the node (exit 2).
        values = parameters.declare(self, PARAMETERS)
        self._config = config_from_values(values)
        self._placement = values['placement']
        # Relative (no leading '/'): the bridge in this node's namespace, so one rig's graph
        # runs unchanged under a namespace; a leading '/' names one absolutely.
        self._bridge_node = values['bridge_node'].rstrip('/')
        self._arm_timeout_s = values['arm_timeout_s']
        self._pump_off_timeout_s = values['pump_off_timeout_s']
        self._require_claim = values['require_pump_claim']
        parameters.on_set_check(self, PARAMETERS, self._on_parameter_changes)
        # The pump claim (decision 008) and the board's reported duty (pump/duty).
        self._session: str | None = None
        self._node_fqn = self.get_fully_qualified_name()
        self._board_duty: float | None = None
        # Publication time (the publisher's wall clock, ns) of the newest duty-0 report: a
        # report published before an off was commanded (still queued here) confirms nothing.
        self._board_zero_published_ns = 0
        # (steady deadline s, wall time ns the off was commanded, what it was for)
        self._off_watch: tuple[float, int, str] | None = None
        self._pump_off_failure = ''
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)

        self._rule = ThresholdRule(self._config)
        self._armed_placement = self._placement
        self._arm_time_s: float | None = None
        self._release_stamp_s: float | None = None
        # Offboard: a trigger seen before the release message, its record not yet published.
        self._trigger_awaiting_release: TriggerEvent | None = None
        self._onboard = OnboardAgreement()
        self._fault_message = ''
        self._log_once: set[str] = set()
        self.imu_messages = 0

        self._pump_pub = self.create_publisher(Float32, topics.PUMP_COMMAND.name,
                                               topic_profile(topics.PUMP_COMMAND))
        self._trigger_pub = self.create_publisher(String, topics.CONTROLLER_TRIGGER.name,
                                                  topic_profile(topics.CONTROLLER_TRIGGER))
        self._state_pub = self.create_publisher(String, topics.CONTROLLER_STATE.name,
                                                topic_profile(topics.CONTROLLER_STATE))
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS.name,
                                               topic_profile(topics.DIAGNOSTICS))
        # Lockstep handshake of sgi_sim's sim_node (decision 010): after each IMU sample's
        # decision, its stamp and the number of pump/command messages sent so far, so the sim
        # takes the next sample only once it holds them all.
        self._ack_pub = self.create_publisher(String, topics.CONTROLLER_ACK.name,
                                              topic_profile(topics.CONTROLLER_ACK))
        self._pump_commands_sent = 0
        # Draining (sgi_common.ros.draining): a burst of samples is taken in one callback, or
        # the controller falls behind on a loaded 2-core machine. A release message queued
        # behind a burst then reaches the rule after those samples: the rule does not need it
        # to trigger, and the trigger record waits for it (_on_rule_trigger).
        create_draining_subscription(self, Imu, topics.IMU.name, self._on_imu,
                                     topic_profile(topics.IMU), callback_group=self._io_group)
        self.create_subscription(TimeReference, topics.RELEASE.name, self._on_release,
                                 topic_profile(topics.RELEASE), callback_group=self._io_group)
        self.create_subscription(String, topics.AUTONOMOUS_TRIGGERED.name,
                                 self._on_device_triggered,
                                 topic_profile(topics.AUTONOMOUS_TRIGGERED),
                                 callback_group=self._io_group)
        self.create_service(Trigger, 'controller/arm', self._on_arm,
                            callback_group=self._service_group)
        self.create_service(Trigger, 'controller/disarm', self._on_disarm,
                            callback_group=self._service_group)
        self._enable_client = self.create_client(SetBool, 'autonomous/enable',
                                                 callback_group=self._client_group)
        self._claim_client = self.create_client(SetBool, CLAIM_SERVICE,
                                                callback_group=self._client_group)
        self._heartbeat_pub = self.create_publisher(
            String, topics.CONTROLLER_HEARTBEAT.name, topic_profile(topics.CONTROLLER_HEARTBEAT))
        self.create_subscription(Float32, topics.PUMP_DUTY.name, self._on_board_duty,
                                 topic_profile(topics.PUMP_DUTY), callback_group=self._io_group)
        # The heartbeat goes out from its own thread, so a burst of IMU work on a loaded
        # machine cannot starve it; it stops when this executor has not run the steady timer
        # below for HEARTBEAT_STALL_S (a stuck controller lets its claim lapse). Steady time:
        # on sim time /clock may stall, and the bridge times the heartbeat on its host's
        # monotonic clock.
        self._executor_alive_s = time.monotonic()
        self.create_timer(HEARTBEAT_PERIOD_S, self._on_heartbeat_timer,
                          callback_group=self._io_group, clock=self._steady)
        self._heartbeat_stop = threading.Event()
        self._heartbeat_thread = threading.Thread(target=self._heartbeat_loop,
                                                  name='sgi-controller-heartbeat', daemon=True)
        self._heartbeat_thread.start()
        self._bridge_params_client = self.create_client(
            SetParameters, f'{self._bridge_node}/set_parameters',
            callback_group=self._client_group)
        self.create_timer(TICK_PERIOD_S, self._on_tick, callback_group=self._io_group)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self._publish_diagnostics,
                          callback_group=self._io_group)
        self._publish_state()
        self.get_logger().info(
            f'controller ready: placement {self._placement}, {self._config.condition()}, '
            f'bridge {self.resolve_service_name(self._bridge_node)}')

    # ---- parameters ------------------------------------------------------------------------
    def _on_parameter_changes(self, changes: dict[str, Any]) -> str | None:
        """Cross-parameter rules on top of the specs' checks; applies an accepted change."""
        with self._lock:
            if (self._rule.armed or self._arming) and any(
                    n in CONDITION_PARAMETERS for n in changes):
                return (f'armed ({self._config.condition()}): the condition is fixed '
                        'until controller/disarm')
            if 'bridge_node' in changes and changes['bridge_node'] != self._bridge_node:
                return ('bridge_node is fixed at start-up (the client to its parameter '
                        'service is created then)')
            values = parameters.values(self, PARAMETERS)
            values.update(changes)
            try:
                config = config_from_values(values)
            except ConfigError as error:
                return str(error)
            self._config = config
            self._placement = values['placement']
            self._arm_timeout_s = values['arm_timeout_s']
            self._pump_off_timeout_s = values['pump_off_timeout_s']
            self._rule.reconfigure(config)
        self._publish_state()
        return None

    # ---- time ------------------------------------------------------------------------------
    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # ---- inputs ----------------------------------------------------------------------------
    def _on_imu(self, msg: Imu) -> None:
        received_s = self._now_s()
        stamp_ns = ros_conv.stamp_to_ns(msg.header.stamp)
        omega = float(msg.angular_velocity.z)
        with self._lock:
            self.imu_messages += 1
            self._onboard.on_sample(stamp_ns, omega)
            decision = self._rule.on_sample(stamp_ns * 1e-9, omega, received_s=received_s)
            if not decision.accepted and decision.reason != 'not_armed':
                self._warn_once(decision.reason, f'IMU sample rejected ({decision.reason}): '
                                f'stamp {stamp_ns} ns, omega_z {omega!r} rad/s')
            self._act(decision)
            self._check_device_agreement(received_s)
        if self._ack_pub.get_subscription_count():  # only a sim in lockstep listens
            self._ack_pub.publish(String(data=LockstepAck(
                stamp_ns, self._pump_commands_sent).to_json()))

    def _on_release(self, msg: TimeReference) -> None:
        stamp_s = ros_conv.stamp_to_ns(msg.header.stamp) * 1e-9
        with self._lock:
            # The topic is latched: a release older than this arm belongs to an earlier trial.
            if self._rule.armed and self._arm_time_s is not None and stamp_s >= self._arm_time_s:
                self._release_stamp_s = stamp_s
                self._rule.set_release_time(stamp_s)
                self.get_logger().info(f'release at {stamp_s:.6f} s (trial t = 0)')
                if self._trigger_awaiting_release is not None and self._rule.trigger:
                    self._publish_trigger_record(self._rule.trigger)

    def _on_device_triggered(self, msg: String) -> None:
        if msg.data.strip() == 'null':
            return  # cleared: nothing was triggered
        try:
            trigger = DeviceTrigger.from_json(msg.data)
        except RecordError as error:
            self._warn_once('bad_device_record', f'unreadable autonomous/triggered: {error}')
            return
        if trigger.stamp_ns is None:
            return  # the bridge's clock is not synced: no instant to compare with ours
        record = {'seq': trigger.seq, 't_us': trigger.t_us, 'stamp_ns': trigger.stamp_ns,
                  'boot_id': trigger.boot_id}
        with self._lock:
            if not (self._rule.armed and self._armed_placement == 'onboard'
                    and self._config.mode == 'threshold'):
                return
            # Latched topic: a record stamped before this arm is from an earlier trial.
            if self._arm_time_s is not None and record['stamp_ns'] * 1e-9 < self._arm_time_s:
                return
            if self._onboard.on_device_record(record, self._now_s()):
                self.get_logger().info(f'device triggered: {record}')
            self._check_device_agreement(self._now_s())

    def _on_tick(self) -> None:
        now_s = self._now_s()
        with self._lock:
            decision = self._rule.on_tick(now_s)
            self._act(decision)
            self._check_device_agreement(now_s)

    # ---- decisions -------------------------------------------------------------------------
    def _act(self, decision: Decision) -> None:
        """Carry out a rule decision (called with the lock held)."""
        if decision.trigger is not None:
            self._on_rule_trigger(decision.trigger)
        if decision.reason == 'imu_silence':
            self._fault_message = (
                f'no IMU sample for > {self._config.imu_silence_timeout_s:g} s while armed: '
                'pump off for the rest of the trial')
            self.get_logger().error(self._fault_message)
            self._publish_diagnostics()
            # Also when the pump was off already (no duty change): the trial runner reads
            # the fault from controller/state and marks the trial invalid.
            self._publish_state()
        elif decision.reason == 'max_inflation':
            self.get_logger().warning(
                f'pump on for {self._config.max_inflation_s:g} s in total: off for the rest '
                'of the trial (bladder protection)')
        if not decision.changed:
            return
        onboard_threshold = (self._armed_placement == 'onboard'
                             and self._config.mode == 'threshold')
        if onboard_threshold and decision.pump_duty == 0.0 and decision.reason in (
                'imu_silence', 'max_inflation'):
            # The firmware holds the pump; take it back, then switch the pump off.
            self._call_enable(False, then_pump_off=True)
        elif not onboard_threshold:
            if decision.pump_duty == 0.0:
                self._watch_off(decision.reason or 'pump off')
            self._publish_pump(decision.pump_duty)
        self._publish_state()

    def _on_rule_trigger(self, event: TriggerEvent) -> None:
        self.get_logger().info(
            f'rule triggered: |omega| {abs(event.omega_dps):.1f} deg/s >= '
            f'{self._config.omega_start_dps:g} at stamp {event.stamp_s:.6f} s, t0 {event.t0_s}')
        if self._armed_placement != 'offboard':
            return
        if event.t0_s is None:
            # The IMU samples after the release can arrive before the release message (two
            # publishers, two DDS writers): the pump has been commanded already; the record
            # waits for the release stamp, which gives its t0 (or for the disarm).
            self._trigger_awaiting_release = event
            return
        self._publish_trigger_record(event)

    def _publish_trigger_record(self, event: TriggerEvent) -> None:
        self._trigger_awaiting_release = None
        self._trigger_pub.publish(ros_conv.json_string(
            ros_conv.trigger_record(event, 'offboard', 'controller', None)))

    def _flush_trigger_record(self) -> None:
        """Publish a trigger record still waiting for the release (its t0 stays unknown)."""
        if self._trigger_awaiting_release is not None:
            self._publish_trigger_record(self._rule.trigger or self._trigger_awaiting_release)

    def _check_device_agreement(self, now_s: float) -> None:
        """Onboard: publish the device's trigger once our own evaluation can judge it."""
        verdict = self._onboard.evaluate(self._rule.trigger, now_s, self._release_stamp_s)
        if verdict is not None:
            self._report_verdict(verdict)

    def _report_verdict(self, verdict: Verdict) -> None:
        record = verdict.record
        out = ros_conv.trigger_record(verdict.event, 'onboard', 'device', verdict.agrees,
                                      controller_stamp_ns=verdict.controller_stamp_ns,
                                      device_t_us=record.get('t_us'),
                                      boot_id=record.get('boot_id'),
                                      stamp_ns=verdict.device_stamp_ns)  # exact, not via s
        self._trigger_pub.publish(ros_conv.json_string(out))
        if verdict.agrees:
            self.get_logger().info(f'device trigger agrees with the rule: {out}')
        else:
            self._fault_message = (f'device trigger at stamp {verdict.device_stamp_ns} ns '
                                   f'disagrees with the rule (rule: '
                                   f'{verdict.controller_stamp_ns})')
            self.get_logger().error(self._fault_message)
            self._publish_diagnostics()
        self._publish_state()

    # ---- services --------------------------------------------------------------------------
    # The services are coroutines: awaiting the bridge's answers yields to the executor, so the
    # single-threaded executor keeps serving IMU samples while arm waits (no deadlock, and no
    # MultiThreadedExecutor, whose thread hand-offs cost a p99 of tens of ms per sample here:
    # docs/BENCHMARKS.md, controller section).
    async def _on_arm(self, request: Trigger.Request,
                      response: Trigger.Response) -> Trigger.Response:
        if self._arming:
            response.success, response.message = False, 'arm already in progress'
            return response
        self._arming = True
        try:
            message = await self._arm()
        except ArmRefused as error:
            self.get_logger().error(f'arm refused: {error}')
            response.success, response.message = False, str(error)
            return response
        finally:
            self._arming = False
        response.success, response.message = True, message
        return response

    async def _arm(self) -> str:
        with self._lock:
            if self._rule.armed:
                raise ArmRefused(f'already armed ({self._config.condition()})')
            config, placement = self._config, self._placement
            if placement == 'onboard':
                limitation = onboard_limitations(config)
                if limitation is not None:
                    raise ArmRefused(limitation)
        if self._require_claim:
            await self._claim_pump()
        try:
            if placement == 'onboard':
                if config.mode == 'threshold':
                    await self._set_bridge_autonomous_parameters(config)
                    await self._call(self._enable_client, SetBool.Request(data=True),
                                     'autonomous/enable true')
                else:
                    # A pump POST is 409 while the firmware's autonomous mode is on.
                    await self._call(self._enable_client, SetBool.Request(data=False),
                                     'autonomous/enable false')
        except ArmRefused:
            await self._release_pump()
            raise
        with self._lock:
            self._pump_off_failure = ''
            self._off_watch = None
            now_s = self._now_s()
            last_imu_stamp_ns = self._onboard.last_stamp_ns
            if last_imu_stamp_ns is not None:
                # The rule times max inflation on the IMU stamps. On sim time the node clock
                # (/clock: best effort, depth 1) can trail the reliable IMU stream by a second
                # under load; arming on it started mode "on"'s pump-on time too early (cut off
                # ~1 s of sim time after the arm, before the release). Never arm before the
                # newest sample seen: in the lab the stamps trail the wall clock, so this is
                # the node clock there.
                now_s = max(now_s, last_imu_stamp_ns * 1e-9)
            self._arm_time_s = now_s
            self._release_stamp_s = None
            self._trigger_awaiting_release = None
            self._onboard.reset()
            self._fault_message = ''
            self._armed_placement = placement
            decision = self._rule.arm(release_time_s=None, now_s=now_s)
            self._act(decision)
            self._publish_state()
        message = f'armed: {placement}, {config.condition()}'
        self.get_logger().info(message)
        return message

    async def _set_bridge_autonomous_parameters(self, config: ControllerConfig) -> None:
        request = SetParameters.Request()
        request.parameters = [
            Parameter('autonomous.omega_start_dps', Parameter.Type.DOUBLE,
                      float(config.omega_start_dps)).to_parameter_msg(),
            Parameter('autonomous.duty', Parameter.Type.DOUBLE,
                      float(config.duty)).to_parameter_msg(),
            Parameter('autonomous.latch', Parameter.Type.BOOL, config.latch).to_parameter_msg(),
            # The board's own bladder protection (contract 1.1): it holds if this PC dies.
            Parameter('autonomous.max_on_ms', Parameter.Type.INTEGER,
                      onboard_max_on_ms(config)).to_parameter_msg(),
        ]
        result = await self._call(self._bridge_params_client, request,
                                  self.resolve_service_name(self._bridge_params_client.srv_name),
                                  resend_after_s=PARAMETERS_RESEND_S)
        for param, outcome in zip(request.parameters, result.results, strict=False):
            if not outcome.successful:
                raise ArmRefused(f'bridge refused {param.name}: {outcome.reason}')

    async def _call(self, client: Any, request: Any, what: str,
                    resend_after_s: float | None = None) -> Any:
        """Await a service call within ``arm_timeout_s`` (steady time), or raise ArmRefused.

        ``resend_after_s``: send again when no answer came that long (see
        ``sgi_common.ros.service.call_async``: a first answer can be lost)."""
        try:
            result = await service.call_async(self, client, request, self._arm_timeout_s,
                                              what=what, callback_group=self._client_group,
                                              resend_after_s=resend_after_s)
        except service.ServiceError as error:
            raise ArmRefused(str(error)) from error
        if hasattr(result, 'success') and not result.success:
            raise ArmRefused(f'{what} refused: {result.message}')
        return result

    # ---- the pump claim ----------------------------------------------------------------------
    async def _claim_pump(self) -> None:
        """Claim the pump from its owner (decision 008), or raise ArmRefused."""
        result = await self._call(self._claim_client, SetBool.Request(data=True),
                                  f'{CLAIM_SERVICE} true', resend_after_s=CLAIM_RESEND_S)
        session = session_from_answer(result.message)
        if session is None:
            raise ArmRefused(f'{CLAIM_SERVICE} answered without a session: {result.message!r}')
        with self._lock:
            self._session = session
        self._publish_heartbeat()
        self.get_logger().info(f'pump claimed: session {session}')

    async def _release_pump(self) -> str | None:
        """Release the claim (the owner turns the pump off); the error text, or None."""
        with self._lock:
            session, self._session = self._session, None
        if session is None:
            return None
        # A last heartbeat saying disarmed ends the session even if the call fails.
        self._heartbeat_pub.publish(String(data=PumpHeartbeat(
            session, self._node_fqn, armed=False).to_json()))
        try:
            await self._call(self._claim_client, SetBool.Request(data=False),
                             f'{CLAIM_SERVICE} false')
        except ArmRefused as error:
            return str(error)
        return None

    def _publish_heartbeat(self) -> None:
        with self._lock:
            session = self._session
        if session is not None:
            self._heartbeat_pub.publish(String(data=PumpHeartbeat(
                session, self._node_fqn, armed=True).to_json()))

    def _on_heartbeat_timer(self) -> None:
        self._executor_alive_s = time.monotonic()
        self._check_off_watch()

    def _heartbeat_loop(self) -> None:
        while not self._heartbeat_stop.wait(HEARTBEAT_PERIOD_S):
            if time.monotonic() - self._executor_alive_s > HEARTBEAT_STALL_S:
                continue  # the executor is stuck: no proof of an armed, working controller
            try:
                self._publish_heartbeat()
            except (RCLError, InvalidHandle):
                return  # the context is shutting down

    def _on_board_duty(self, msg: Float32, info: Any) -> None:
        # Two required arguments: rclpy then hands over the MessageInfo (a dict) too.
        published_ns = info.get('source_timestamp') if isinstance(info, dict) else None
        with self._lock:
            self._board_duty = float(msg.data)
            if self._board_duty == 0.0:
                self._board_zero_published_ns = max(
                    self._board_zero_published_ns,
                    published_ns if published_ns else time.time_ns())
        self._check_off_watch()

    def _watch_off(self, what: str) -> None:
        """An off command goes out next: the board must report duty 0 within the timeout.

        Called before the command is published: a board (or bridge) that answers within
        microseconds stamps its report before a watch started after the publish would.
        """
        if not self._require_claim:
            return  # no pump owner (a replay): nothing reports the duty
        with self._lock:
            self._off_watch = (time.monotonic() + self._pump_off_timeout_s, time.time_ns(),
                               what)

    def _off_confirmed(self) -> bool:
        with self._lock:
            watch = self._off_watch
            return watch is None or self._board_zero_published_ns >= watch[1]

    def _check_off_watch(self) -> None:
        with self._lock:
            watch = self._off_watch
            if watch is None:
                return
            if self._board_zero_published_ns >= watch[1]:
                self._off_watch = None
                return
            if time.monotonic() < watch[0]:
                return
            self._off_watch = None
            reported = 'nothing' if self._board_duty is None else f'{self._board_duty:g}'
            self._pump_off_failure = (
                f'pump off ({watch[2]}) not confirmed: the board reported no duty 0 on '
                f'pump/duty within {self._pump_off_timeout_s:g} s (last reported: {reported})')
            message = self._pump_off_failure
        self.get_logger().error(message)
        self._publish_diagnostics()

    async def _await_off_confirmed(self) -> bool:
        """Wait (steady time) until the watch is confirmed or has failed."""
        while True:
            self._check_off_watch()
            with self._lock:
                if self._off_watch is None:
                    return not self._pump_off_failure
            await self._sleep_steady(0.02)

    async def _sleep_steady(self, seconds: float) -> None:
        future: Future = Future()

        def expire() -> None:
            if not future.done():
                future.set_result(True)

        timer = self.create_timer(seconds, expire, callback_group=self._client_group,
                                  clock=self._steady)
        try:
            await future
        finally:
            self.destroy_timer(timer)

    async def _on_disarm(self, request: Trigger.Request,
                         response: Trigger.Response) -> Trigger.Response:
        with self._lock:
            was_armed = self._rule.armed
            placement = self._armed_placement
            mode = self._config.mode
            decision = self._rule.disarm(self._now_s())
            self._flush_trigger_record()
        ok, message = True, 'disarmed' if was_armed else 'was not armed'
        # Always command off, even if the rule thought it was off: disarm is the safe state.
        if placement == 'onboard' and was_armed and mode == 'threshold':
            try:
                await self._call(self._enable_client, SetBool.Request(data=False),
                                 'autonomous/enable false')
            except ArmRefused as error:
                ok, message = False, f'{message}; {error}'
                self.get_logger().error(f'disarm: {error}')
        with self._lock:
            self._pump_off_failure = ''
        self._watch_off('disarm')
        self._publish_pump(0.0)
        released = await self._release_pump()
        if released is not None:
            ok, message = False, f'{message}; releasing the pump claim: {released}'
            self.get_logger().error(f'disarm: {released}')
        if not await self._await_off_confirmed():
            ok = False
            with self._lock:
                message = f'{message}; {self._pump_off_failure}'
        if decision.changed or was_armed:
            self._publish_state()
        response.success, response.message = ok, message
        self.get_logger().info(f'disarm: {message}')
        return response

    def _call_enable(self, enabled: bool, then_pump_off: bool) -> None:
        """Asynchronous autonomous/enable (from a callback: never wait here)."""
        if not self._enable_client.service_is_ready():
            self.get_logger().error('autonomous/enable not available: cannot take the pump '
                                    'back from the firmware')
            if then_pump_off:
                self._publish_pump(0.0)
            return
        future = self._enable_client.call_async(SetBool.Request(data=enabled))

        def done(_future: Any) -> None:
            if then_pump_off:
                self._watch_off('fault: autonomous mode off, pump off')
                self._publish_pump(0.0)

        future.add_done_callback(done)

    # ---- outputs ---------------------------------------------------------------------------
    def _publish_pump(self, duty: float) -> None:
        # Counted before it goes out: an ack may claim a command the sim still has to
        # receive (it waits for it), never one it does not know of.
        self._pump_commands_sent += 1
        self._pump_pub.publish(Float32(data=float(duty)))

    def _publish_state(self) -> None:
        with self._lock:
            state = ControllerState(
                armed=self._rule.armed, mode=self._config.mode,
                placement=self._armed_placement if self._rule.armed else self._placement,
                pump_duty=self._rule.pump_duty, condition=self._config.condition(),
                config=self._config.as_dict(), fault=self._rule.fault,
                inflation_spent=self._rule.inflation_spent,
                triggered=self._rule.trigger is not None,
                device_agrees=self._onboard.agreement)
        self._state_pub.publish(ros_conv.json_string(state))

    def _publish_diagnostics(self) -> None:
        with self._lock:
            rule = self._rule
            if rule.fault is not None or self._onboard.agreement is False:
                level, message = diagnostics.ERROR, self._fault_message
            elif rule.rejected_non_finite or rule.rejected_non_increasing:
                level, message = diagnostics.WARN, 'IMU samples rejected'
            else:
                level, message = diagnostics.OK, 'armed' if rule.armed else 'idle'
            values = {
                'armed': rule.armed, 'mode': self._config.mode,
                'placement': self._armed_placement if rule.armed else self._placement,
                'condition': self._config.condition(), 'pump_duty': rule.pump_duty,
                'fault': rule.fault, 'inflation_spent': rule.inflation_spent,
                'imu_messages': self.imu_messages, 'samples_accepted': rule.samples_accepted,
                'rejected_non_finite': rule.rejected_non_finite,
                'rejected_non_increasing_stamp': rule.rejected_non_increasing,
                'device_agrees': self._onboard.agreement,
                'pump_claim_session': self._session,
                # Discovery of the pump owner's pump/claim: an arm before it waits for it.
                'pump_owner_found': self._claim_client.service_is_ready(),
                'board_pump_duty': self._board_duty,
                'pump_off_pending': self._off_watch[2] if self._off_watch else None,
                'pump_off_failure': self._pump_off_failure or None,
            }
            if self._pump_off_failure:
                parts = [message] if level != diagnostics.OK and message else []
                level, message = diagnostics.ERROR, '; '.join([*parts, self._pump_off_failure])
        diagnostics.publish_status(self._diag_pub, self.get_clock().now().to_msg(),
                                   DIAGNOSTIC_NAME, level, message, values,
                                   hardware_id='controller_node')

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._log_once:
            self._log_once.add(key)
            self.get_logger().warning(text + ' (further ones counted in /diagnostics)')

    def before_shutdown(self, executor: Executor) -> None:
        """Pump off (acknowledged) and, onboard, autonomous mode off: the way out.

        run_node calls it in the main thread after the spin loop ended, the context still
        up; ``executor`` is spun here only to complete the autonomous/enable call.
        """
        with self._lock:
            onboard_armed = self._rule.armed and self._armed_placement == 'onboard'
            self._rule.disarm()
            self._flush_trigger_record()
        self._watch_off('shutdown')
        self._publish_pump(0.0)
        if onboard_armed and self._enable_client.service_is_ready():
            future = self._enable_client.call_async(SetBool.Request(data=False))
            executor.spin_until_future_complete(future, timeout_sec=1.0)
            if not future.done():
                self.get_logger().error('autonomous/enable false got no answer on shutdown')
        self._publish_pump(0.0)  # after the autonomous mode is off, a pump POST is accepted
        self._publish_state()
        self._pump_pub.wait_for_all_acked(Duration(seconds=1.0))
        with self._lock:
            session, self._session = self._session, None
        self._heartbeat_stop.set()
        if session is not None:
            self._heartbeat_pub.publish(String(data=PumpHeartbeat(
                session, self._node_fqn, armed=False).to_json()))
            if self._claim_client.service_is_ready():
                future = self._claim_client.call_async(SetBool.Request(data=False))
                executor.spin_until_future_complete(future, timeout_sec=1.0)
        deadline = time.monotonic() + self._pump_off_timeout_s
        while not self._off_confirmed() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
        self._check_off_watch()
        if self._off_confirmed() and not self._pump_off_failure:
            self.get_logger().info('controller stopped: pump off')
        else:
            self.get_logger().error('controller stopped: pump off NOT confirmed by the board '
                                    f'within {self._pump_off_timeout_s:g} s')


    def destroy_node(self) -> None:
        self._heartbeat_stop.set()
        if self._heartbeat_thread.is_alive():
            self._heartbeat_thread.join(timeout=1.0)
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node(ControllerNode, args, name='controller_node')


if __name__ == '__main__':
    main()
