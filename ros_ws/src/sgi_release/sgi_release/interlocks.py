"""Release interlocks: when the electromagnet may let the intruder go (pure logic, no ROS).

The release node feeds this object with what it observes (IMU messages, the bridge's
``gyro_bias`` record and boot_id, the recorder's status, its own hold/release commands) and
asks :meth:`ReleaseInterlocks.check_release` before opening the magnet. Every refusal is an
:class:`~sgi_release.errors.InterlockRefused` whose reason names the interlock and the
value that failed it.

Decisions (documented in docs/interfaces.md, sgi_release section):

- **Magnet holding** means: a ``magnet/hold`` acknowledged by the release board since this
  node started, and no release since. The board energizes the magnet at boot, but only a
  hold commanded here marks "an intruder was hung for a new trial".
- **Gyro calibrated for this trial** means: a ``gyro_bias`` record stamped *after* the last
  hold (the gyro is re-zeroed with the intruder at rest in the holder, before each
  repetition, as the paper did), and, once the bridge has told the intruder's current
  boot_id, the record's boot_id equals it (a reboot clears the bias). The current boot_id
  comes from the bridge's own record, the ``source`` (``<boot_id>:<seq>``) of each
  ``imu/time_reference`` sample, never from a ``/diagnostics`` status (any node can name a
  status ``sgi_bridge...``).
- **A trial is running** from a release until ``trial/end`` or the next hold. A release can
  never happen twice: after one, the magnet is not holding and the trial is running, and
  only a new hold (which ends the trial) makes a release possible again. This rule has no
  switch.
- **Recorder recording**: the last ``recorder/status`` says ``recording: true`` and is not
  older than ``recorder_status_timeout_s`` (the recorder republishes every 1 s, so a dead
  recorder's latched "true" does not count).
- **Inputs from their owners only.** ``imu/data_raw``, ``imu/time_reference`` and
  ``gyro_bias`` count only while every publisher on them is the bridge (``bridge_node``, or
  ``sim_node`` in its place), ``recorder/status`` only while every publisher is
  ``recorder_node`` (the node names are read-only parameters). The node checks the
  publishers of each input topic (``get_publishers_info_by_topic``) at every release request
  and every diagnostics period; while a foreign publisher is on one, a release is refused
  naming it, each time counted, and what that topic told so far is forgotten (a stray's fake
  "recording" or calibration must be renewed by the owner after it is gone). Node names are
  not authenticated: this keeps a replayed bag, a ``ros2 topic pub`` or a test script off the
  interlocks, not a process that names itself ``bridge_node`` (SROS2 would be needed).
- **Read-only.** The switches and timeouts are fixed when the node starts: an interlock
  cannot be switched off under a running rig.

Times are integer nanoseconds of the node's clock.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from sgi_common.records import GyroBias, RecordError, RecorderStatus

from sgi_release.errors import InterlockRefused, TrialConfigError

MAGNET = 'magnet not holding'
TRIAL_RUNNING = 'trial already running'
IMU_SILENT = 'IMU silent'
GYRO = 'gyro not calibrated for this trial'
RECORDER = 'recorder not recording'
FOREIGN = 'foreign publisher on an input topic'


@dataclass(frozen=True, slots=True)
class InterlockConfig:
    """Switches and timeouts of the release interlocks (seconds)."""

    imu_silence_timeout_s: float = 0.5
    recorder_status_timeout_s: float = 3.0
    require_magnet_holding: bool = True
    require_imu: bool = True
    require_gyro_calibration: bool = True
    require_recording: bool = True

    def validate(self) -> InterlockConfig:
        """Return self, or raise TrialConfigError naming the bad timeout."""
        for name in ('imu_silence_timeout_s', 'recorder_status_timeout_s'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise TrialConfigError(f'{name} must be a finite number > 0 s, got {value!r}')
        return self


@dataclass(frozen=True, slots=True)
class GyroBiasRecord:
    """The bridge's last successful calibration: intruder boot_id and host stamp (ns)."""

    boot_id: str
    stamp_ns: int


