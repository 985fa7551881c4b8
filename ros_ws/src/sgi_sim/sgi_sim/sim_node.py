"""sim_node: the simulated intruder (and release fixture) in the place of the real boards.

``interface:=topics``: the node itself offers what the bridge and release nodes offer
(imu/data_raw, battery, pump/duty, autonomous/*, gyro_bias, calibrate_gyro, magnet/*,
release); ``interface:=http``: the device emulators (sgi_bridge.emulator) run in-process, fed by
the simulation, so the real bridge and release nodes talk HTTP to it. In both it publishes
``/clock`` and the ground truth (sim/pose, sim/twist, sim/torque, sim/bladder_torque,
sim/bladder_radius). A worker thread advances the plant sample by sample (lockstep with the
controller's ack, or paced at a real-time factor) and publishes; callbacks only queue
commands, so the executor never waits for the physics. Contract: docs/interfaces.md.
"""

from __future__ import annotations

import json
import signal
import sys
import threading
import time

import numpy as np
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.exceptions import InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import BatteryState, Imu, TimeReference
from std_msgs.msg import Float32, Header, String
from std_srvs.srv import SetBool, Trigger

from sgi_sim import ros_conv
from sgi_sim.imu_model import ImuModel, ImuModelConfig
from sgi_sim.plant import DemPlant, HoldAfter, ScriptedPlant
from sgi_sim.sim_clock import NS_PER_S, ActuationQueue, LockstepGate, PlantStepper, SampleClock
from sgi_sim.sim_errors import BoardStateError, SimConfigError
from sgi_sim.sim_params import PARAMETER_SPECS, check_value, side_wall_of
from sgi_sim.virtual_boards import VirtualIntruderBoard, VirtualReleaseBoard

STATUS_PERIOD_NS = 100_000_000  # battery and pump/duty every 0.1 s of sim time
CALIBRATION_WAIT_S = 60.0  # wall seconds a calibrate_gyro call may wait for its samples
RELEASE_DIAG_NAME = 'sgi_release: release board'  # the release node's status name


