"""Sim time, the lockstep handshake and the modelled actuation delay (no rclpy).

Sim time is integer nanoseconds: sample k is taken at ``start_ns + k * period_ns`` (all the
MPU-6050 rates divide 1e9 exactly, so there is no drift). Between two samples the plant is
advanced by one period, split at the instants where a delayed command takes effect.

Lockstep handshake (the one a simulated trial relies on for determinism; decision 010):
after publishing the sample stamped ``t_k`` the sim waits until it holds the controller's ACK
of that sample (stamp >= t_k) AND every ``pump/command`` the ack says the controller had sent
by then (the ack carries that count). The two topics are separate DDS streams whose relative
delivery order is not guaranteed; counting makes the order irrelevant: whatever the
controller decided for sample k is in the sim before it computes sample k + 1. A command
received while waiting for the ack of sample k is stamped t_k and takes effect at
``t_k + actuation_delay``: independent of host timing, so two runs with the same seed publish
identical data. Escape hatches, both counted: no ack publisher matched -> free-run (paced by
``real_time_factor``); the ack or its commands not complete within ``lockstep_timeout_s`` of
wall time -> advance anyway (``acks_missed``).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import threading

from sgi_sim.imu_model import RigidBodySample
from sgi_sim.plant import Plant, PlantState
from sgi_sim.sim_errors import SimConfigError

NS_PER_S = 1_000_000_000


class SampleClock:
    """Stamps of the IMU samples in sim time (ns)."""

    def __init__(self, rate_hz: int, start_ns: int) -> None:
        if rate_hz <= 0 or NS_PER_S % rate_hz:
            raise SimConfigError('rate_hz', rate_hz, 'must divide 1e9 ns exactly')
        if start_ns < 0:
            raise SimConfigError('sim_start_time_s', start_ns / NS_PER_S, 'must be >= 0')
        self.period_ns = NS_PER_S // rate_hz
        self.start_ns = start_ns
        self.index = 0

    @property
    def now_ns(self) -> int:
        """Stamp of the last sample taken (the sim's current time)."""
        return self.start_ns + self.index * self.period_ns

    @property
    def next_ns(self) -> int:
        return self.now_ns + self.period_ns

    def tick(self) -> int:
        self.index += 1
        return self.now_ns


@dataclass(frozen=True, slots=True)
class PendingCommand:
    effective_ns: int
    kind: str  # 'pump' or 'release'
    value: float


class ActuationQueue:
    """Commands waiting for their effective time (received stamp + actuation delay)."""

    def __init__(self, delay_s: float) -> None:
        if not math.isfinite(delay_s) or not 0.0 <= delay_s <= 1.0:
            raise SimConfigError('actuation_delay_s', delay_s, 'must be in [0, 1] s')
        self.delay_ns = round(delay_s * NS_PER_S)
        self._pending: list[PendingCommand] = []
        self._lock = threading.Lock()  # http mode: the emulator thread pushes, the worker pops

    def push(self, kind: str, value: float, received_ns: int) -> PendingCommand:
        """Queue a command received at sim time ``received_ns``; FIFO for equal times."""
        return self.push_at(kind, value, received_ns + self.delay_ns)

    def push_at(self, kind: str, value: float, effective_ns: int) -> PendingCommand:
        """Queue a command for an explicit effective time (the delay already included)."""
        command = PendingCommand(int(effective_ns), kind, value)
        with self._lock:
            self._pending.append(command)
            self._pending.sort(key=lambda c: c.effective_ns)  # stable: FIFO among equals
        return command

    def pop_until(self, t_ns: int) -> list[PendingCommand]:
        """Commands with effective time <= ``t_ns``, oldest first."""
        with self._lock:
            due = [c for c in self._pending if c.effective_ns <= t_ns]
            self._pending = [c for c in self._pending if c.effective_ns > t_ns]
        return due

    def __len__(self) -> int:
        return len(self._pending)


class LockstepGate:
    """Decides, per sample, whether the sim may take the next one (see the module doc).

    The pump commands are counted over every publisher of ``pump/command``: a second
    publisher can only make the sim wait less (a simulated trial has one controller).
    """

    def __init__(self, enabled: bool, timeout_s: float) -> None:
        if not math.isfinite(timeout_s) or timeout_s <= 0.0:
            raise SimConfigError('lockstep_timeout_s', timeout_s, 'must be > 0 s')
        self.enabled = enabled
        self.timeout_s = timeout_s
        self._waiting_for_ns: int | None = None
        self._waiting_since_s = 0.0
        self._acked_ns = -1
        self._commands_needed = 0
        self.acks_received = 0
        self.acks_missed = 0
        self.free_run_samples = 0
        self.pump_commands_received = 0
        #: Advances after an ack whose pump commands had not all arrived by the timeout.
        self.commands_missing = 0

    def published(self, stamp_ns: int, wall_s: float) -> None:
        """Sample ``stamp_ns`` is out; from now on wait for its ack."""
        self._waiting_for_ns = stamp_ns
        self._waiting_since_s = wall_s

    def ack(self, stamp_ns: int, pump_commands: int = 0) -> None:
        """The controller's ack of ``stamp_ns``, sent after ``pump_commands`` commands."""
        self.acks_received += 1
        self._acked_ns = max(self._acked_ns, stamp_ns)
        self._commands_needed = max(self._commands_needed, pump_commands)

    def pump_command(self) -> None:
        """One ``pump/command`` arrived."""
        self.pump_commands_received += 1

    @property
    def complete(self) -> bool:
        """The last published sample's ack and all the commands it counts are here."""
        return (self._waiting_for_ns is not None and self._acked_ns >= self._waiting_for_ns
                and self.pump_commands_received >= self._commands_needed)

    def may_advance(self, wall_s: float, ack_publishers: int) -> bool:
        """True when the next sample may be taken now (counts which rule allowed it)."""
        if not self.enabled or self._waiting_for_ns is None:
            return True
        if self.complete:
            return True
        if ack_publishers == 0:
            self.free_run_samples += 1
            return True
        if wall_s - self._waiting_since_s >= self.timeout_s:
            self.acks_missed += 1
            if self._acked_ns >= self._waiting_for_ns:
                self.commands_missing += 1
            return True
        return False


@dataclass(frozen=True, slots=True)
class StepResult:
    """One sample: its stamp and the plant's state and kinematics at that instant."""

    index: int
    stamp_ns: int
    state: PlantState
    kinematics: RigidBodySample
    applied: tuple[PendingCommand, ...]


class PlantStepper:
    """Advances a plant sample by sample, applying delayed commands at their instants."""

    def __init__(self, plant: Plant, clock: SampleClock, actuation: ActuationQueue) -> None:
        self.plant = plant
        self.clock = clock
        self.actuation = actuation
        self._last = plant.state()

    @property
    def last_state(self) -> PlantState:
        return self._last

    def command(self, kind: str, value: float = 0.0) -> PendingCommand:
        """A pump duty or the release, received now (at the last sample's stamp)."""
        if kind not in ('pump', 'release'):
            raise SimConfigError('command kind', kind, "must be 'pump' or 'release'")
        return self.actuation.push(kind, value, self.clock.now_ns)

    def command_at(self, kind: str, value: float, effective_ns: int) -> PendingCommand:
        """A command for an explicit plant instant (one already past applies at once)."""
        if kind not in ('pump', 'release'):
            raise SimConfigError('command kind', kind, "must be 'pump' or 'release'")
        return self.actuation.push_at(kind, value, effective_ns)

    def step(self) -> StepResult:
        """Take the next sample: advance the plant one period (split at command instants)."""
        t0 = self.clock.now_ns
        t1 = self.clock.next_ns
        applied: list[PendingCommand] = []
        t = t0
        for command in self.actuation.pop_until(t1):
            at = max(command.effective_ns, t0)
            if at > t:
                self.plant.advance((at - t) / NS_PER_S)
                t = at
            self._apply(command)
            applied.append(command)
        state = self.plant.advance((t1 - t) / NS_PER_S) if t1 > t else self.plant.state()
        self.clock.tick()
        period_s = self.clock.period_ns / NS_PER_S
        prev = self._last
        kinematics = RigidBodySample(
            theta_rad=state.theta_rad, omega_rad_s=state.omega_rad_s,
            alpha_rad_s2=(state.omega_rad_s - prev.omega_rad_s) / period_s,
            ax_m_s2=(state.vx_m_s - prev.vx_m_s) / period_s,
            ay_m_s2=(state.vy_m_s - prev.vy_m_s) / period_s)
        self._last = state
        return StepResult(self.clock.index, t1, state, kinematics, tuple(applied))

    def _apply(self, command: PendingCommand) -> None:
        if command.kind == 'pump':
            self.plant.set_pump(command.value)
        else:
            self.plant.release()
