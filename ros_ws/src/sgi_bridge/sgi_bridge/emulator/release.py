"""Emulator of the release board (``"device": "sgi-release"``), firmware contract 1.1.

The board's rules are those of the pure model
:class:`sgi_common.firmware.release.ReleaseFirmware`; this module gives it a clock and HTTP.
The magnet is on at boot. ``POST /magnet {"on": false}`` releases the intruder; listeners
(e.g. an in-process :class:`~sgi_bridge.emulator.intruder.IntruderEmulator`) hear every
change with its host time, and :attr:`ReleaseEmulator.release_times_ns` keeps the releases
(ground truth for the trial runner's tests).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
import math
import threading

import numpy as np
from sgi_common.firmware.release import ReleaseFirmware
from sgi_common.firmware.wire import API_PREFIX, FW_RELEASE, U32_MODULUS

from sgi_bridge.clock_sync import steady_wall_ns
from sgi_bridge.emulator.faults import TransportFaults
from sgi_bridge.emulator.http_server import (
    JsonHttpServer,
    Reply,
    Request,
    parse_json_object,
)
from sgi_bridge.errors import ConfigValueError

MagnetListener = Callable[[bool, int], None]


@dataclass
class ReleaseEmulatorConfig:
    """Everything the release emulator can be told; CLI flags mirror these fields."""

    host: str = '127.0.0.1'
    port: int = 0
    token: str | None = None
    fw: str = FW_RELEASE
    drift_ppm: float = 0.0
    t_us_start: int = 0
    seed: int | None = None
    max_connections: int = 4
    idle_timeout_s: float = 2.0
    transport: TransportFaults = field(default_factory=TransportFaults)

    def validate(self) -> None:
        if not (math.isfinite(self.drift_ppm) and abs(self.drift_ppm) <= 10_000):
            raise ConfigValueError('drift_ppm', self.drift_ppm, 'must be within +-10000')
        if not (0 <= self.t_us_start < U32_MODULUS):
            raise ConfigValueError('t_us_start', self.t_us_start, 'must be in 0..2**32-1')
        if self.token is not None and not self.token:
            raise ConfigValueError('token', '<empty>', 'use None for no token')
        self.transport.validate()


class ReleaseEmulator:
    """The release board over HTTP on 127.0.0.1 (``start``/``stop`` or a ``with`` block)."""

    def __init__(self, config: ReleaseEmulatorConfig | None = None,
                 clock_ns: Callable[[], int] = steady_wall_ns) -> None:
        self.config = config = config if config is not None else ReleaseEmulatorConfig()
        config.validate()
        self._clock_ns = clock_ns
        boot_seed, fault_seed = np.random.SeedSequence(config.seed).spawn(2)
        self._boot_rng = np.random.default_rng(boot_seed)
        self._scale = 1.0 + config.drift_ppm * 1e-6
        self._lock = threading.Lock()
        self._listeners: list[MagnetListener] = []
        self.release_times_ns: list[int] = []
        self._boot_host_ns = clock_ns()
        self.firmware = ReleaseFirmware(self._new_boot_id(), fw=config.fw,
                                        t_us_start=config.t_us_start)
        p = API_PREFIX
        self.server = JsonHttpServer(
            {f'{p}/info': {'GET': self._route_info},
             f'{p}/magnet': {'POST': self._route_magnet}},
            host=config.host, port=config.port, token=config.token, faults=config.transport,
            rng=np.random.default_rng(fault_seed), max_connections=config.max_connections,
            idle_timeout_s=config.idle_timeout_s, name='release-emulator')

    def start(self) -> ReleaseEmulator:
        self.server.start()
        return self

    def stop(self) -> None:
        self.server.stop()

    def __enter__(self) -> ReleaseEmulator:
        return self.start()

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    @property
    def faults(self) -> TransportFaults:
        """Transport fault knobs, live: change attributes, ``update(...)`` or ``clear()``."""
        return self.server.faults

    @faults.setter
    def faults(self, faults: TransportFaults) -> None:
        faults.validate()
        self.server.faults = faults

    @property
    def port(self) -> int:
        return self.server.port

    @property
    def url(self) -> str:
        return self.server.url

    @property
    def boot_id(self) -> str:
        return self.firmware.boot_id

    @property
    def magnet_on(self) -> bool:
        return self.firmware.magnet_on

    def add_listener(self, listener: MagnetListener) -> None:
        """Call ``listener(magnet_on, host_time_ns)`` on every change of the magnet."""
        with self._lock:
            self._listeners.append(listener)

    def device_t_us(self, host_ns: int | None = None) -> int:
        """The board's ``micros()`` at host time ``host_ns`` (default now), mod 2**32."""
        host_ns = self._clock_ns() if host_ns is None else host_ns
        return self.firmware.t_us(self._device_us(host_ns))

    def _device_us(self, host_ns: int) -> int:
        """Device microseconds since boot at host time ``host_ns``."""
        return math.floor((host_ns - self._boot_host_ns) * self._scale / 1000.0)

    def set_magnet(self, on: bool) -> int:
        """Switch the magnet as ``POST /magnet`` would; returns the host time of the change."""
        return self._post_magnet({'on': bool(on)})[0]

    def _post_magnet(self, body: object) -> tuple[int, Reply]:
        """``POST /magnet`` through the firmware; listeners hear a change (outside the lock)."""
        with self._lock:
            now = self._clock_ns()
            was_on = self.firmware.magnet_on
            reply = Reply(*self.firmware.magnet(self._device_us(now), body))
            on = self.firmware.magnet_on
            changed = on != was_on
            if changed and not on:
                self.release_times_ns.append(now)
            listeners = list(self._listeners)
        if changed:
            for listener in listeners:
                listener(on, now)
        return now, reply

    def release_now(self) -> int:
        """Open the magnet now (release the intruder); returns the host time, ns."""
        return self.set_magnet(False)

    def hold(self) -> int:
        """Energize the magnet (hold the next intruder)."""
        return self.set_magnet(True)

    def reboot(self) -> str:
        """New boot_id, t_us from 0, magnet on (as at power-up)."""
        with self._lock:
            self._boot_host_ns = self._clock_ns()
            was_on = self.firmware.magnet_on
            self.firmware.reboot(self._new_boot_id())
            listeners = [] if was_on else list(self._listeners)
            now = self._clock_ns()
        for listener in listeners:  # the magnet came back on: the next intruder hangs
            listener(True, now)
        return self.firmware.boot_id

    def _new_boot_id(self) -> str:
        return f'{int(self._boot_rng.integers(0, 2 ** 32)):08x}'

    def _route_info(self, request: Request) -> Reply:
        with self._lock:
            return Reply(*self.firmware.info(self._device_us(self._clock_ns())))

    def _route_magnet(self, request: Request) -> Reply:
        body = parse_json_object(request)
        if isinstance(body, Reply):
            return body
        return self._post_magnet(body)[1]
