"""``bridge_demo``: emulator + bridge as separate processes, a subscriber, figures vs truth.

Starts a release-board emulator and an intruder emulator (scripted rotation, 1 kHz,
50 ppm drift, the loop jitter of contract 1.1, 2 ms reply jitter, ground-truth file), the
bridge node, subscribes to ``imu/data_raw`` + ``imu/time_reference`` for ``--seconds``,
opens the magnet so the intruder rotates, then prints rate, published/expected, drops,
duplicates and the stamp error against the emulator's truth; ends every process by pid.
``bench/bench_bridge.py`` runs the same session with more measurements, and
:func:`run_fault_timeline` (a jittered board through a reboot with a ``t_us`` wrap, slow
replies, bad rows, 5xx, an outage and oversized bodies, healthy stretches between).

rclpy is imported inside functions only: the module stays importable without ROS (the
workspace test imports every non-node module with ROS blocked).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass, field
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time

from sgi_bridge.errors import DeviceError
from sgi_bridge.stream_check import (
    STAMP_OFFSET_KEY,
    StreamStats,
    analyze_stream,
    read_truth_file,
)

_LISTENING = re.compile(r'LISTENING (http://127\.0\.0\.1:\d+)')


def ensure_local_dds() -> None:
    """Keep DDS on this machine and in a domain of our own, unless the caller chose."""
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 200))


def installed_executable(name: str) -> Path:
    """``lib/sgi_bridge/<name>``, what ``ros2 run sgi_bridge <name>`` runs."""
    from ament_index_python.packages import get_package_prefix

    return Path(get_package_prefix('sgi_bridge')) / 'lib' / 'sgi_bridge' / name


class ChildProcess:
    """A child with its output in a log file, ended by pid (SIGINT, then TERM, then KILL)."""

    def __init__(self, argv: Sequence[str | Path], log_path: Path) -> None:
        self.log_path = log_path
        self._log = open(log_path, 'wb')  # noqa: SIM115 - closed in stop()
        env = dict(os.environ, PYTHONUNBUFFERED='1', RCUTILS_LOGGING_BUFFERED_STREAM='0')
        self.popen = subprocess.Popen([str(a) for a in argv], stdout=self._log,
                                      stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                      env=env)

    @property
    def pid(self) -> int:
        return self.popen.pid

    def output(self) -> str:
        return self.log_path.read_text(errors='replace')

    def wait_for(self, pattern: re.Pattern, timeout_s: float) -> re.Match:
        deadline = time.monotonic() + timeout_s
        pause = threading.Event()
        while time.monotonic() < deadline:
            match = pattern.search(self.output())
            if match:
                return match
            if self.popen.poll() is not None:
                break
            pause.wait(0.02)
        raise RuntimeError(f'{self.log_path.name}: no {pattern.pattern!r} within {timeout_s} s '
                           f'(exit code {self.popen.poll()}):\n{self.output()[-2000:]}')

    def cpu_seconds(self) -> float:
        """utime + stime of the process so far, from /proc/<pid>/stat."""
        fields = Path(f'/proc/{self.pid}/stat').read_text().rsplit(')', 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')

    def stop(self, grace_s: float = 8.0) -> int | None:
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if self.popen.poll() is not None:
                break
            self.popen.send_signal(sig)
            try:
                self.popen.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                continue
        self._log.close()
        return self.popen.returncode


@dataclass
class SessionResult:
    stats: StreamStats
    rate_hz: int
    #: Wall time of the measured window, s.
    seconds: float
    bridge_cpu_s_per_1000: float | None = None
    pump_round_trips_ms: list[float] = field(default_factory=list)
    bridge_exit_code: int | None = None
    #: The bridge's own /diagnostics key/values at the end of the window.
    bridge_diagnostics: dict[str, str] = field(default_factory=dict)
    bridge_log_tail: str = ''



def _watch_link_diagnostics(node) -> dict[str, str]:
    """The bridge's newest 'sgi_bridge: intruder link' diagnostics values, kept up to date
    by a subscription on ``node`` (the dict is replaced in place at each status)."""
    from diagnostic_msgs.msg import DiagnosticArray

    diagnostics: dict[str, str] = {}

    def on_diagnostics(msg) -> None:
        for status in msg.status:
            if status.name == 'sgi_bridge: intruder link':
                diagnostics.clear()
                diagnostics.update({kv.key: kv.value for kv in status.values})

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)
    return diagnostics

def _stamp_offset_ns(diagnostics: dict[str, str], bridge: ChildProcess) -> int:
    """The bridge's stamps minus the monotonic clock, ns, from its diagnostics."""
    value = diagnostics.get(STAMP_OFFSET_KEY)
    if value is None or not value.lstrip('-').isdigit():
        raise RuntimeError(f'the bridge reported no {STAMP_OFFSET_KEY!r} in its diagnostics '
                           f'(got {value!r}):\n{bridge.output()[-2000:]}')
    return int(value)


