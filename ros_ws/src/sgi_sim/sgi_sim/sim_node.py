"""sim_node: the simulated intruder (and release fixture) in the place of the real boards.

``interface:=topics``: the node itself offers what the bridge and release nodes offer
(imu/data_raw, battery, pump/duty, autonomous/*, gyro_bias, calibrate_gyro, magnet/*,
release); ``interface:=http``: the device emulators (sgi_bridge.emulator) run in-process, fed
by the simulation, so the real bridge and release nodes talk HTTP to it. In both it publishes
``/clock`` and the ground truth (sim/pose, sim/twist, sim/torque, sim/bladder_torque,
sim/bladder_radius). The sample loop, the lockstep protocol and the simulated boards are the
ROS-free :class:`sgi_sim.runner.SimRunner`, run by a worker thread; this module only wires
parameters, topics, services and timers to it (callbacks post work, never wait for the
physics). Contract: docs/interfaces.md.
"""

from __future__ import annotations

from dataclasses import replace
import os
import threading
import time
from typing import Any

import numpy as np
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import BatteryState, Imu, TimeReference
from sgi_common import secrets, topics
from sgi_common.control.pump_claim import CLAIM_SERVICE, claim_answer
from sgi_common.records import DeviceTrigger, GyroBias, LockstepAck, RecordError
from sgi_common.ros import diagnostics, parameters
from sgi_common.ros.node_runner import run_node
from sgi_common.ros.qos import QosKind, QuietEvents, profile, topic_profile
from sgi_common.ros.worker_inbox import WorkerInbox
from sgi_dem.ladder import REST_RUNGS, RUNGS
from std_msgs.msg import Float32, String
from std_srvs.srv import SetBool, Trigger

from sgi_sim import ros_conv
from sgi_sim.imu_model import ImuModel, ImuModelConfig
from sgi_sim.plant import DemPlant, HoldAfter, RomPlant, ScriptedPlant
from sgi_sim.runner import Answer, HopLog, RunnerSettings, SimRunner
from sgi_sim.sim_clock import (
    NS_PER_S,
    ActuationQueue,
    LockstepGate,
    PlantStepper,
    SampleClock,
    StepResult,
)
from sgi_sim.sim_errors import SimConfigError
from sgi_sim.sim_params import PARAMETERS, RUNTIME_PARAMETERS, side_wall_of
from sgi_sim.virtual_boards import VirtualIntruderBoard, VirtualReleaseBoard

#: Environment variable: a file to write the lockstep hops' wall times to at shutdown
#: (:class:`sgi_sim.runner.HopLog`; bench/bench_sim_node.py reads it).
HOP_LOG_ENV = 'SGI_SIM_HOP_LOG'
LOCKSTEP_INBOX_DEPTH = 100  # queued pump commands / acks the worker can take at once
CALIBRATION_WAIT_S = 60.0  # wall seconds a calibrate_gyro or release call may wait
RELEASE_DIAG_NAME = 'sgi_release: release board'  # the release node's status name
HARDWARE_ID = 'sgi_sim'


