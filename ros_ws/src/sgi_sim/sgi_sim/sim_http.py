"""The simulation behind the firmware HTTP contract (the node's ``interface:=http``; no rclpy).

The device emulators :class:`~sgi_bridge.emulator.IntruderEmulator` and ``ReleaseEmulator`` run
in this process and ARE the boards: they serve the one firmware model of
:mod:`sgi_common.firmware` (contract, errors, ring, calibration, pump lease, autonomous mode,
battery), the same rules the `topics` mode's virtual boards run; the simulation is their
motion source. The emulator samples at host time (the boards' steady clock,
:func:`sgi_bridge.clock_sync.steady_wall_ns`) while the plant runs in the node's worker
thread, so the two are joined by a buffer:

- Plant time is tied to host time at the release: the plant is released at the sample
  boundary P_r when the magnet opens at host time H_r; emulator time t_s after the release
  is plant time P_r + t_s.
- The worker keeps the plant at most ``actuation_delay_s`` ahead of host time. A pump change
  the emulator reports at t_s takes effect at t_s + delay in plant time, which the plant has
  not reached yet, so running ahead never computes a future the command would change.
- ``sample(t_s)`` interpolates the buffered trajectory linearly; when the plant is behind
  (slower than real time) it WAITS for the worker, up to ``wait_s``: the emulator's samples
  then come late but carry their true device times (the bridge stamps them correctly), and
  the controller's latency grows (after ``wait_s`` it holds the last state and counts
  ``gave_up``). Real-time operation therefore needs a plant at least as
  fast as real time (the scripted plant; a small DEM bed); the late count says how often
  the plant lagged.
"""

from __future__ import annotations

from bisect import bisect_left
from collections.abc import Callable
import threading

from sgi_bridge.clock_sync import steady_wall_ns

from sgi_sim.imu_model import ImuModel, RigidBodySample
from sgi_sim.sim_clock import NS_PER_S, PlantStepper, StepResult

AT_REST = RigidBodySample(0.0, 0.0, 0.0, 0.0, 0.0)