def run_session(rate_hz: int = 1000, seconds: float = 5.0, drift_ppm: float = 50.0,
                jitter_ms: float = 2.0, pump_commands: int = 0, settle_s: float = 1.5,
                workdir: Path | None = None, log=print,
                loop_jitter: bool = True) -> SessionResult:
    """Run emulators + bridge + subscriber for ``seconds`` and compare with the truth.

    ``loop_jitter``: the board reads its samples on a jittered loop (contract 1.1), as a
    real ESP32 serving Wi-Fi does; ``jitter_ms`` is the delay added to each HTTP reply.

    ``pump_commands``: that many ``pump/command`` round trips (topic -> duty visible in
    ``GET /info``) measured during the run.
    """
    ensure_local_dds()
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from std_msgs.msg import Float32

    from sgi_bridge.firmware_client import IntruderClient, ReleaseClient
    from sgi_bridge.ros_conv import ImuStreamRecorder

    tmp = Path(workdir) if workdir else Path(tempfile.mkdtemp(prefix='sgi_bridge_demo_'))
    truth_path = tmp / 'truth.csv'
    procs: list[ChildProcess] = []
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('bridge_demo_observer', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    def spin_until_shutdown() -> None:
        try:
            executor.spin()
        except ExternalShutdownException:
            pass

    spin = threading.Thread(target=spin_until_shutdown, daemon=True)
    try:
        release = ChildProcess([installed_executable('release_emulator')],
                               tmp / 'release_emulator.log')
        procs.append(release)
        release_url = release.wait_for(_LISTENING, 30).group(1)
        intruder = ChildProcess(
            [installed_executable('intruder_emulator'), '--rate-hz', str(rate_hz),
             '--drift-ppm', str(drift_ppm), '--jitter-ms', str(jitter_ms),
             '--motion', 'scripted', '--seed', '1', '--truth-file', str(truth_path),
             '--release-board', release_url,
             '--loop-jitter' if loop_jitter else '--no-loop-jitter'],
            tmp / 'intruder_emulator.log')
        procs.append(intruder)
        url = intruder.wait_for(_LISTENING, 30).group(1)
        recorder = ImuStreamRecorder(node)
        diagnostics = _watch_link_diagnostics(node)
        spin.start()
        bridge = ChildProcess([installed_executable('bridge_node'), '--ros-args', '-p',
                               f'device_url:={url}'], tmp / 'bridge_node.log')
        procs.append(bridge)
        log(f'emulator {url} ({rate_hz} Hz, {drift_ppm:g} ppm, {jitter_ms:g} ms jitter), '
            f'bridge pid {bridge.pid}, logs in {tmp}')
        pause = threading.Event()
        deadline = time.monotonic() + 60
        while len(recorder.imu) < rate_hz * settle_s and time.monotonic() < deadline:
            if bridge.popen.poll() is not None:
                raise RuntimeError(f'bridge_node exited:\n{bridge.output()[-2000:]}')
            pause.wait(0.05)
        if not recorder.imu:
            raise RuntimeError(f'no samples from the bridge:\n{bridge.output()[-2000:]}')
        start = len(recorder.imu)
        cpu_start = bridge.cpu_seconds()
        t_start = time.monotonic()
        ReleaseClient(release_url).set_magnet(False)  # the intruder falls and rotates
        round_trips: list[float] = []
        pump_thread = None
        if pump_commands:
            pump_thread = threading.Thread(
                target=lambda: round_trips.extend(_pump_round_trips(
                    node, Float32, IntruderClient(url), pump_commands, seconds)), daemon=True)
            pump_thread.start()
        t_end = t_start + seconds
        while time.monotonic() < t_end:
            pause.wait(min(0.1, max(t_end - time.monotonic(), 0)))
        end = len(recorder.imu)
        cpu_used = bridge.cpu_seconds() - cpu_start
        bridge_diagnostics = dict(diagnostics)
        measured_s = time.monotonic() - t_start
        if pump_thread is not None:
            pump_thread.join(timeout=10)
        imu = recorder.imu[start:end]
        # A starved subscriber may still be catching up on imu/time_reference.
        wait_deadline = time.monotonic() + 20
        while (not all(s in recorder.refs for _, s in imu)
               and time.monotonic() < wait_deadline):
            pause.wait(0.05)
        refs = dict(recorder.refs)
        bridge_code = bridge.stop()
        for proc in reversed(procs):
            proc.stop()  # the emulator flushes its truth file at exit
        # On the monotonic clock every process shares: a wall-clock step between the
        # emulator's and the bridge's starts moves neither the truth nor the stamps.
        stats = analyze_stream(imu, refs, read_truth_file(truth_path, clock='monotonic'),
                               _stamp_offset_ns(bridge_diagnostics, bridge))
        return SessionResult(
            stats=stats, rate_hz=rate_hz, seconds=measured_s,
            bridge_cpu_s_per_1000=cpu_used / (stats.received / 1000) if stats.received else None,
            pump_round_trips_ms=round_trips, bridge_exit_code=bridge_code,
            bridge_diagnostics=bridge_diagnostics,
            bridge_log_tail=bridge.output()[-1500:])
    finally:
        for proc in reversed(procs):
            proc.stop()
        executor.shutdown(timeout_sec=2.0)
        node.destroy_node()
        context.try_shutdown()
        if spin.is_alive():
            # A spin thread still inside rclpy at interpreter exit aborts the process.
            spin.join(timeout=5.0)


#: The faults of :func:`run_fault_timeline`, in order: (name, emulator fault knobs). A
#: reboot is an event at the start of its phase; the other knobs hold for the phase, or for
#: ``seconds`` of it (the outage: its backlog must fit the ring, 4 s at 500 Hz).
FAULT_TIMELINE: tuple[tuple[str, dict], ...] = (
    ('reboot with t_us wrap', {}),
    ('slow replies', {'latency_ms': 150.0, 'jitter_ms': 100.0}),
    ('bad rows', {'rows': {'wrong_type_probability': 0.01, 'nan_probability': 0.01,
                           'out_of_range_probability': 0.01, 'duplicate_probability': 0.01,
                           'out_of_order_probability': 0.01}}),
    ('5xx', {'error_probability': 0.3}),
    ('outage', {'drop_probability': 1.0, 'seconds': 2.0}),
    ('oversized body', {'oversized_body_probability': 0.2}),
)


@dataclass
class PhaseFigures:
    """One phase of the fault timeline: samples the board took in it (valid: the ring is
    never damaged), how many of them were published, stamp error of those (ms)."""

    name: str
    healthy: bool
    valid: int
    published: int
    stamp_error_ms: tuple[float, float, float]  # p50, p99, max

    @property
    def published_fraction(self) -> float:
        return self.published / self.valid if self.valid else float('nan')


@dataclass
class TimelineResult:
    phases: list[PhaseFigures]
    healthy: PhaseFigures
    duplicates: int
    stamps_not_increasing: int
    #: Samples the board took after the bridge's last fetch before its reboot (not valid:
    #: no client could have had them).
    lost_in_reboot: int
    bridge_diagnostics: dict[str, str] = field(default_factory=dict)
    bridge_exit_code: int | None = None


def run_fault_timeline(rate_hz: int = 500, phase_s: float = 3.0, seed: int = 1,
                       workdir: Path | None = None, log=print) -> TimelineResult:
    """A jittered board (contract 1.1 timing, 50 ppm drift, 2 ms reply jitter) in this
    process, ``bridge_node`` as a process, a subscriber here; healthy for ``phase_s``,
    then each fault of :data:`FAULT_TIMELINE` for ``phase_s`` followed by ``phase_s``
    healthy. Every sample the board took is classified by its true time into the phase it
    fell in; healthy phases pooled give the figures the benchmark reports (published
    fraction, stamp error p50/p99).
    """
    ensure_local_dds()
    import numpy as np
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    from sgi_bridge.emulator import IntruderEmulator, IntruderEmulatorConfig
    from sgi_bridge.emulator.faults import TransportFaults
    from sgi_bridge.ros_conv import ImuStreamRecorder

    base = {'jitter_ms': 2.0}
    # t_us wraps 2 s into the first boot; the reboot restarts it 1 s before the wrap.
    emulator = IntruderEmulator(IntruderEmulatorConfig(
        rate_hz=rate_hz, drift_ppm=50.0, seed=seed, loop_jitter=True,
        t_us_start=2**32 - 2_000_000, transport=TransportFaults(**base)))
    tmp = Path(workdir) if workdir else Path(tempfile.mkdtemp(prefix='sgi_bridge_timeline_'))
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('bridge_timeline_observer', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    recorder = ImuStreamRecorder(node)
    diagnostics = _watch_link_diagnostics(node)

    def spin() -> None:
        try:
            executor.spin()
        except ExternalShutdownException:
            pass

    spin_thread = threading.Thread(target=spin, daemon=True)
    bridge: ChildProcess | None = None
    pause = threading.Event()
    windows: list[tuple[str, bool, int, int]] = []  # name, healthy, start_ns, end_ns
    boots: list[tuple[str, int]] = []  # boot_id, newest seq
    try:
        emulator.start()
        spin_thread.start()
        bridge = ChildProcess([installed_executable('bridge_node'), '--ros-args', '-p',
                               f'device_url:={emulator.url}'], tmp / 'bridge_node.log')
        deadline = time.monotonic() + 60
        while len(recorder.imu) < rate_hz and time.monotonic() < deadline:
            if bridge.popen.poll() is not None:
                raise RuntimeError(f'bridge_node exited:\n{bridge.output()[-2000:]}')
            pause.wait(0.05)
        if not recorder.imu:
            raise RuntimeError(f'no samples from the bridge:\n{bridge.output()[-2000:]}')

        # Phases, truth and stamps on the monotonic clock (see run_session).
        def phase(name: str, healthy: bool, fault_s: float | None = None) -> None:
            start = time.monotonic_ns()
            # The phase being measured, not a wait for a condition.
            if fault_s is not None and fault_s < phase_s:
                pause.wait(fault_s)
                emulator.faults.clear()
                emulator.faults.update(**base)
                pause.wait(phase_s - fault_s)
            else:
                pause.wait(phase_s)
            windows.append((name, healthy, start, time.monotonic_ns()))

        phase('healthy', True)
        for name, knobs in FAULT_TIMELINE:
            log(f'fault: {name}')
            if name.startswith('reboot'):
                boots.append((emulator.boot_id, emulator.newest_seq))
                emulator.reboot(t_us_start=2**32 - 1_000_000)
            rows = knobs.get('rows')
            if rows:
                emulator.row_faults.update(**rows)
            transport = {k: v for k, v in knobs.items() if k not in ('rows', 'seconds')}
            if transport:
                emulator.faults.update(**transport)
            phase(name, False, knobs.get('seconds'))
            emulator.faults.clear()
            emulator.faults.update(**base)
            emulator.row_faults.clear()
            phase('healthy', True)
        boots.append((emulator.boot_id, emulator.newest_seq))
        # The bridge may still be catching up after the last fault.
        target = boots[-1]
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            imu = recorder.imu
            key = recorder.refs.get(imu[-1][1]) if imu else None
            if key is not None and key[0] == target[0] and key[1] >= target[1]:
                break
            pause.wait(0.05)
        pause.wait(0.5)  # the last time references still in flight
        diagnostics = dict(diagnostics)
        stamp_offset_ns = _stamp_offset_ns(diagnostics, bridge)
        bridge_code = bridge.stop()
    finally:
        if bridge is not None:
            bridge.stop()
        executor.shutdown(timeout_sec=2.0)
        node.destroy_node()
        context.try_shutdown()
        if spin_thread.is_alive():
            spin_thread.join(timeout=5.0)
        emulator.stop()
    # Ground truth of every sample of the run, by the phase its true time fell in.
    stamp_of: dict[tuple[str, int], int] = {}
    duplicates = 0
    previous = None
    not_increasing = 0
    for _, stamp in recorder.imu:
        if previous is not None and stamp <= previous:
            not_increasing += 1
        previous = stamp
        key = recorder.refs.get(stamp)
        if key is None:
            continue
        if key in stamp_of:
            duplicates += 1
        stamp_of[key] = stamp
    t0, t_end = windows[0][2], windows[-1][3]
    per_phase: dict[int, list] = {i: [0, 0, []] for i in range(len(windows))}
    starts = np.array([w[2] for w in windows])
    lost_in_reboot = 0
    for k, (boot_id, newest) in enumerate(boots):
        fetched = max((seq for b, seq in stamp_of if b == boot_id), default=-1)
        for seq in range(newest + 1):
            true_ns = emulator.true_sample_monotonic_ns(seq, boot_id)
            if not (t0 <= true_ns < t_end):
                continue
            if k < len(boots) - 1 and seq > fetched:
                # Taken in the last poll period before the reboot: gone with the board's
                # ring before anyone could fetch them (a real reboot loses them too).
                lost_in_reboot += 1
                continue
            i = int(np.searchsorted(starts, true_ns, side='right')) - 1
            figures = per_phase[i]
            figures[0] += 1
            stamp = stamp_of.get((boot_id, seq))
            if stamp is not None:
                figures[1] += 1
                figures[2].append(abs(stamp - stamp_offset_ns - true_ns) * 1e-6)

    def pct(values: list[float]) -> tuple[float, float, float]:
        if not values:
            return (float('nan'),) * 3
        return (float(np.percentile(values, 50)), float(np.percentile(values, 99)),
                float(max(values)))

    phases = [PhaseFigures(w[0], w[1], per_phase[i][0], per_phase[i][1], pct(per_phase[i][2]))
              for i, w in enumerate(windows)]
    healthy_errors = [e for i, w in enumerate(windows) if w[1] for e in per_phase[i][2]]
    healthy = PhaseFigures('healthy stretches', True,
                           sum(p.valid for p in phases if p.healthy),
                           sum(p.published for p in phases if p.healthy), pct(healthy_errors))
    return TimelineResult(phases, healthy, duplicates, not_increasing, lost_in_reboot,
                          diagnostics, bridge_code)


def _pump_round_trips(node, float32, client, count: int, seconds: float) -> list[float]:
    """Publish pump/command duties and time until GET /info shows each (ms).

    The demo's node claims the pump first and sends the claim's heartbeat, as the controller
    does (decision 008): the bridge switches the pump on only for the claimant.
    """
    from sgi_common.control.pump_claim import (
        CLAIM_SERVICE,
        HEARTBEAT_PERIOD_S,
        PumpHeartbeat,
        session_from_answer,
    )
    from std_msgs.msg import String
    from std_srvs.srv import SetBool

    pub = node.create_publisher(float32, 'pump/command', 10)
    pause = threading.Event()
    deadline = time.monotonic() + 20
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        pause.wait(0.02)
    claim = node.create_client(SetBool, CLAIM_SERVICE)
    if not claim.wait_for_service(timeout_sec=10.0):
        raise RuntimeError(f'no {CLAIM_SERVICE} service from the bridge')
    answer = claim.call_async(SetBool.Request(data=True))
    while not answer.done() and time.monotonic() < deadline:
        pause.wait(0.02)
    session = session_from_answer(answer.result().message) if answer.done() else None
    if session is None:
        raise RuntimeError(f'{CLAIM_SERVICE} refused: '
                           f'{answer.result().message if answer.done() else "no answer"}')
    beat_pub = node.create_publisher(String, 'controller/heartbeat', 10)
    beat = String(data=PumpHeartbeat(session, node.get_fully_qualified_name()).to_json())
    beat_pub.publish(beat)
    heartbeat = node.create_timer(HEARTBEAT_PERIOD_S, lambda: beat_pub.publish(beat))
    trips: list[float] = []
    spacing = max(seconds / max(count, 1) - 0.05, 0.02) * 0.8
    for k in range(count):
        duty = 0.25 + 0.5 * (k % 2)  # alternate, so every command is a change
        t0 = time.monotonic()
        pub.publish(float32(data=duty))
        limit = t0 + 2.0
        while time.monotonic() < limit:
            try:
                seen = client.info().pump_duty
            except DeviceError:
                continue  # a slow /info on a loaded host: ask again until the limit
            if abs(seen - duty) < 1e-6:
                trips.append((time.monotonic() - t0) * 1e3)
                break
        pause.wait(spacing)
    pub.publish(float32(data=0.0))
    node.destroy_timer(heartbeat)
    claim.call_async(SetBool.Request(data=False))
    return trips


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog='bridge_demo',
        description='Intruder emulator (scripted rotation) + bridge_node as processes; prints '
                    'the published stream against the emulator ground truth.')
    parser.add_argument('--seconds', type=float, default=5.0, help='measured time, s')
    parser.add_argument('--rate-hz', type=int, default=1000, choices=(100, 200, 250, 500, 1000))
    parser.add_argument('--drift-ppm', type=float, default=50.0)
    parser.add_argument('--jitter-ms', type=float, default=2.0,
                        help='delay jitter added to each HTTP reply, ms')
    parser.add_argument('--loop-jitter', action=argparse.BooleanOptionalAction, default=True,
                        help="samples read on a jittered loop (contract 1.1's timing)")
    ns = parser.parse_args(argv)
    if not (ns.seconds > 0):
        parser.error(f'--seconds must be > 0, got {ns.seconds}')
    result = run_session(ns.rate_hz, ns.seconds, ns.drift_ppm, ns.jitter_ms,
                         loop_jitter=ns.loop_jitter)
    s = result.stats
    e = s.stamp_error_ms
    print(f'sample rate      {s.rate_hz:.1f} Hz (device {result.rate_hz} Hz)')
    print(f'published        {s.unique_seqs} / {s.expected} expected '
          f'({100 * s.published_fraction:.3f} %)')
    print(f'dropped/missing  {s.missing}')
    print(f'duplicates       {s.duplicates}')
    print(f'stamps backwards {s.stamps_not_increasing}')
    print(f'stamp error      p50 {e[0]:.3f} ms, p99 {e[1]:.3f} ms, max {e[2]:.3f} ms')
    ok = (s.duplicates == 0 and s.stamps_not_increasing == 0 and s.expected > 0
          and result.bridge_exit_code == 0)
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
