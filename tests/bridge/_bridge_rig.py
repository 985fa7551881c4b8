"""Helpers of the bridge node tests: the rig (bridge process + emulator + observer node).

``bridge_rig`` (tests/bridge/conftest.py) is module-scoped: one bridge process for a file
of fault cases (starting rclpy processes is what costs time on 2 cores); every case
switches its fault on, waits for the bridge to see it, switches it off, checks recovery.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
import re
import threading

from fixtures.processes import ManagedProcess, ProcessLauncher, wait_until
from fixtures.ros import SpinningNode

TOKEN = 'tok-9f2c-DO-NOT-LEAK-71b3'


@dataclass
class BridgeRig:
    emulator: object
    bridge: ManagedProcess
    spinning: SpinningNode
    recorder: object
    launcher: ProcessLauncher
    diagnostics: list = field(default_factory=list)
    strings: dict = field(default_factory=dict)
    pump_duty: list = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    # -- what the bridge said --------------------------------------------------------------
    def diag(self) -> dict[str, str]:
        """Key/values of the newest /diagnostics status (empty before the first)."""
        with self.lock:
            return dict(self.diagnostics[-1][2]) if self.diagnostics else {}

    def diag_level(self) -> int | None:
        with self.lock:
            return self.diagnostics[-1][0] if self.diagnostics else None

    def diag_clear(self) -> bool:
        """True when the newest status is OK, or a WARN for nothing but a step of the host's
        wall clock: a machine's time service may step it at any moment, and the bridge then
        says so for the rest of its run (which tells nothing of what a test looks at)."""
        from sgi_bridge.bridge_worker import WALL_STEP_PROBLEM

        with self.lock:
            if not self.diagnostics:
                return False
            level, message, _ = self.diagnostics[-1]
        return level == 0 or (level == 1 and all(
            problem.startswith(WALL_STEP_PROBLEM) for problem in message.split('; ')))

    def stamp_offset_ns(self) -> int:
        """The bridge's stamps minus the monotonic clock, ns (its diagnostics)."""
        from sgi_bridge.stream_check import STAMP_OFFSET_KEY

        return int(self.diag()[STAMP_OFFSET_KEY])

    def diag_int(self, key: str) -> int:
        value = self.diag().get(key, '0')
        return int(value) if value.isdigit() else 0

    def log_lines(self, pattern: str) -> list[str]:
        regex = re.compile(pattern)
        return [line for line in self.bridge.output().splitlines() if regex.search(line)]

    def wait_new_samples(self, count: int, timeout: float = 10.0) -> bool:
        start = len(self.recorder.imu)
        return wait_until(lambda: len(self.recorder.imu) >= start + count, timeout)

    def wait_caught_up(self, timeout: float = 20.0) -> bool:
        """Wait until the observer received the sample the board has now (the bridge and
        this process' subscription may run seconds behind after an outage)."""
        boot_id, target = self.emulator.boot_id, self.emulator.newest_seq

        def done() -> bool:
            imu = self.recorder.imu
            key = self.recorder.refs.get(imu[-1][1]) if imu else None
            return key is not None and key[0] == boot_id and key[1] >= target

        return wait_until(done, timeout)

    def seqs(self, start: int = 0) -> list[tuple[str, int]]:
        """(boot_id, seq) of every Imu received from index ``start`` (None: unmatched)."""
        refs = self.recorder.refs
        return [refs.get(stamp) for _, stamp in self.recorder.imu[start:]]


def check_stream(rig: BridgeRig, start: int = 0) -> dict[str, int]:
    """Properties every stretch of the stream must have; returns the counts it saw."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import Imu

    # Messages still in flight: wait until every received Imu has its TimeReference.
    imu = list(rig.recorder.imu)
    wait_until(lambda: all(s in rig.recorder.refs for _, s in imu[max(start - 1, 0):]), 5.0)
    stamps = [s for _, s in imu]
    back = [i for i in range(max(start, 1), len(stamps)) if stamps[i] <= stamps[i - 1]]
    assert not back, f'stamps not strictly increasing at {back[:5]}'
    keys = [rig.recorder.refs.get(s) for s in stamps]
    lost_refs = sum(1 for k in keys[start:] if k is None)
    assert not lost_refs, (f'{lost_refs} Imu without their imu/time_reference; '
                           f'{len(rig.recorder.refs)} refs, {len(imu)} Imu')
    seen: dict = {}
    for key in keys:
        if key is not None:  # before the time_reference subscription matched
            seen[key] = seen.get(key, 0) + 1
    twice = [k for k, n in seen.items() if n > 1]
    assert not twice, f'published twice: {twice[:5]}'
    # Nothing invalid: every value finite and within the IMU's full scale.
    for data in rig.recorder.raw[start:len(imu)]:
        msg = deserialize_message(data, Imu)
        av, la = msg.angular_velocity, msg.linear_acceleration
        for v in (av.x, av.y, av.z):
            assert math.isfinite(v) and abs(v) <= math.radians(32768 / 65.5) + 1e-9, msg
        for v in (la.x, la.y, la.z):
            assert math.isfinite(v) and abs(v) <= 32768 / 8192 * 9.80665 + 1e-9, msg
        assert msg.header.frame_id == 'sgi_imu'
    # Missing seqs inside each boot's received range, from the last sample before the
    # stretch on (a gap can sit right at its start).
    by_boot: dict[str, list[int]] = {}
    for key in keys[max(start - 1, 0):]:
        if key is not None:
            by_boot.setdefault(key[0], []).append(key[1])
    missing = sum(max(s) - min(s) + 1 - len(s) for s in by_boot.values())
    return {'received': len(keys) - start, 'missing': missing, 'boots': len(by_boot)}
