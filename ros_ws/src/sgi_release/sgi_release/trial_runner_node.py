"""trial_runner_node: one trial through the real services of the lab graph.

Implements :class:`sgi_release.trial.Actions` with asynchronous ROS calls (service futures
with done-callbacks, the controller's parameter service) and drives the
:class:`~sgi_release.trial.Trial` state machine from a 10 ms timer and from the
subscriptions (IMU, battery, controller trigger). Everything runs on one single-threaded
executor, so the state machine is only ever touched from one thread. ``finished`` (a
Future) completes when the trial reaches ``done`` or ``failed``.

Inputs are untrusted: a message on a String topic that is not its record (not JSON, not an
object, wrong types) is a counted, logged rejection (``rejected``, by topic), never an
exception; and an exception escaping any callback is reported and aborts the trial through
its cleanup (controller disarmed, pump off, bag closed) instead of killing the node first.
The controller's ``controller/state`` faults and the recorder's ``recorder/status``
(state ``failed``, ``dropped`` growing, ``messages`` short of ``received``) make an
otherwise complete trial ``invalid``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
import functools
import math
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.client import Client
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.task import Future
from sensor_msgs.msg import BatteryState, Imu
from sgi_common import topics
from sgi_common.cdr import CdrError, imu_stamp_and_omega_z
from sgi_common.condition import TrialCondition
from sgi_common.records import (
    ControllerState,
    ControllerTrigger,
    DeviceTrigger,
    MetadataRecord,
    RecordError,
    RecorderStatus,
    TrialEvent,
)
from sgi_common.ros.draining import create_draining_subscription
from sgi_common.ros.qos import topic_profile
from std_msgs.msg import Float32, String
from std_srvs.srv import Trigger

from sgi_release.summary import TrialSummary, write_summary_json
from sgi_release.trial import Done, Trial, TrialConfig, silence_rule_problem

# Deeper than the publisher's history: a busy tick must not lose the samples of the fall.
IMU_SUB_DEPTH = 5000
DIAGNOSTICS_SUB_DEPTH = 50  # every node's /diagnostics arrives here
TICK_PERIOD_S = 0.01
IMU_FRESH_S = 0.5  # check_boards: an IMU sample at most this old
RELEASE_DIAG_FRESH_S = 3.0  # ... and a release-node status this recent that hears the IMU
RELEASE_DIAG_NAME = 'sgi_release: release board'
# Before the release: wait (at most this long) for a release-node status, stamped after the
# request, that would not refuse, so the recorder's "recording" has reached it too.
RELEASE_READY_WAIT_S = 3.0
RECORDER_CATCH_UP_S = 10.0  # stop_bag: wait at most this long for the recorder to catch up
REJECT_LOG_PERIOD_S = 5.0  # a stray publisher's garbage is logged at most this often per topic


@dataclass(frozen=True, slots=True)
class RunnerSettings:
    """Where the trial's files go and which nodes it talks to."""

    trial_id: str
    output_dir: Path
    summary_path: Path | None = None
    controller_node: str = 'controller_node'
    bridge_node: str = 'bridge_node'