class BufferedSimMotion:
    """A :class:`sgi_bridge.motion.MotionSource` fed by the plant one step ahead of host time.

    Emulator side (any thread): ``sample``, ``on_release``, ``on_pump``. Worker side:
    ``work(stop)`` advances the plant when it is due and returns the step (or None).
    """

    def __init__(self, stepper: PlantStepper, imu: ImuModel, delay_s: float,
                 wait_s: float = 5.0, clock_ns: Callable[[], int] = steady_wall_ns) -> None:
        self._stepper = stepper
        self._imu = imu
        self._delay_ns = round(delay_s * NS_PER_S)
        self._wait_s = wait_s
        self._clock_ns = clock_ns
        self._cv = threading.Condition()
        self._release_host_ns: int | None = None
        self._release_plant_ns: int | None = None
        self._times: list[int] = []  # plant ns since the release, one per buffered step
        self._values: list[tuple[tuple[float, ...], tuple[float, ...]]] = []
        self._rest = tuple(tuple(v) for v in imu.true_si(AT_REST))
        self.late_samples = 0
        self.late_commands = 0
        self.gave_up = 0
        self._closed = False

    @property
    def release_host_ns(self) -> int | None:
        return self._release_host_ns

    # --- the emulator's side -------------------------------------------------------------
    def sample(self, t_s: float | None):
        with self._cv:
            if t_s is None or t_s < 0.0 or self._release_plant_ns is None:
                return self._rest
            want_ns = round(t_s * NS_PER_S)
            if not self._times or self._times[-1] < want_ns:
                self.late_samples += 1
                self._cv.notify_all()
                if not self._cv.wait_for(
                        lambda: self._closed or (self._times and self._times[-1] >= want_ns),
                        timeout=self._wait_s) or self._times[-1] < want_ns:
                    # Never raise into the emulator's threads: hold the last state, count it.
                    self.gave_up += 1
                    return self._values[-1]
            return self._interpolate(want_ns)

    def close(self) -> None:
        """The worker has stopped: answer every later sample at once with the last state.

        Without this, each sample the emulator still generates (its threads, its final
        catch-up in ``stop``) waited ``wait_s`` for a step that never comes: SIGINT took 5 s+.
        """
        with self._cv:
            self._closed = True
            self._cv.notify_all()

    def on_release(self, t_host_s: float) -> None:
        with self._cv:
            if self._release_plant_ns is not None:
                return
            self._release_host_ns = round(t_host_s * NS_PER_S)
            command = self._stepper.command('release')
            self._release_plant_ns = command.effective_ns
            self._times, self._values = [0], [self._rest]
            self._cv.notify_all()

    def on_pump(self, duty: float, t_s: float | None) -> None:
        with self._cv:
            if t_s is None or self._release_plant_ns is None:
                self._stepper.command('pump', duty)
                return
            effective = self._release_plant_ns + round(t_s * NS_PER_S) + self._delay_ns
            if effective < self._stepper.clock.now_ns:
                self.late_commands += 1
            self._stepper.command_at('pump', duty, effective)
            self._cv.notify_all()

    # --- the worker's side ---------------------------------------------------------------
    def work(self, stop: threading.Event, idle_wait_s: float = 0.05) -> StepResult | None:
        """Advance the plant one sample if it is due; else wait a little and return None."""
        with self._cv:
            if stop.is_set():
                return None
            if self._release_host_ns is None:
                self._cv.wait(idle_wait_s)
                return None
            target = (self._release_plant_ns + self._clock_ns() - self._release_host_ns
                      + self._delay_ns)
            if self._stepper.clock.next_ns > target:
                self._cv.wait(min(idle_wait_s, (self._stepper.clock.next_ns - target) / 1e9))
                return None
        result = self._stepper.step()  # outside the lock: the emulator keeps answering
        omega, force = self._imu.true_si(result.kinematics)
        with self._cv:
            self._times.append(result.stamp_ns - self._release_plant_ns)
            self._values.append((tuple(omega), tuple(force)))
            self._cv.notify_all()
        return result

    def host_ns_of(self, plant_ns: int) -> int | None:
        """Host time of a plant instant after the release (for the ground-truth stamps)."""
        if self._release_host_ns is None:
            return None
        return self._release_host_ns + plant_ns - self._release_plant_ns

    def _interpolate(self, want_ns: int):
        i = bisect_left(self._times, want_ns)
        if self._times[i] == want_ns or i == 0:
            return self._values[i]
        t0, t1 = self._times[i - 1], self._times[i]
        w = (want_ns - t0) / (t1 - t0)
        (o0, f0), (o1, f1) = self._values[i - 1], self._values[i]
        return (tuple(a + w * (b - a) for a, b in zip(o0, o1, strict=True)),
                tuple(a + w * (b - a) for a, b in zip(f0, f1, strict=True)))


def start_boards(motion: BufferedSimMotion, rate_hz: int, gyro_fs_dps: int, accel_fs_g: int,
                 gyro_bias_dps, accel_bias_g, noise: bool, seed: int, token: str | None,
                 battery_start_v: float):
    """Start the two device emulators on 127.0.0.1 (ports chosen by the OS), linked in-process."""
    from sgi_bridge.emulator import (
        IntruderEmulator,
        IntruderEmulatorConfig,
        ReleaseEmulator,
        ReleaseEmulatorConfig,
    )

    release = ReleaseEmulator(ReleaseEmulatorConfig(token=token or None, seed=seed)).start()
    intruder = IntruderEmulator(
        IntruderEmulatorConfig(rate_hz=rate_hz, gyro_fs_dps=gyro_fs_dps, accel_fs_g=accel_fs_g,
                               gyro_bias_dps=tuple(gyro_bias_dps),
                               accel_bias_g=tuple(accel_bias_g), noise=noise, seed=seed,
                               token=token or None, battery_start_v=battery_start_v),
        motion=motion, release_signal=release).start()
    return intruder, release