def parse_gyro_bias(text: str) -> GyroBiasRecord:
    """Parse the bridge's ``gyro_bias`` JSON (``{"boot_id", "bias_counts", "stamp_ns"}``)."""
    try:
        record = GyroBias.from_json(text)
    except RecordError as exc:
        raise InterlockRefused(GYRO, f'unreadable gyro_bias record {text[:120]!r}: '
                               f'{exc}') from exc
    return GyroBiasRecord(record.boot_id, record.stamp_ns)


def boot_id_of_time_reference(source: str) -> str | None:
    """The boot_id in an ``imu/time_reference`` ``source`` (``<boot_id>:<seq>``), or None."""
    if not isinstance(source, str):
        return None
    boot_id, sep, seq = source.rpartition(':')
    if not sep or not boot_id or not seq.isdigit() or boot_id in ('unknown', 'None', 'n/a'):
        return None
    return boot_id


def foreign_publishers(publishers: list[tuple[str, str]], owners: tuple[str, ...] | list[str]
                       ) -> list[str]:
    """The ``namespace/name`` of every (namespace, node name) not named in ``owners``."""
    allowed = set(owners)
    return sorted(f'{ns.rstrip("/")}/{name}' for ns, name in publishers if name not in allowed)


def parse_recorder_status(text: str) -> bool | None:
    """``recording`` from a ``recorder/status`` JSON; None if absent or unreadable."""
    try:
        return RecorderStatus.from_json(text).recording
    except RecordError:
        return None