class TopicOutputs:
    """The runner's outputs (:class:`sgi_sim.runner.SimOutputs`) as the node's publishers."""

    def __init__(self, node: Node, params: dict, variances: tuple[float, float],
                 interface: str) -> None:
        def publisher(msg_type: type, topic: topics.Topic) -> Any:
            return node.create_publisher(msg_type, topic.name, topic_profile(topic))

        self._frame = params['frame_id']
        self._cell_frame = params['cell_frame_id']
        self._variances = variances
        self.imu_scales: tuple[float, float] | None = None  # (gyro LSB/dps, accel LSB/g)
        self._clock_pub = publisher(ros_conv.Clock, topics.CLOCK)
        self._pose_pub = publisher(ros_conv.PoseStamped, topics.SIM_POSE)
        self._twist_pub = publisher(ros_conv.TwistStamped, topics.SIM_TWIST)
        self._torque_pub = publisher(ros_conv.WrenchStamped, topics.SIM_TORQUE)
        self._bladder_torque_pub = publisher(ros_conv.WrenchStamped, topics.SIM_BLADDER_TORQUE)
        self._bladder_radius_pub = publisher(Float32, topics.SIM_BLADDER_RADIUS)
        self.diagnostics_pub = publisher(ros_conv.DiagnosticArray, topics.DIAGNOSTICS)
        if interface == 'topics':
            self._imu_pub = publisher(Imu, topics.IMU)
            self._time_ref_pub = publisher(TimeReference, topics.IMU_TIME_REFERENCE)
            self._battery_pub = publisher(BatteryState, topics.BATTERY)
            self._duty_pub = publisher(Float32, topics.PUMP_DUTY)
            self._triggered_pub = publisher(String, topics.AUTONOMOUS_TRIGGERED)
            self._bias_pub = publisher(String, topics.GYRO_BIAS)
            self._release_pub = publisher(TimeReference, topics.RELEASE)

    def clock(self, stamp_ns: int) -> None:
        self._clock_pub.publish(ros_conv.clock_msg(stamp_ns))

    def imu(self, stamp_ns: int, counts: tuple[int, ...], device_us: int, source: str) -> None:
        gyro_lsb_per_dps, accel_lsb_per_g = self.imu_scales
        self._imu_pub.publish(ros_conv.imu_msg(
            stamp_ns, self._frame, counts, gyro_lsb_per_dps, accel_lsb_per_g,
            *self._variances))
        self._time_ref_pub.publish(ros_conv.time_reference_msg(stamp_ns, self._frame,
                                                               device_us, source))

    def triggered(self, record: dict | None) -> None:
        self._triggered_pub.publish(String(data='null' if record is None
                                           else DeviceTrigger(**record).to_json()))

    def pump_duty(self, duty: float) -> None:
        self._duty_pub.publish(ros_conv.float_msg(duty))

    def gyro_bias(self, record: dict) -> None:
        self._bias_pub.publish(String(data=GyroBias(**record).to_json()))

    def battery(self, stamp_ns: int, voltage_v: float) -> None:
        self._battery_pub.publish(ros_conv.battery_msg(stamp_ns, voltage_v, self._frame))

    def release(self, stamp_ns: int, t_us: int, source: str) -> None:
        self._release_pub.publish(ros_conv.release_msg(stamp_ns, t_us, source))

    def truth(self, result: StepResult, stamp_ns: int) -> None:
        s, frame = result.state, self._cell_frame
        self._pose_pub.publish(ros_conv.pose_msg(stamp_ns, frame, s.x_m, s.y_m, s.theta_rad))
        self._twist_pub.publish(ros_conv.twist_msg(stamp_ns, frame, s.vx_m_s, s.vy_m_s,
                                                   s.omega_rad_s))
        self._torque_pub.publish(ros_conv.torque_msg(stamp_ns, frame, s.torque_z_nm))
        self._bladder_torque_pub.publish(ros_conv.torque_msg(stamp_ns, frame,
                                                             s.bladder_torque_z_nm))
        self._bladder_radius_pub.publish(ros_conv.float_msg(s.bladder_radius_m))

    def wall_clock(self) -> None:
        """http mode: host time is the time base (the emulators run on it)."""
        self._clock_pub.publish(ros_conv.clock_msg(time.time_ns()))