class SimNode(Node):
    """See the module docstring; parameters: :data:`sgi_sim.sim_params.PARAMETER_SPECS`."""

    def __init__(self) -> None:
        super().__init__('sim_node')
        self._params = {}
        for name, spec in PARAMETER_SPECS.items():
            value = self.declare_parameter(
                name, spec.default, ros_conv.descriptor(name, spec)).value
            self._params[name] = check_value(name, value)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        p = self._params
        self._interface = p['interface']
        self._dem: DemPlant | None = None
        self._rng = np.random.default_rng(p['seed'])
        self._imu = ImuModel(ImuModelConfig(
            rate_hz=p['imu.rate_hz'], gyro_fs_dps=p['imu.gyro_fs_dps'],
            accel_fs_g=p['imu.accel_fs_g'], offset_body_m=tuple(p['imu.offset_from_com_m']),
            gyro_bias_dps=tuple(p['imu.gyro_bias_dps']),
            accel_bias_g=tuple(p['imu.accel_bias_g']), noise=p['imu.noise']), self._rng)
        from sgi_common.firmware.mpu6050 import imu_noise_variances
        self._variances = imu_noise_variances(p['imu.rate_hz'])
        self._plant = HoldAfter(self._make_plant(), p['physics_duration_s'])
        self._sample_clock = SampleClock(p['imu.rate_hz'], round(p['sim_start_time_s'] * NS_PER_S))
        self._stepper = PlantStepper(self._plant, self._sample_clock,
                                     ActuationQueue(p['actuation_delay_s']))
        self._gate = LockstepGate(p['time_mode'] == 'lockstep', p['lockstep_timeout_s'])
        self._board = VirtualIntruderBoard(self._rng, self._imu.mpu.gyro_lsb_per_dps,
                                           battery_start_v=p['battery_start_v'])
        self._release_board = VirtualReleaseBoard(self._rng)
        self._interlocks = self._make_interlocks()

        self._cv = threading.Condition()
        self._inbox: list[tuple[str, object]] = []
        self._stop = threading.Event()
        self._calibration_done = threading.Event()
        self._calibration_result = None
        self._counts = {'samples': 0, 'pump_commands': 0, 'pump_refused': 0,
                        'releases': 0, 'late_samples': 0}
        self._warned: set[str] = set()
        self._last_status_ns = -STATUS_PERIOD_NS
        self._released_at_ns: int | None = None
        self.failure: Exception | None = None

        latched = ros_conv.LATCHED_QOS
        self._clock_pub = self.create_publisher(ros_conv.Clock, '/clock', 100)
        self._pose_pub = self.create_publisher(ros_conv.PoseStamped, 'sim/pose', 100)
        self._twist_pub = self.create_publisher(ros_conv.TwistStamped, 'sim/twist', 100)
        self._torque_pub = self.create_publisher(ros_conv.WrenchStamped, 'sim/torque', 100)
        self._bladder_torque_pub = self.create_publisher(
            ros_conv.WrenchStamped, 'sim/bladder_torque', 100)
        self._bladder_radius_pub = self.create_publisher(Float32, 'sim/bladder_radius', 100)
        self._diag_pub = self.create_publisher(ros_conv.DiagnosticArray, '/diagnostics', 10)
        services = MutuallyExclusiveCallbackGroup()
        topics = ReentrantCallbackGroup()
        # pump/command and the lockstep ack share one exclusive group: they run one at a
        # time in wait-set order, so a command sent before its ack is queued before it.
        lockstep = MutuallyExclusiveCallbackGroup()
        if self._interface == 'topics':
            self._imu_pub = self.create_publisher(Imu, 'imu/data_raw', ros_conv.SENSOR_QOS)
            self._time_ref_pub = self.create_publisher(TimeReference, 'imu/time_reference',
                                                       ros_conv.SENSOR_QOS)
            self._battery_pub = self.create_publisher(BatteryState, 'battery', 10)
            self._duty_pub = self.create_publisher(Float32, 'pump/duty', 10)
            self._triggered_pub = self.create_publisher(String, 'autonomous/triggered', latched)
            self._bias_pub = self.create_publisher(String, 'gyro_bias', latched)
            self._release_pub = self.create_publisher(TimeReference, 'release', latched)
            # Created BEFORE the ack subscription: when both are ready, rclpy's executor
            # takes the pump command first (it ranks subscriptions by creation order).
            self.create_subscription(Float32, 'pump/command', self._on_pump_command, 10,
                                     callback_group=lockstep)
            self.create_subscription(String, 'recorder/status', self._on_recorder_status,
                                     latched, callback_group=topics)
            self.create_service(Trigger, 'calibrate_gyro', self._on_calibrate,
                                callback_group=services)
            self.create_service(SetBool, 'autonomous/enable', self._on_autonomous,
                                callback_group=topics)
            self.create_service(Trigger, 'magnet/hold', self._on_hold, callback_group=topics)
            self.create_service(Trigger, 'magnet/release', self._on_release,
                                callback_group=topics)
            self.create_service(Trigger, 'trial/end', self._on_trial_end,
                                callback_group=topics)
            self._http = None
        else:
            self._http = self._start_http()
        self._ack_topic = p['lockstep_ack_topic']
        self.create_subscription(Header, self._ack_topic, self._on_ack, 100,
                                 callback_group=lockstep)
        self.create_timer(p['diagnostics_period_s'], self._publish_diagnostics)
        self._worker = threading.Thread(
            target=self._run if self._http is None else self._run_http, name='sim-worker',
            daemon=True)
        self._worker.start()
        self.get_logger().info(
            f'sim_node ready: interface={self._interface} plant={self._plant.name} '
            f'time_mode={p["time_mode"]} rate={p["imu.rate_hz"]} Hz')

    # ---- construction --------------------------------------------------------------------
    def _make_plant(self):
        p = self._params
        if p['plant'] == 'scripted':
            if p['dem.side_wall'] != 'none':
                raise SimConfigError('dem.side_wall', p['dem.side_wall'],
                                     'needs plant dem (the scripted stand-in has no walls)')
            return ScriptedPlant()
        side_wall = side_wall_of(p['dem.side_wall'])
        wall_text = '' if side_wall is None else (
            f', {side_wall} side wall {p["dem.side_wall_gap_m"]} m from the rim (walled bed)')
        self.get_logger().info(
            f'DEM plant: ballast {p["dem.ballast"]}, bed seed {p["dem.bed_seed"]}{wall_text} '
            '(a bed not in the cache is prepared now: minutes)')
        self._dem = DemPlant.from_settings(p['dem.ballast'], p['dem.bed_seed'],
                                           p['dem.scene_file'], side_wall=side_wall,
                                           side_wall_gap_m=p['dem.side_wall_gap_m'])
        return self._dem

    def _make_interlocks(self):
        from sgi_release.interlocks import InterlockConfig, ReleaseInterlocks

        p = self._params
        return ReleaseInterlocks(InterlockConfig(
            imu_silence_timeout_s=p['imu_silence_timeout_s'],
            recorder_status_timeout_s=p['recorder_status_timeout_s'],
            require_magnet_holding=p['require_magnet_holding'], require_imu=p['require_imu'],
            require_gyro_calibration=p['require_gyro_calibration'],
            require_recording=p['require_recording']))

    def _start_http(self):
        from sgi_sim.sim_http import BufferedSimMotion, start_boards

        p = self._params
        self._motion = BufferedSimMotion(self._stepper, self._imu, p['actuation_delay_s'])
        boards = start_boards(
            self._motion, p['imu.rate_hz'], p['imu.gyro_fs_dps'], p['imu.accel_fs_g'],
            p['imu.gyro_bias_dps'], p['imu.accel_bias_g'], p['imu.noise'], p['seed'],
            p['http.token'], p['battery_start_v'])
        # Host time is the time base here (the emulators run on it): /clock carries it too.
        self.create_timer(0.01, self._publish_wall_clock)
        print(f'INTRUDER_URL {boards[0].url}', flush=True)
        print(f'RELEASE_URL {boards[1].url}', flush=True)
        return boards

    def _publish_wall_clock(self) -> None:
        self._clock_pub.publish(ros_conv.clock_msg(time.time_ns()))

    # ---- parameters ------------------------------------------------------------------------
    def _on_set_parameters(self, params) -> SetParametersResult:
        updates = {}
        for param in params:
            spec = PARAMETER_SPECS.get(param.name)
            if spec is None:
                return SetParametersResult(successful=False,
                                           reason=f'unknown parameter {param.name}')
            # The value first: a bad one is refused for what is wrong with it, even when
            # the parameter could not change anyway.
            try:
                value = check_value(param.name, param.value)
            except SimConfigError as error:
                return SetParametersResult(successful=False, reason=str(error))
            if not spec.runtime and value != self._params.get(param.name):
                return SetParametersResult(
                    successful=False, reason=f'{param.name} is read at start only')
            updates[param.name] = value
        self._params.update(updates)
        if 'lockstep_timeout_s' in updates:
            self._gate.timeout_s = updates['lockstep_timeout_s']
        if any(k.startswith('require_') for k in updates):
            cfg = self._interlocks.config
            from dataclasses import replace
            self._interlocks.config = replace(cfg, **{
                k: v for k, v in updates.items() if k.startswith('require_')})
        return SetParametersResult(successful=True)

    # ---- callbacks (queue work for the worker; never wait for physics) ---------------------
    def _post(self, kind: str, value: object = None) -> None:
        with self._cv:
            self._inbox.append((kind, value))
            self._cv.notify_all()

    def _on_ack(self, msg: Header) -> None:
        with self._cv:
            self._gate.ack(ros_conv.time_ns(msg.stamp))
            self._cv.notify_all()

    def _on_pump_command(self, msg: Float32) -> None:
        self._post('pump', float(msg.data))

    def _on_recorder_status(self, msg: String) -> None:
        from sgi_release.interlocks import parse_recorder_status

        with self._cv:
            self._interlocks.on_recorder_status(parse_recorder_status(msg.data),
                                                self._sample_clock.now_ns)

    def _on_calibrate(self, request, response):
        self._calibration_done.clear()
        self._post('calibrate', self._params['calibration_samples'])
        if not self._calibration_done.wait(CALIBRATION_WAIT_S):
            response.success = False
            response.message = 'calibration samples did not arrive (sim not advancing?)'
            return response
        result, error = self._calibration_result
        if error is not None:
            response.success, response.message = False, error
        elif result.bias_counts is None:
            response.success, response.message = False, 'moving'
        else:
            response.success = True
            response.message = json.dumps({'gyro_bias_counts': list(result.bias_counts)})
        return response

    def _on_autonomous(self, request, response):
        p = self._params
        self._post('autonomous', (bool(request.data), p['autonomous.omega_start_dps'],
                                  p['autonomous.duty'], p['autonomous.latch']))
        response.success = True
        response.message = 'enabled' if request.data else 'disabled'
        return response

    def _on_hold(self, request, response):
        with self._cv:
            self._release_board.hold()
            self._interlocks.on_hold(self._sample_clock.now_ns)
        response.success, response.message = True, 'magnet on'
        return response

    def _on_release(self, request, response):
        from sgi_release.errors import InterlockRefused

        with self._cv:
            try:
                self._interlocks.check_release(self._sample_clock.now_ns)
                self._release_board.release()
            except (InterlockRefused, BoardStateError) as error:
                response.success, response.message = False, str(error)
                return response
            self._interlocks.on_release()
            done = threading.Event()
            self._inbox.append(('release', done))
            self._cv.notify_all()
        # Answer like the release node: the release instant and the board's time, as JSON.
        if not done.wait(CALIBRATION_WAIT_S):
            response.success, response.message = False, 'sim not advancing: release pending'
            return response
        stamp_ns = self._released_at_ns
        response.success = True
        response.message = json.dumps({'stamp_ns': stamp_ns, 't_us': stamp_ns // 1000 % 2 ** 32,
                                       'boot_id': self._release_board.boot_id})
        return response

    def _on_trial_end(self, request, response):
        with self._cv:
            was = self._interlocks.end_trial()
        response.success = True
        response.message = 'trial ended' if was else 'no trial was running'
        return response

    # ---- the worker ----------------------------------------------------------------------
    def _run(self) -> None:
        wall_anchor = time.monotonic()
        sim_anchor = self._sample_clock.now_ns
        try:
            while not self._stop.is_set():
                with self._cv:
                    if not self._wait_for_turn(wall_anchor, sim_anchor):
                        continue
                    inbox, self._inbox = self._inbox, []
                    if self._auto_release_due():
                        self._release_board.release()
                        self._interlocks.on_release()
                        inbox.append(('release', None))
                self._handle(inbox)
                self._take_sample()
        except Exception as error:  # noqa: BLE001 - reported, then the process exits 1
            self._worker_failed(error)

    def _run_http(self) -> None:
        try:
            while not self._stop.is_set():
                result = self._motion.work(self._stop)
                if result is None:
                    continue
                self._counts['samples'] += 1
                self._counts['late_samples'] = self._motion.late_samples
                if result.index % self._params['truth_decimation'] == 0:
                    self._publish_truth(result, self._motion.host_ns_of(result.stamp_ns))
        except Exception as error:  # noqa: BLE001 - reported, then the process exits 1
            self._worker_failed(error)

    def _worker_failed(self, error: Exception) -> None:
        if self._stop.is_set() or not self.context.ok():
            return  # shutting down (SIGINT invalidates the context under our publishers)
        self.failure = error
        self.get_logger().fatal(f'simulation stopped: {type(error).__name__}: {error}')
        self.context.try_shutdown()

    def _auto_release_due(self) -> bool:
        at_s = self._params['release_at_s']
        return (at_s > 0.0 and self._released_at_ns is None and self._release_board.magnet_on
                and self._sample_clock.now_ns >= round(at_s * NS_PER_S))

    def _wait_for_turn(self, wall_anchor: float, sim_anchor: int) -> bool:
        """With the lock held: True when the next sample may be taken now."""
        rtf = self._params['real_time_factor']
        ack_publishers = self.count_publishers(self._ack_topic)
        if self._gate.enabled and (ack_publishers > 0
                                   or self._params['lockstep_wait_for_acker']):
            if ack_publishers > 0 and self._gate.may_advance(time.monotonic(), ack_publishers):
                return True
            self._cv.wait(0.05)
            return False
        if rtf > 0.0:
            due = wall_anchor + (self._sample_clock.next_ns - sim_anchor) / NS_PER_S / rtf
            wait = due - time.monotonic()
            if wait > 0.0:
                self._cv.wait(min(wait, 0.05))
                return False
        if self._gate.enabled:
            self._gate.free_run_samples += 1
        return True

    def _handle(self, inbox: list[tuple[str, object]]) -> None:
        for kind, value in inbox:
            if kind == 'pump':
                self._counts['pump_commands'] += 1
                try:
                    duty = self._board.set_pump(value)
                except (BoardStateError, SimConfigError) as error:
                    self._counts['pump_refused'] += 1
                    self._warn_once('pump', f'pump/command {value!r} refused: {error}')
                    continue
                self._stepper.command('pump', duty)
                self._publish_duty()
            elif kind == 'release':
                command = self._stepper.command('release')
                self._released_at_ns = command.effective_ns
                self._counts['releases'] += 1
                if self._interface == 'topics':
                    self._release_pub.publish(ros_conv.release_msg(
                        command.effective_ns, command.effective_ns // 1000 % 2 ** 32,
                        f'sgi-sim-release/{self._release_board.boot_id}'))
                if value is not None:
                    value.set()
            elif kind == 'calibrate':
                try:
                    self._board.start_calibration(int(value))
                except (BoardStateError, SimConfigError) as error:
                    self._calibration_result = (None, str(error))
                    self._calibration_done.set()
            elif kind == 'autonomous':
                enabled, omega_start, duty, latch = value
                self._board.set_autonomous(enabled, omega_start, duty, latch)
                if not enabled:
                    self._triggered_pub.publish(String(data='null'))

    def _take_sample(self) -> None:
        result = self._stepper.step()
        stamp = result.stamp_ns
        counts = self._imu.counts(result.kinematics)
        device_us = (stamp - self._sample_clock.start_ns) // 1000
        board = self._board.take_sample(counts, device_us, stamp,
                                        self._sample_clock.period_ns / NS_PER_S)
        if board.pump_change is not None:
            self._stepper.command('pump', board.pump_change)
        with self._cv:
            self._gate.published(stamp, time.monotonic())
            self._interlocks.on_imu(stamp)
            self._interlocks.on_imu_boot_id(self._board.boot_id)
        self._counts['samples'] += 1
        self._clock_pub.publish(ros_conv.clock_msg(stamp))
        self._imu_pub.publish(ros_conv.imu_msg(
            stamp, self._params['frame_id'], board.counts, self._imu.mpu.gyro_lsb_per_dps,
            self._imu.mpu.accel_lsb_per_g, *self._variances))
        self._time_ref_pub.publish(ros_conv.time_reference_msg(
            stamp, self._params['frame_id'], device_us, f'{self._board.boot_id}:{board.seq}'))
        self._publish_board_events(board, stamp)
        if result.index % self._params['truth_decimation'] == 0:
            self._publish_truth(result, stamp)

    def _publish_board_events(self, board, stamp: int) -> None:
        if board.triggered is not None:
            t = board.triggered
            self._triggered_pub.publish(ros_conv.json_msg({
                'seq': t.seq, 't_us': t.t_us, 'stamp_ns': t.stamp_ns,
                'boot_id': self._board.boot_id}))
        if board.pump_change is not None:
            self._publish_duty()
        if board.calibration is not None:
            if board.calibration.bias_counts is not None:
                from sgi_release.interlocks import GyroBiasRecord

                self._bias_pub.publish(ros_conv.json_msg({
                    'boot_id': self._board.boot_id,
                    'bias_counts': list(board.calibration.bias_counts), 'stamp_ns': stamp}))
                with self._cv:
                    self._interlocks.on_gyro_bias(GyroBiasRecord(self._board.boot_id, stamp))
            self._calibration_result = (board.calibration, None)
            self._calibration_done.set()
        if stamp - self._last_status_ns >= STATUS_PERIOD_NS:
            self._last_status_ns = stamp
            self._battery_pub.publish(ros_conv.battery_msg(stamp, self._board.battery_v,
                                                           self._params['frame_id']))
            self._publish_duty()

    def _publish_duty(self) -> None:
        if self._interface == 'topics':
            self._duty_pub.publish(ros_conv.float_msg(self._board.pump_duty))

    def _publish_truth(self, result, stamp: int) -> None:
        s, frame = result.state, self._params['cell_frame_id']
        self._pose_pub.publish(ros_conv.pose_msg(stamp, frame, s.x_m, s.y_m, s.theta_rad))
        self._twist_pub.publish(ros_conv.twist_msg(stamp, frame, s.vx_m_s, s.vy_m_s,
                                                   s.omega_rad_s))
        self._torque_pub.publish(ros_conv.torque_msg(stamp, frame, s.torque_z_nm))
        self._bladder_torque_pub.publish(ros_conv.torque_msg(stamp, frame,
                                                             s.bladder_torque_z_nm))
        self._bladder_radius_pub.publish(ros_conv.float_msg(s.bladder_radius_m))

    # ---- diagnostics -----------------------------------------------------------------------
    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.get_logger().warning(text + ' (further ones are counted, not logged)')

    def _publish_diagnostics(self) -> None:
        gate = self._gate
        values = dict(self._counts)
        values.update({
            'sim_time_s': f'{self._sample_clock.now_ns / NS_PER_S:.6f}', 'plant': self._plant.name,
            'plant_frozen': self._plant.frozen, 'interface': self._interface,
            'acks_received': gate.acks_received, 'acks_missed': gate.acks_missed,
            'free_run_samples': gate.free_run_samples, 'boot_id': self._board.boot_id,
            'battery_v': f'{self._board.battery_v:.3f}', 'pump_duty': self._board.pump_duty})
        if self._dem is not None:
            # Where sgi_cell sits in the DEM region (the bag records /diagnostics): the pose
            # is relative to the release point, the wall distance is pose x - wall_x_cell_m.
            wall_x = self._dem.wall_x_cell_m
            values.update({'side_wall': self._params['dem.side_wall'],
                           'release_x_region_m': f'{self._dem.release_x_region_m:.6f}',
                           'wall_x_cell_m': 'none' if wall_x is None else f'{wall_x:.6f}'})
        if self._http is not None:
            intruder = self._http[0]
            values.update({'boot_id': intruder.boot_id, 'battery_v': intruder.battery_v,
                           'pump_duty': intruder.pump_duty,
                           'late_commands': self._motion.late_commands,
                           'plant_gave_up': self._motion.gave_up})
        level = 1 if gate.acks_missed or self._counts['pump_refused'] else 0
        message = 'lockstep acks missed' if gate.acks_missed else 'running'
        statuses = [ros_conv.diagnostic_status('sgi_sim: sim node', level, message, values)]
        if self._interface == 'topics':
            # Playing the release node: the same status name and key its users read
            # (the trial runner checks that the release side hears the IMU).
            now = self._sample_clock.now_ns
            with self._cv:
                refusals = self._interlocks.refusals(now)
            statuses.append(ros_conv.diagnostic_status(
                RELEASE_DIAG_NAME, 0, 'simulated release board', {
                    'magnet_on': self._release_board.magnet_on,
                    'boot_id': self._release_board.boot_id,
                    'would_refuse': '; '.join(str(r) for r in refusals)}))
        self._diag_pub.publish(ros_conv.diagnostics_msg(self._sample_clock.now_ns, statuses))

    def shutdown(self) -> None:
        self._stop.set()
        with self._cv:
            self._cv.notify_all()
        self._worker.join(timeout=5.0)
        if self._http is not None:
            self._motion.close()  # no more plant steps: the boards must not wait for them
            for board in self._http:
                board.stop()


def main(args=None) -> None:
    # rclpy's own SIGINT handler shuts the context down under the spinning executor, which
    # then sometimes raised RCLError (invalid wait set) and exited 1 instead of 0: these
    # handlers only ask the spin loop to end, and the node stops its worker first.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda _signum, _frame: stop.set())
    node = None
    exit_code = 0
    executor = MultiThreadedExecutor(num_threads=4)
    try:
        node = SimNode()
        executor.add_node(node)
        # spin_once returns after handing out work, or after 0.1 s idle to look at ``stop``;
        # a failed worker shuts the context down, which ends the loop too.
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (SimConfigError, InvalidParameterValueException) as error:
        # A bad start-up parameter: its name, value and reason, not a traceback.
        print(f'sim_node: refused parameters: {error}', file=sys.stderr, flush=True)
        exit_code = 2
    finally:
        if node is not None:
            node.shutdown()
            node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown()
    if node is not None and node.failure is not None:
        sys.exit(1)
    if exit_code:
        sys.exit(exit_code)