class TrialRunnerNode(Node):
    """Runs one :class:`Trial`; ``finished`` resolves to the final summary."""

    def __init__(self, condition: TrialCondition, config: TrialConfig,
                 settings: RunnerSettings) -> None:
        super().__init__('trial_runner')
        self.settings = settings
        self.finished: Future = Future()
        self.summary: TrialSummary | None = None
        self.summary_files: list[Path] = []
        self._last_imu_s: float | None = None
        self._recorder_seen = False
        self._check: tuple[Done, float] | None = None
        self._check_missing: list[str] = []
        self._abort_reason: str | None = None
        self._interrupted = False
        self._release_hears_imu_s: float | None = None
        self._pending_release: tuple[Done, float] | None = None
        # Stamp (node clock, s) of the newest release-node status that would not refuse.
        self._release_clear_at_s = -math.inf
        self._pending_metadata: dict[str, Done] = {}
        self._imu_since_bag: int | None = None  # IMU messages we got while the bag is open
        self._recorder_messages = 0
        self._pending_stop: tuple[Done, float] | None = None
        self.rejected: dict[str, int] = {}  # topic -> messages refused as unreadable
        self.callback_errors = 0
        self._recorder_dropped: int | None = None  # the last status's total
        self._dropped_at_start: int | None = None  # ... when recorder/start was asked
        self._recorder_received: int | None = None
        self._received_at_stop: int | None = None
        self._bag_path: str | None = None
        self._bag_confirmed = False  # a status said recording into our bag
        self._bag_problems: list[str] = []
        # controller/state faults count from the arm's own disarm on (older ones are latched
        # records of an earlier trial, delivered in order before that disarm's state).
        self._faults_count = False
        self._controller_silence_s: object = None  # from the controller's state record
        self._silence_rule: str | None = None  # None: not checked yet; '' fine; else why not

        self._trigger_clients: dict[str, Client] = {
            name: self.create_client(Trigger, name) for name in (
                'magnet/hold', 'magnet/release', 'trial/end', 'calibrate_gyro',
                'controller/arm', 'controller/disarm', 'recorder/start', 'recorder/stop')}
        self._params_client = self.create_client(
            # Relative unless given with a leading '/': the controller in this node's
            # namespace, so a rig's graph runs unchanged under a namespace.
            SetParameters, f"{settings.controller_node.rstrip('/')}/set_parameters")
        # The bridge's request timeout and poll period, for the IMU-silence rule (no such
        # service with sim_node in the bridge's place: nothing polls, no rule to check).
        self._bridge_params_client = self.create_client(
            GetParameters, f"{settings.bridge_node.rstrip('/')}/get_parameters")
        self._metadata_pub = self.create_publisher(String, topics.TRIAL_METADATA.name,
                                                   topic_profile(topics.TRIAL_METADATA))
        self._events_pub = self.create_publisher(String, topics.TRIAL_EVENTS.name,
                                                 topic_profile(topics.TRIAL_EVENTS))

        def subscribe(msg_type: type, topic: topics.Topic, callback: Callable,
                      depth: int | None = None, raw: bool = False) -> None:
            # Draining: a burst of IMU samples is taken in one callback (sgi_common.ros.draining).
            create_draining_subscription(self, msg_type, topic.name,
                                         self._guarded(topic.name, callback),
                                         topic_profile(topic, depth), raw=raw)

        # Raw: the two fields are read from the CDR bytes (see imu_stamp_and_omega_z).
        subscribe(Imu, topics.IMU, self._on_imu, IMU_SUB_DEPTH, raw=True)
        subscribe(BatteryState, topics.BATTERY, self._on_battery)
        subscribe(Float32, topics.PUMP_DUTY, self._on_pump_duty)
        subscribe(String, topics.CONTROLLER_TRIGGER, self._on_trigger)
        subscribe(String, topics.AUTONOMOUS_TRIGGERED, self._on_device_trigger)
        subscribe(String, topics.RECORDER_STATUS, self._on_recorder_status)
        subscribe(String, topics.CONTROLLER_STATE, self._on_controller_state)
        subscribe(DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics,
                  DIAGNOSTICS_SUB_DEPTH)
        self.trial = Trial(condition, self, self._now_s, config, trial_id=settings.trial_id)
        self._last_step = self.trial.step
        self.create_timer(TICK_PERIOD_S, self._guarded('tick', self._on_tick))
        self.trial.start()

    # ---- inputs ----------------------------------------------------------------------------
    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _guarded(self, what: str, callback: Callable) -> Callable:
        """``callback`` that cannot kill the node: an escaping exception is logged, counted
        and ends the trial through its cleanup (an exception in an rclpy callback would end
        the spin, and with it the cleanup, leaving the controller armed and the bag open)."""

        @functools.wraps(callback)
        def guarded(*args: object) -> None:
            try:
                callback(*args)
            except Exception as exc:  # noqa: BLE001 - reported, then the trial is aborted
                self.callback_errors += 1
                self.get_logger().error(f'{what}: {type(exc).__name__}: {exc}; ending the '
                                        'trial through its cleanup')
                if what == 'tick' and self.callback_errors > 3:
                    self._emergency_cleanup(f'{what}: {exc}')
                elif not self.trial.finished:
                    self.request_abort(f'internal error in {what}: {type(exc).__name__}: '
                                       f'{exc}')

        return guarded

    def _emergency_cleanup(self, reason: str) -> None:
        """The state machine itself keeps failing: disarm and close the bag directly, once."""
        if self.finished.done():
            return
        self.get_logger().error(f'trial cannot continue ({reason}): disarming the controller '
                                'and stopping the recorder directly')
        for name in ('controller/disarm', 'recorder/stop'):
            client = self._trigger_clients[name]
            if client.service_is_ready():
                client.call_async(Trigger.Request())
        self.finished.set_result(None)

    def _reject(self, topic: str, exc: Exception) -> None:
        """Count and log (throttled per topic) a message that is not its topic's record."""
        self.rejected[topic] = self.rejected.get(topic, 0) + 1
        self.get_logger().warning(
            f'rejected {topic} message #{self.rejected[topic]}: {exc}',
            throttle_duration_sec=REJECT_LOG_PERIOD_S)

    def _on_imu(self, cdr: bytes) -> None:
        self._last_imu_s = self._now_s()
        if self._imu_since_bag is not None:
            self._imu_since_bag += 1
        try:
            stamp_ns, omega_z = imu_stamp_and_omega_z(cdr)
        except CdrError as exc:
            self.get_logger().error(f'unreadable imu/data_raw: {exc}', throttle_duration_sec=5.0)
            return
        self.trial.on_imu(stamp_ns * 1e-9, omega_z)

    def _on_battery(self, msg: BatteryState) -> None:
        self.trial.on_battery(float(msg.voltage))

    def _on_pump_duty(self, msg: Float32) -> None:
        self.trial.on_pump_duty(float(msg.data), self._now_s())

    def _on_trigger(self, msg: String) -> None:
        try:
            record = ControllerTrigger.from_json(msg.data)
        except RecordError as exc:
            self._reject(topics.CONTROLLER_TRIGGER.name, exc)
            return
        self.trial.on_trigger(record.to_dict())

    def _on_device_trigger(self, msg: String) -> None:
        if msg.data.strip() == 'null':
            return  # cleared: nothing triggered
        try:
            record = DeviceTrigger.from_json(msg.data)
        except RecordError as exc:
            self._reject(topics.AUTONOMOUS_TRIGGERED.name, exc)
            return
        self.trial.on_device_trigger(
            {'seq': record.seq, 't_us': record.t_us, 'stamp_ns': record.stamp_ns})

    def _on_controller_state(self, msg: String) -> None:
        try:
            state = ControllerState.from_json(msg.data)
        except RecordError as exc:
            self._reject(topics.CONTROLLER_STATE.name, exc)
            return
        self._controller_silence_s = state.config.get('imu_silence_timeout_s')
        if state.fault is not None and state.armed and self._faults_count:
            self.trial.on_controller_fault(state.fault, self.get_clock().now().nanoseconds,
                                           f'controller/state {state.condition}')

    def _on_recorder_status(self, msg: String) -> None:
        try:
            status = RecorderStatus.from_json(msg.data)
        except RecordError as exc:
            self._reject(topics.RECORDER_STATUS.name, exc)
            return
        self._recorder_seen = True
        self._recorder_dropped = status.dropped
        ours = self._bag_path is not None and status.bag == self._bag_path
        if ours and status.recording:
            self._bag_confirmed = True
            self._recorder_received = status.received
        if self._bag_confirmed and self._imu_since_bag is not None and (
                status.state == 'failed' or (ours and not status.recording)):
            # Our bag was being written and the recorder stopped writing it on its own.
            self._bag_problem(f'recorder {status.state or "stopped recording"} while the bag '
                              f'was open: {status.failure or "no reason given"}')
        if not status.recording:
            return
        self._recorder_messages = status.messages
        # The recorder lists the metadata records in the open bag: ours is in it now.
        for name in [n for n in self._pending_metadata if n in status.metadata]:
            self._pending_metadata.pop(name)(True, f'{name} in the bag')

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        # The release node subscribes to the IMU itself; discovery may lag behind ours.
        for status in msg.status:
            if status.name != RELEASE_DIAG_NAME:
                continue
            refusing = next((kv.value for kv in status.values if kv.key == 'would_refuse'), '')
            if 'IMU silent' not in refusing:
                self._release_hears_imu_s = self._now_s()
            stamp_s = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            if not refusing:
                self._release_clear_at_s = max(self._release_clear_at_s, stamp_s)
            if self._pending_release is not None and not refusing \
                    and stamp_s >= self._pending_release[1]:
                done, _ = self._pending_release
                self._pending_release = None
                self._trigger('magnet/release', done)

    # ---- run_node hooks: the first SIGINT/SIGTERM aborts through the cleanup -------------
    def on_stop_signal(self, signum: int) -> bool:
        """End the trial through its cleanup (pump off, bag closed) while ROS still works;
        a second signal makes run_node leave at once (exit 130)."""
        self._interrupted = True
        self.request_abort(f'interrupted by signal {signum}')
        return True

    def is_done(self) -> bool:
        return self.finished.done()

    def exit_code(self) -> int:
        """Print the summary; 0 if the trial succeeded, 130 if a signal aborted it, else 1."""
        summary = self.summary
        if summary is None:
            return 1
        print(summary.text(), flush=True)
        print('summary: ' + ', '.join(str(p) for p in self.summary_files), flush=True)
        if summary.outcome == 'ok':
            return 0
        if summary.outcome == 'invalid':
            print('INVALID: ' + '; '.join(summary.invalid_reasons), flush=True)
            return 1
        print(f'FAILED at step {summary.failed_step}: {summary.failure}', flush=True)
        return 130 if self._interrupted else 1

    def request_abort(self, reason: str) -> None:
        """Ctrl-C / SIGTERM: end the trial through the cleanup (pump off, bag closed)."""
        self._abort_reason = reason

    def _on_tick(self) -> None:
        if self._abort_reason:
            reason, self._abort_reason = self._abort_reason, None
            self.trial.abort(reason)
        if self._check is not None and self.trial.step.value != 'check_boards':
            self._check = None
        if self._check is not None:
            self._poll_check()
        if self._pending_stop is not None:
            self._poll_stop()
        if self._pending_release is not None:
            if self.trial.step.value != 'release':
                self._pending_release = None
            else:
                self._poll_release()
        self.trial.on_tick()
        if self.trial.step is not self._last_step:
            self._last_step = self.trial.step
            self._event(self.trial.step.value)
        if self.trial.finished and not self.finished.done():
            self._finish()

    def _event(self, text: str) -> None:
        self.get_logger().info(f'[{self.settings.trial_id}] {text}')
        self._events_pub.publish(String(data=TrialEvent(
            self.settings.trial_id, text, self.get_clock().now().nanoseconds).to_json()))

    # ---- Actions ---------------------------------------------------------------------------
    def check_boards(self, done: Done) -> None:
        self._check = (done, self._now_s())

    def _poll_check(self) -> None:
        done, _since = self._check
        missing = [name for name, client in self._trigger_clients.items()
                   if not client.service_is_ready()]
        if not self._params_client.service_is_ready():
            missing.append(self._params_client.srv_name)
        now = self._now_s()
        if self._last_imu_s is None or now - self._last_imu_s >= IMU_FRESH_S:
            missing.append('imu/data_raw')
        if not self._recorder_seen:
            missing.append('recorder/status')
        if self._release_hears_imu_s is None \
                or now - self._release_hears_imu_s >= RELEASE_DIAG_FRESH_S:
            missing.append('release_node hearing imu/data_raw (its /diagnostics)')
        if self._controller_silence_s is None:
            missing.append('controller/state')
        self._check_missing = missing
        if missing:
            return  # not yet; the trial's check timeout reports what is still missing
        if self._silence_rule in (None, 'pending'):
            if self._silence_rule is None:
                self._check_silence_rule()
            return
        self._check = None
        if self._silence_rule:
            done(False, self._silence_rule)
            return
        self._trigger('magnet/hold', done)

    def _check_silence_rule(self) -> None:
        """Ask the bridge (once) for the two values the IMU-silence rule needs."""
        if not self._bridge_params_client.service_is_ready():
            bridge = self.settings.bridge_node.rstrip('/').rpartition('/')[2]
            if any(name == bridge for name, _ns in self.get_node_names_and_namespaces()):
                return  # the bridge is there, its service not discovered yet: next poll
            self._silence_rule = ''  # no bridge (sim_node in its place)
            self.get_logger().info('no bridge parameter service: the IMU-silence rule is not '
                                   "checked (sim_node in the bridge's place)")
            return
        self._silence_rule = 'pending'
        request = GetParameters.Request()
        request.names = ['request_timeout_s', 'poll_period_s']
        future = self._bridge_params_client.call_async(request)

        def answered(f: Future) -> None:
            exc = f.exception()
            if exc is not None:
                self._silence_rule = f'bridge parameters for the IMU-silence rule: {exc}'
                return
            timeout_s, poll_s = (v.double_value for v in f.result().values)
            self._silence_rule = silence_rule_problem(self._controller_silence_s, timeout_s,
                                                      poll_s) or ''

        future.add_done_callback(answered)

    def calibrate(self, done: Done) -> None:
        self._trigger('calibrate_gyro', done)

    def arm(self, condition: TrialCondition, done: Done) -> None:
        # Disarm first: the controller refuses a condition change while armed.
        def set_condition(ok: bool, message: str) -> None:
            if not ok:
                done(False, f'controller/disarm before arming: {message}')
                return
            self._faults_count = True
            request = SetParameters.Request()
            request.parameters = [
                Parameter('mode', value=condition.mode.value).to_parameter_msg(),
                Parameter('omega_start_dps', value=float(condition.omega_start_dps)
                          ).to_parameter_msg(),
                Parameter('placement', value=condition.placement.value).to_parameter_msg()]
            future = self._params_client.call_async(request)
            future.add_done_callback(lambda f: params_set(f, request.parameters))

        def params_set(future: Future, sent: list[ParameterMsg]) -> None:
            exc = future.exception()
            if exc is not None:
                done(False, f'controller parameters: {exc}')
                return
            refused = [f'{p.name}: {r.reason}' for p, r in zip(
                sent, future.result().results, strict=True) if not r.successful]
            if refused:
                done(False, 'controller refused ' + '; '.join(refused))
                return
            self._trigger('controller/arm', done)

        self._trigger('controller/disarm', set_condition)

    def start_bag(self, done: Done) -> None:
        self._dropped_at_start = self._recorder_dropped

        def started(ok: bool, message: str) -> None:
            if ok:
                self._imu_since_bag = 0
                self._bag_path = message
            done(ok, message)

        self._trigger('recorder/start', started)

    def release(self, done: Done) -> None:
        since = self.trial.release_status_since_s
        if since is not None and self._release_clear_at_s >= since:
            self._trigger('magnet/release', done)  # cleared since the bag started
            return
        self._pending_release = (done, self._now_s() if since is None else since)

    def _poll_release(self) -> None:
        done, since = self._pending_release
        if self._now_s() - since >= RELEASE_READY_WAIT_S:
            # Still not ready: ask anyway; the release node's refusal names the reason.
            self._pending_release = None
            self._trigger('magnet/release', done)

    def disarm(self, done: Done) -> None:
        self._trigger('controller/disarm', done)

    def stop_bag(self, done: Done) -> None:
        # A recorder running behind would close the bag before the trial's last samples
        # reach it: first wait until it has written at least as many messages as we received
        # IMU samples since the bag opened (bounded, then close anyway).
        wait_s = min(RECORDER_CATCH_UP_S, 0.5 * self.trial.config.step_timeout_s)
        self._pending_stop = (done, self._now_s() + wait_s)
        # The recorder's own count, as of now: what it had received when the stop was asked
        # must be written. Its later counts keep growing while the stream goes on (a queue
        # always holds a few messages), and what it receives after the stop request is not
        # the trial's; the stop itself closes the bag only after everything queued before it.
        self._received_at_stop = self._recorder_received
        self._poll_stop()

    def _bag_problem(self, problem: str) -> None:
        if problem not in self._bag_problems:
            self._bag_problems.append(problem)
            self.get_logger().error(problem)

    def _poll_stop(self) -> None:
        done, deadline = self._pending_stop
        behind = (self._imu_since_bag or 0) - self._recorder_messages
        if self._received_at_stop is not None:
            # The recorder's own count: every message it received for the bag, written.
            behind = max(behind, self._received_at_stop - self._recorder_messages)
        if behind > 0 and self._now_s() < deadline and self.trial.failed_step is None:
            return
        self._pending_stop = None
        self._imu_since_bag = None
        if self.trial.failed_step is not None:
            self._trigger('recorder/stop', done)
            return
        if behind > 0:
            self._bag_problem(f'the recorder was still {behind} message(s) behind when the '
                              'bag was closed: the bag misses the end of the trial')

        def stopped(ok: bool, message: str) -> None:
            # The bag is closed and readable, but an incomplete one is no measurement.
            dropped = (self._recorder_dropped or 0) - (self._dropped_at_start or 0)
            if dropped > 0:
                self._bag_problem(f'the recorder dropped {dropped} message(s) while the bag '
                                  'was open')
            for problem in self._bag_problems:
                self.trial.on_bag_incomplete(problem)
            done(ok, message)

        self._trigger('recorder/stop', stopped)

    def write_metadata(self, record: dict[str, str], done: Done) -> None:
        # Done once recorder/status lists the record's name (or the step times out).
        if self._metadata_pub.get_subscription_count() == 0:
            done(False, 'nobody subscribes to trial/metadata (is the recorder running?)')
            return
        self._pending_metadata[record['name']] = done
        self._metadata_pub.publish(String(data=MetadataRecord.from_record(record).to_json()))

    def _trigger(self, name: str, done: Callable[[bool, str], None]) -> None:
        client = self._trigger_clients[name]
        if not client.service_is_ready():
            done(False, f'service {client.srv_name} not available')
            return
        future = client.call_async(Trigger.Request())

        def answered(f: Future) -> None:
            exc = f.exception()
            if exc is not None:
                done(False, f'{client.srv_name}: {exc}')
                return
            result = f.result()
            done(bool(result.success), result.message)

        future.add_done_callback(answered)

    # ---- the end ---------------------------------------------------------------------------
    def _finish(self) -> None:
        trial = self.trial
        summary = trial.summary
        if self.rejected:
            # Not a reason to fail the trial (we ignored them), but the operator should know.
            self.get_logger().warning('rejected unreadable messages: ' + ', '.join(
                f'{topic} {n}' for topic, n in sorted(self.rejected.items())))
        if trial.failed_step is not None and trial.failed_step.value == 'check_boards' \
                and self._check_missing:
            summary.failure += ' (missing: ' + ', '.join(self._check_missing) + ')'
        end_client = self._trigger_clients['trial/end']
        if trial.release_stamp_ns is not None and end_client.service_is_ready():
            # Fire and forget: the next hold ends the trial too.
            end_client.call_async(Trigger.Request())
        # The copy next to the bag first: the other one marks the trial finished (campaign).
        paths = []
        if trial.bag and Path(trial.bag).is_dir():
            paths.append(Path(trial.bag) / 'trial_summary.json')
        paths.append(self.settings.summary_path or
                     self.settings.output_dir / f'{self.settings.trial_id}.json')
        for path in paths:
            self.summary_files.append(write_summary_json(path, summary))
        self.summary = summary
        self.finished.set_result(summary)


def main(args: list[str] | None = None) -> int:
    """Parse the ``trial`` arguments, run one trial, return the exit code."""
    import sys

    from rclpy.utilities import remove_ros_args
    from sgi_common.ros.node_runner import run_node

    from sgi_release.errors import SgiReleaseError
    from sgi_release.trial_config import parse

    argv = sys.argv if args is None else ['trial', *args]
    try:
        ns, condition, config = parse(remove_ros_args(argv)[1:])
    except SgiReleaseError as exc:
        print(f'trial: {exc}', file=sys.stderr)
        return 2
    settings = RunnerSettings(ns.trial_id, ns.output_dir, ns.summary_path, ns.controller_node,
                              ns.bridge_node)
    return run_node(lambda: TrialRunnerNode(condition, config, settings), argv, name='trial')