class SimNode(QuietEvents, Node):
    """See the module docstring; parameters: :data:`sgi_sim.sim_params.PARAMETERS`."""

    def __init__(self) -> None:
        super().__init__('sim_node')
        # A token never is a parameter (readable on the domain, on the command line).
        secrets.refuse_token_parameters(parameters.start_overrides(self), secrets.SIM_TOKEN_ENV,
                                        names=('http.token',), file_parameter='http.token_file')
        # Declared without ROS's read-only flag: rclpy would refuse a change of a start-only
        # parameter before looking at its value; the node checks the value first, then says
        # the parameter is read at start only (_on_parameter_changes).
        self._params = parameters.declare(
            self, [replace(spec, read_only=False) for spec in PARAMETERS])
        parameters.on_set_check(self, PARAMETERS, self._on_parameter_changes)
        p = self._params
        self._interface = p['interface']
        self._dem: DemPlant | None = None
        rng = np.random.default_rng(p['seed'])
        imu = ImuModel(ImuModelConfig(
            rate_hz=p['imu.rate_hz'], gyro_fs_dps=p['imu.gyro_fs_dps'],
            accel_fs_g=p['imu.accel_fs_g'], offset_body_m=tuple(p['imu.offset_from_com_m']),
            gyro_bias_dps=tuple(p['imu.gyro_bias_dps']),
            accel_bias_g=tuple(p['imu.accel_bias_g']), noise=p['imu.noise']), rng)
        from sgi_common.firmware.mpu6050 import imu_noise_variances
        self._outputs = TopicOutputs(self, p, imu_noise_variances(p['imu.rate_hz']),
                                     self._interface)
        self._outputs.imu_scales = (imu.mpu.gyro_lsb_per_dps, imu.mpu.accel_lsb_per_g)
        self._rung = p['dem.rung']
        plant = self._make_plant()  # plant auto may change self._rung
        rest = None
        if self._rung in REST_RUNGS:
            from sgi_dem.trial import RestDetector  # the engine's import only when needed

            rest = RestDetector()
        self._plant = HoldAfter(plant, p['physics_duration_s'], rest=rest)
        clock = SampleClock(p['imu.rate_hz'], round(p['sim_start_time_s'] * NS_PER_S))
        self._stepper = PlantStepper(self._plant, clock, ActuationQueue(p['actuation_delay_s']))
        # The boards draw their boot ids from the generator after the IMU model: the order of
        # construction is part of what a seed reproduces.
        board = VirtualIntruderBoard(rng, imu.mpu.gyro_lsb_per_dps,
                                     battery_start_v=p['battery_start_v'])
        release_board = VirtualReleaseBoard(rng)
        self._ack_topic = p['lockstep_ack_topic']
        # topics mode: the worker itself waits for and takes the lockstep inputs (the ack and
        # pump/command), with no executor hand-off on the per-sample path (decision 010).
        self._inbox = WorkerInbox(self) if self._interface == 'topics' else None
        self.runner = SimRunner(
            self._stepper, imu, board, release_board, self._make_interlocks(),
            LockstepGate(p['time_mode'] == 'lockstep', p['lockstep_timeout_s']), self._outputs,
            RunnerSettings(real_time_factor=p['real_time_factor'],
                           wait_for_acker=p['lockstep_wait_for_acker'],
                           release_at_s=p['release_at_s'],
                           truth_decimation=p['truth_decimation']),
            ack_publishers=lambda: self.count_publishers(self._ack_topic),
            warn=lambda text: self.get_logger().warning(text),
            waiter=None if self._inbox is None else self._inbox.wait,
            wake_hook=None if self._inbox is None else self._inbox.wake,
            poll=None if self._inbox is None else self._inbox.take_all)
        self._hop_log_path = os.environ.get(HOP_LOG_ENV, '')
        if self._hop_log_path:
            self.runner.hop_log = HopLog()
        self._stop = threading.Event()
        self._recording: bool | None = None  # the last recorder/status seen
        self.failure: Exception | None = None

        services = MutuallyExclusiveCallbackGroup()
        reentrant = ReentrantCallbackGroup()
        if self._interface == 'topics':
            # Deeper than the publisher's history: every command counts for the lockstep.
            self._inbox.add(Float32, topics.PUMP_COMMAND.name,
                            profile(QosKind.COMMAND, depth=LOCKSTEP_INBOX_DEPTH),
                            self._on_pump_command)
            self._inbox.add(String, self._ack_topic,
                            profile(QosKind.HANDSHAKE, depth=LOCKSTEP_INBOX_DEPTH),
                            self._on_ack)
            self.create_subscription(String, topics.RECORDER_STATUS.name,
                                     self._on_recorder_status,
                                     topic_profile(topics.RECORDER_STATUS),
                                     callback_group=reentrant)
            self.create_service(Trigger, 'calibrate_gyro', self._on_calibrate,
                                callback_group=services)
            self.create_service(SetBool, 'autonomous/enable', self._on_autonomous,
                                callback_group=reentrant)
            # The bridge's pump claim (decision 008), so the same controller arms here.
            self.create_service(SetBool, CLAIM_SERVICE, self._on_claim,
                                callback_group=reentrant)
            self.create_service(Trigger, 'magnet/hold', self._on_hold, callback_group=reentrant)
            self.create_service(Trigger, 'magnet/release', self._on_release,
                                callback_group=reentrant)
            self.create_service(Trigger, 'trial/end', self._on_trial_end,
                                callback_group=reentrant)
            self._http = None
        else:
            self._http = self._start_http()
            # http mode cannot run in lockstep (the emulators sample on host time): an ack is
            # only counted, on the executor.
            self.create_subscription(String, self._ack_topic, self._on_ack,
                                     profile(QosKind.HANDSHAKE), callback_group=reentrant)
        self.create_timer(p['diagnostics_period_s'], self._publish_diagnostics)
        self._worker = threading.Thread(target=self._work, name='sim-worker', daemon=True)
        self._worker.start()
        self.get_logger().info(
            f'sim_node ready: interface={self._interface} plant={self._plant.name} '
            f'time_mode={p["time_mode"]} rate={p["imu.rate_hz"]} Hz')

    # ---- construction --------------------------------------------------------------------
    def _make_plant(self):
        p = self._params
        plant, rung = p['plant'], p['dem.rung']
        if plant == 'auto':
            choice = self._choose_rung()
            plant, rung = ('rom', 'default') if choice.is_rom else ('dem', choice.rung)
            self._rung = rung
        if plant == 'scripted':
            if p['dem.side_wall'] != 'none':
                raise SimConfigError('dem.side_wall', p['dem.side_wall'],
                                     'needs plant dem (the scripted stand-in has no walls)')
            return ScriptedPlant()
        if plant == 'rom':
            if p['dem.side_wall'] != 'none':
                raise SimConfigError('dem.side_wall', p['dem.side_wall'],
                                     'needs plant dem (the ROM models no side walls)')
            plant = RomPlant.from_settings(p['dem.ballast'], p['dem.scene_file'],
                                           p['rom.coefficients_file'])
            self.get_logger().info(f'ROM plant: ballast {p["dem.ballast"]}, coefficients '
                                   f'{plant.coefficients_source}')
            return plant
        side_wall = side_wall_of(p['dem.side_wall'])
        wall_text = '' if side_wall is None else (
            f', {side_wall} side wall {p["dem.side_wall_gap_m"]} m from the rim (walled bed)')
        rung_text = '' if rung == 'default' else f', numerics {rung} ({RUNGS[rung][0]})'
        self.get_logger().info(
            f'DEM plant: ballast {p["dem.ballast"]}, bed seed {p["dem.bed_seed"]}{wall_text}'
            f'{rung_text} (a bed not in the cache is prepared now: minutes)')
        self._dem = DemPlant.from_settings(p['dem.ballast'], p['dem.bed_seed'],
                                           p['dem.scene_file'], side_wall=side_wall,
                                           side_wall_gap_m=p['dem.side_wall_gap_m'],
                                           threads=p['dem.threads'],
                                           scene_changes=RUNGS[rung][1])
        return self._dem

    def _choose_rung(self):
        """plant auto: the ladder's choice for this scene (the controller's mode is not
        sim_node's to know, so every measured mode counts), logged with its reasons."""
        from sgi_dem.ladder import LadderError, SceneKind, choose, load_error_table
        from sgi_dem.scene import SceneConfig, default_scene

        p = self._params
        tolerances = {metric: value for metric, value in (
            ('final_rotation_deg', p['auto.tolerance_rotation_deg']),
            ('drift_cm', 100.0 * p['auto.tolerance_drift_m']),
            ('depth_cm', 100.0 * p['auto.tolerance_depth_m'])) if value > 0.0}
        scene = SceneConfig.from_yaml(p['dem.scene_file']) if p['dem.scene_file'] \
            else default_scene()
        kind = SceneKind(ballast_units=p['dem.ballast'],
                         bladder_angle_deg=scene.bladder.angle_deg,
                         side_wall=p['dem.side_wall'] != 'none')
        try:
            choice = choose(tolerances, kind,
                            load_error_table(p['auto.error_table_file'] or None))
        except LadderError as exc:
            raise SimConfigError('plant', 'auto', f'no rung chosen: {exc}') from exc
        for line in choice.reasons:
            self.get_logger().info(f'plant auto: {line}')
        return choice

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
        token, _source = secrets.load_token(p['http.token_file'], secrets.SIM_TOKEN_ENV)
        self._motion = BufferedSimMotion(self._stepper, self.runner.imu, p['actuation_delay_s'])
        boards = start_boards(
            self._motion, p['imu.rate_hz'], p['imu.gyro_fs_dps'], p['imu.accel_fs_g'],
            p['imu.gyro_bias_dps'], p['imu.accel_bias_g'], p['imu.noise'], p['seed'],
            token, p['battery_start_v'])
        # Host time is the time base here (the emulators run on it): /clock carries it too.
        self.create_timer(0.01, self._outputs.wall_clock)
        print(f'INTRUDER_URL {boards[0].url}', flush=True)
        print(f'RELEASE_URL {boards[1].url}', flush=True)
        return boards

    # ---- parameters ------------------------------------------------------------------------
    def _on_parameter_changes(self, changes: dict[str, Any]) -> str | None:
        """The changes passed their specs' checks: refuse a start-only one, else apply."""
        for name, value in changes.items():
            if name not in RUNTIME_PARAMETERS and value != self._params[name]:
                return f'{name} is read at start only'
        self._params.update(changes)
        runner = self.runner
        if 'real_time_factor' in changes:
            runner.set_settings(real_time_factor=changes['real_time_factor'])
        if 'lockstep_timeout_s' in changes:
            runner.gate.timeout_s = changes['lockstep_timeout_s']
        interlocks = {k: v for k, v in changes.items() if k.startswith('require_')}
        if interlocks:
            runner.interlocks.config = replace(runner.interlocks.config, **interlocks)
        return None

    # ---- callbacks: hand the work to the runner ------------------------------------------
    def _on_ack(self, msg: String) -> None:
        try:
            ack = LockstepAck.from_json(msg.data)
        except RecordError as error:
            self.runner.bad_ack(str(error))
            return
        self.runner.ack(ack.stamp_ns, ack.pump_commands)

    def _on_pump_command(self, msg: Float32) -> None:
        self.runner.pump(float(msg.data))

    def _on_recorder_status(self, msg: String) -> None:
        from sgi_release.interlocks import parse_recorder_status

        recording = parse_recorder_status(msg.data)
        changed = recording != self._recording
        self._recording = recording
        self.runner.recorder_status(recording)
        if changed:
            # What the release interlocks see changed: say so now, not at the next period
            # (the trial runner releases on the first status that would not refuse).
            self._publish_diagnostics()

    @staticmethod
    def _answer(response, answer: Answer):
        response.success, response.message = answer.success, answer.message
        return response

    def _on_calibrate(self, request, response):
        return self._answer(response, self.runner.calibrate(
            self._params['calibration_samples'], CALIBRATION_WAIT_S))

    def _on_autonomous(self, request, response):
        p = self._params
        self.runner.autonomous(bool(request.data), p['autonomous.omega_start_dps'],
                               p['autonomous.duty'], p['autonomous.latch'],
                               p['autonomous.max_on_ms'] or None)
        response.success = True
        response.message = 'enabled' if request.data else 'disabled'
        return response

    def _on_claim(self, request, response):
        """``pump/claim``: granted at once (a simulation has one controller); the release
        only answers (the controller's own pump/command 0 precedes it in the lockstep
        stream). Heartbeats are not watched: the lockstep already stops the plant when the
        controller stops acknowledging."""
        response.success = True
        if request.data:
            response.message = claim_answer(self.runner.claim_pump())
        else:
            self.runner.release_pump()
            response.message = 'released'
        return response

    def _on_hold(self, request, response):
        return self._answer(response, self.runner.hold())

    def _on_release(self, request, response):
        return self._answer(response, self.runner.request_release(CALIBRATION_WAIT_S))

    def _on_trial_end(self, request, response):
        return self._answer(response, self.runner.end_trial())

    # ---- the worker ----------------------------------------------------------------------
    def _work(self) -> None:
        try:
            if self._http is None:
                self.runner.run(self._stop)
            else:
                self.runner.run_buffered(self._motion, self._stop)
        except Exception as error:  # noqa: BLE001 - reported, then the process exits 1
            self._worker_failed(error)

    def _worker_failed(self, error: Exception) -> None:
        if self._stop.is_set() or not self.context.ok():
            return  # shutting down (SIGINT invalidates the context under our publishers)
        self.failure = error
        self.get_logger().fatal(f'simulation stopped: {type(error).__name__}: {error}')
        self.context.try_shutdown()

    # ---- diagnostics -----------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        runner = self.runner
        gate, board, now = runner.gate, runner.board, runner.now_ns
        values = dict(runner.counts)
        values.update({
            'sim_time_s': f'{now / NS_PER_S:.6f}', 'plant': self._plant.name,
            'plant_frozen': self._plant.frozen, 'interface': self._interface,
            'acks_received': gate.acks_received, 'acks_missed': gate.acks_missed,
            'ack_commands_missing': gate.commands_missing,
            'pump_commands_received': gate.pump_commands_received,
            'free_run_samples': gate.free_run_samples, 'boot_id': board.boot_id,
            'battery_v': f'{board.battery_v:.3f}', 'pump_duty': board.pump_duty})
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
        level, message = runner.health()
        statuses = [diagnostics.diagnostic_status('sgi_sim: sim node', level, message, values,
                                                  HARDWARE_ID)]
        if self._interface == 'topics':
            # Playing the release node: the same status name and key its users read
            # (the trial runner checks that the release side hears the IMU).
            refusals = runner.refusals()
            statuses.append(diagnostics.diagnostic_status(
                RELEASE_DIAG_NAME, diagnostics.OK, 'simulated release board', {
                    'magnet_on': runner.release_board.magnet_on,
                    'boot_id': runner.release_board.boot_id,
                    'would_refuse': '; '.join(str(r) for r in refusals)}, HARDWARE_ID))
        self._outputs.diagnostics_pub.publish(diagnostics.diagnostic_array(now, statuses))

    def before_shutdown(self, _executor) -> None:
        """run_node's last words: stop the worker while the context is still up."""
        self.shutdown()

    def exit_code(self) -> int:
        """1 if the simulation stopped on an error (logged), else 0."""
        return 1 if self.failure is not None else 0

    def destroy_node(self) -> None:
        self.shutdown()  # also after a failed worker shut the context down
        super().destroy_node()

    def shutdown(self) -> None:
        """Stop the worker (and in http mode the emulated boards); idempotent."""
        if self._stop.is_set() and not self._worker.is_alive():
            return
        self._stop.set()
        self.runner.wake()
        self._worker.join(timeout=5.0)
        if self.runner.hop_log is not None:
            self.runner.hop_log.write(self._hop_log_path)
        if self._http is not None:
            self._motion.close()  # no more plant steps: the boards must not wait for them
            for board in self._http:
                board.stop()


def main(args: list[str] | None = None) -> int:
    # Four threads: calibrate_gyro and magnet/release wait (in their own threads) for the
    # samples the worker takes while the ack keeps arriving.
    return run_node(SimNode, args, name='sim_node', threads=4,
                    config_errors=(SimConfigError,))


if __name__ == '__main__':
    main()