class ReleaseInterlocks:
    """What the release node knows, and whether a release is allowed now."""

    def __init__(self, config: InterlockConfig | None = None) -> None:
        self.config = (config or InterlockConfig()).validate()
        self.holding = False
        self.last_hold_ns: int | None = None
        self.trial_running = False
        self.releases = 0
        self._last_imu_ns: int | None = None
        self._gyro_bias: GyroBiasRecord | None = None
        self._imu_boot_id: str | None = None
        self._recording: bool | None = None
        self._recorder_status_ns: int | None = None
        self._foreign: dict[str, tuple[str, ...]] = {}  # input topic -> foreign publishers
        self.foreign_seen = 0  # checks that found a foreign publisher

    # Origins ------------------------------------------------------------------------------
    def on_publishers(self, topic: str, foreign: list[str] | tuple[str, ...]) -> None:
        """The publishers of input ``topic`` that are not its owner (empty: all are).

        While there are some, what ``topic`` said is forgotten: after the stray is gone the
        owner's next message (the IMU within ms, the recorder's status within 1 s, a new
        calibration) counts again.
        """
        foreign = tuple(sorted(foreign))
        if not foreign:
            self._foreign.pop(topic, None)
            return
        self.foreign_seen += 1
        self._foreign[topic] = foreign
        name = topic.strip('/')
        if name in ('imu/data_raw', 'imu/time_reference'):
            self._last_imu_ns = None
            self._imu_boot_id = None
        elif name == 'gyro_bias':
            self._gyro_bias = None
        elif name == 'recorder/status':
            self._recording = None
            self._recorder_status_ns = None

    @property
    def foreign_publishers(self) -> dict[str, tuple[str, ...]]:
        return dict(self._foreign)

    # Observations -------------------------------------------------------------------------
    def on_imu(self, now_ns: int) -> None:
        self._last_imu_ns = now_ns

    def on_gyro_bias(self, record: GyroBiasRecord) -> None:
        self._gyro_bias = record

    def on_imu_boot_id(self, boot_id: str) -> None:
        """The intruder's current boot_id as the bridge reports it."""
        self._imu_boot_id = boot_id

    def on_recorder_status(self, recording: bool | None, now_ns: int) -> None:
        self._recording = recording
        self._recorder_status_ns = now_ns

    # Commands -----------------------------------------------------------------------------
    def on_hold(self, now_ns: int) -> bool:
        """The board acknowledged a hold; return True if this ended a running trial."""
        ended = self.trial_running
        self.holding = True
        self.last_hold_ns = now_ns
        self.trial_running = False
        return ended

    def on_release(self) -> None:
        """The board acknowledged a release: the trial runs, the magnet no longer holds."""
        self.holding = False
        self.trial_running = True
        self.releases += 1

    def end_trial(self) -> bool:
        """``trial/end``: return True if a trial was running."""
        was = self.trial_running
        self.trial_running = False
        return was

    # The decision -------------------------------------------------------------------------
    def refusals(self, now_ns: int) -> list[InterlockRefused]:
        """Every interlock that forbids a release now (empty list: allowed)."""
        cfg = self.config
        out: list[InterlockRefused] = [
            InterlockRefused(FOREIGN, f'{topic} is also published by {", ".join(nodes)}')
            for topic, nodes in sorted(self._foreign.items())]
        if self.trial_running:
            out.append(InterlockRefused(
                TRIAL_RUNNING, f'{self.releases} release(s) so far; call trial/end or '
                'magnet/hold before the next one'))
        elif self.last_hold_ns is not None and not self.holding:
            # Released and ended, but never held again: the holder is empty.
            out.append(InterlockRefused(MAGNET, 'already released since the last hold'))
        if cfg.require_magnet_holding and not self.holding and not any(
                r.interlock in (TRIAL_RUNNING, MAGNET) for r in out):
            out.append(InterlockRefused(MAGNET, 'no magnet/hold since this node started'))
        if cfg.require_imu:
            if self._last_imu_ns is None:
                out.append(InterlockRefused(IMU_SILENT, 'no imu/data_raw received yet'))
            else:
                silent_s = (now_ns - self._last_imu_ns) * 1e-9
                if silent_s > cfg.imu_silence_timeout_s:
                    out.append(InterlockRefused(
                        IMU_SILENT, f'last imu/data_raw {silent_s:.3f} s ago '
                        f'(> {cfg.imu_silence_timeout_s} s)'))
        if cfg.require_gyro_calibration:
            out.extend(self._gyro_refusal())
        if cfg.require_recording:
            if self._recording is not True or self._recorder_status_ns is None:
                out.append(InterlockRefused(
                    RECORDER, f'recorder/status recording={self._recording!r}'))
            else:
                age_s = (now_ns - self._recorder_status_ns) * 1e-9
                if age_s > cfg.recorder_status_timeout_s:
                    out.append(InterlockRefused(
                        RECORDER, f'recorder/status is {age_s:.1f} s old '
                        f'(> {cfg.recorder_status_timeout_s} s)'))
        return out

    def _gyro_refusal(self) -> list[InterlockRefused]:
        bias = self._gyro_bias
        if bias is None:
            return [InterlockRefused(GYRO, 'no gyro_bias record received')]
        if self.last_hold_ns is not None and bias.stamp_ns <= self.last_hold_ns:
            return [InterlockRefused(
                GYRO, f'last calibration (stamp_ns={bias.stamp_ns}) is older than the last '
                f'hold (stamp_ns={self.last_hold_ns})')]
        if self._imu_boot_id is not None and bias.boot_id != self._imu_boot_id:
            return [InterlockRefused(
                GYRO, f'calibrated on boot_id {bias.boot_id}, intruder now runs boot_id '
                f'{self._imu_boot_id}')]
        return []

    def check_release(self, now_ns: int) -> None:
        """Raise the first refusal (its message lists all of them); return if allowed."""
        refused = self.refusals(now_ns)
        if refused:
            first, others = refused[0], refused[1:]
            reason = first.reason
            if others:
                reason += ' (also ' + '; '.join(str(r) for r in others) + ')'
            raise InterlockRefused(first.interlock, reason)
