"""Read one of the project's trial bags into numpy arrays per topic (no rclpy).

Reader: ``mcap`` with ``mcap_ros2``'s decoder (it builds the deserializers from the schema
text in the file, so a laptop needs no ROS). Times are integer ns on the bag's clock (the
node clock: wall time in the lab, sim time in simulation); stamps are ``header.stamp``.

What a bag must hold to be a trial (anything else is a :class:`BadBagError` naming the bag):
an MCAP file with the ``ros2`` profile and ``cdr`` messages, ``imu/data_raw`` samples, the
``release`` instant (or a ``trial_summary`` metadata record with ``release_stamp_ns``).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
import json
import math
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np

from sgi_analysis.errors import ForeignBagError, MissingTopicError, UnreadableBagError

MCAP_MAGIC = b'\x89MCAP0\r\n'
IMU_TOPIC = 'imu/data_raw'
POSE_TOPIC = 'sim/pose'
MIN_IMU_SAMPLES = 10
USED_TOPICS = frozenset({IMU_TOPIC, POSE_TOPIC, 'pump/command', 'pump/duty', 'release',
                         'controller/trigger', 'controller/state', 'gyro_bias'})


@dataclass
class TrialBag:
    """The arrays and records of one trial bag.

    Arrays (1-D, same length per topic, sorted by stamp, duplicates removed):
      ``imu_stamp_ns``, ``imu_omega_z_rad_s`` (cylinder axis, CCW positive);
      ``pose_stamp_ns``, ``pose_x_m``, ``pose_y_m``, ``pose_theta_rad`` (``sgi_cell``; empty
      when the bag has no ``sim/pose``); ``pump_command_ns``/``pump_command_duty`` and
      ``pump_duty_ns``/``pump_duty`` (log time, duty 0..1).
    Records: ``triggers`` (``controller/trigger`` JSON objects, each with ``log_time_ns``),
    ``controller_states`` (JSON, with ``log_time_ns``), ``gyro_bias`` (the last one, JSON),
    ``release_stamp_ns``, ``condition`` and ``summary`` (metadata records, values decoded
    from JSON where possible), ``topic_counts`` (messages per topic, leading ``/`` removed).
    """

    path: Path
    imu_stamp_ns: np.ndarray
    imu_omega_z_rad_s: np.ndarray
    pose_stamp_ns: np.ndarray
    pose_x_m: np.ndarray
    pose_y_m: np.ndarray
    pose_theta_rad: np.ndarray
    pump_command_ns: np.ndarray
    pump_command_duty: np.ndarray
    pump_duty_ns: np.ndarray
    pump_duty: np.ndarray
    release_stamp_ns: int | None
    triggers: list[dict] = field(default_factory=list)
    controller_states: list[dict] = field(default_factory=list)
    gyro_bias: dict | None = None
    condition: dict = field(default_factory=dict)
    summary: dict = field(default_factory=dict)
    topic_counts: dict[str, int] = field(default_factory=dict)
    imu_dropped_non_finite: int = 0
    imu_dropped_non_increasing: int = 0

    @property
    def name(self) -> str:
        return self.path.name

    @property
    def trial_id(self) -> str:
        return str(self.condition.get('trial_id') or self.summary.get('trial_id') or self.name)

    @property
    def has_pose(self) -> bool:
        return self.pose_stamp_ns.size > 0


def find_bags(folder: Path | str) -> list[Path]:
    """Every bag under ``folder``: directories holding ``*.mcap`` files, and loose ``.mcap``.

    A bag directory is one entry however many files it holds (``load_trial`` then says what
    is wrong with it); sorted by path so reports are stable.
    """
    folder = Path(folder)
    if folder.is_file():
        return [folder]
    bags: set[Path] = set()
    for mcap in folder.rglob('*.mcap'):
        parent = mcap.parent
        if (parent / 'metadata.yaml').is_file() and parent != folder:
            bags.add(parent)
        else:
            bags.add(mcap)
    return sorted(bags)


def mcap_file(bag: Path) -> Path:
    """The single ``.mcap`` of a bag directory (or ``bag`` itself if it is a file)."""
    if bag.is_file():
        return bag
    if not bag.exists():
        raise UnreadableBagError(bag, 'no such file or directory')
    files = sorted(bag.glob('*.mcap'))
    if len(files) != 1:
        raise UnreadableBagError(bag, f'holds {len(files)} .mcap files, expected one')
    return files[0]


def _check_framing(bag: Path, path: Path) -> None:
    size = path.stat().st_size
    with open(path, 'rb') as stream:
        head = stream.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC:
            raise UnreadableBagError(bag, f'{path.name} is not an MCAP file '
                                          f'(starts with {head[:8]!r})')
        stream.seek(max(0, size - len(MCAP_MAGIC)))
        tail = stream.read(len(MCAP_MAGIC))
    if size < 2 * len(MCAP_MAGIC) or tail != MCAP_MAGIC:
        raise UnreadableBagError(
            bag, f'{path.name} is truncated ({size} bytes, no MCAP footer: the recording '
                 'was cut off; bag_recover can salvage its complete chunks)')


def _decode_metadata_value(text: str) -> Any:
    try:
        return json.loads(text)
    except (ValueError, RecursionError):  # RecursionError: nesting past the parser's stack
        return text


def _stamp_ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _json_record(msg: Any, log_time_ns: int) -> dict | None:
    try:
        record = json.loads(msg.data)
    except (ValueError, AttributeError, RecursionError):
        # A record nested past the parser's stack is as unreadable as one that is not JSON.
        return None
    if not isinstance(record, dict):
        return None
    record['log_time_ns'] = log_time_ns
    return record


def _iter_messages(bag: Path, path: Path, counts: dict[str, int]
                   ) -> Iterator[tuple[str, int, Any]]:
    """Decoded messages of the topics the analysis uses; ``counts`` gets every topic's.

    Only the used topics are decoded (mcap_ros2's dynamic decoder is the cost of a load);
    the other topics' counts come from the summary's statistics.
    """
    with open(path, 'rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        if header.profile != 'ros2':
            raise ForeignBagError(bag, f'MCAP profile {header.profile!r}, not the ros2 '
                                       f'profile the recorder writes (library '
                                       f'{header.library!r})')
        summary = reader.get_summary()
        if summary is None:
            raise UnreadableBagError(bag, f'{path.name} has no summary section')
        encodings = {c.message_encoding for c in summary.channels.values()}
        if encodings - {'cdr'}:
            raise ForeignBagError(bag, f'message encodings {sorted(encodings)}, expected cdr')
        per_channel = summary.statistics.channel_message_counts if summary.statistics else {}
        for channel_id, channel in summary.channels.items():
            topic = channel.topic.lstrip('/')
            counts[topic] = counts.get(topic, 0) + int(per_channel.get(channel_id, 0))
        wanted = [c.topic for c in summary.channels.values()
                  if c.topic.lstrip('/') in USED_TOPICS]
        if not wanted:
            return
        for _schema, channel, message, decoded in reader.iter_decoded_messages(
                topics=wanted, log_time_order=False):
            yield channel.topic.lstrip('/'), message.log_time, decoded


def read_metadata(bag: Path | str) -> dict[str, dict[str, Any]]:
    """The bag's MCAP Metadata records by name, values JSON-decoded where possible."""
    bag = Path(bag)
    path = mcap_file(bag)
    _check_framing(bag, path)
    try:
        with open(path, 'rb') as stream:
            records = list(make_reader(stream).iter_metadata())
    except (McapError, OSError, ValueError, EOFError) as exc:
        raise UnreadableBagError(bag, f'{path.name}: {exc}') from exc
    return {r.name: {k: _decode_metadata_value(v) for k, v in r.metadata.items()}
            for r in records}


def load_trial(bag: Path | str) -> TrialBag:
    """Read ``bag`` (a bag directory or an ``.mcap`` file) into a :class:`TrialBag`.

    Raises :class:`UnreadableBagError` (truncated, corrupt, not MCAP),
    :class:`ForeignBagError` (another profile or encoding, no SGI topics) or
    :class:`MissingTopicError` (no IMU samples, no release instant).
    """
    bag = Path(bag)
    path = mcap_file(bag)
    _check_framing(bag, path)
    metadata = read_metadata(bag)
    imu: list[tuple[int, float]] = []
    pose: list[tuple[int, float, float, float]] = []
    command: list[tuple[int, float]] = []
    duty: list[tuple[int, float]] = []
    triggers: list[dict] = []
    states: list[dict] = []
    bias: dict | None = None
    releases: list[int] = []
    counts: dict[str, int] = {}
    try:
        for topic, log_ns, msg in _iter_messages(bag, path, counts):
            if topic == IMU_TOPIC:
                imu.append((_stamp_ns(msg), float(msg.angular_velocity.z)))
            elif topic == POSE_TOPIC:
                q = msg.pose.orientation
                pose.append((_stamp_ns(msg), float(msg.pose.position.x),
                             float(msg.pose.position.y), 2.0 * math.atan2(q.z, q.w)))
            elif topic == 'pump/command':
                command.append((log_ns, float(msg.data)))
            elif topic == 'pump/duty':
                duty.append((log_ns, float(msg.data)))
            elif topic == 'release':
                releases.append(_stamp_ns(msg))
            elif topic in ('controller/trigger', 'controller/state', 'gyro_bias'):
                record = _json_record(msg, log_ns)
                if record is None:
                    continue
                if topic == 'controller/trigger':
                    triggers.append(record)
                elif topic == 'controller/state':
                    states.append(record)
                else:
                    bias = record
    except (McapError, OSError, ValueError, EOFError, KeyError) as exc:
        # KeyError/ValueError: mcap_ros2 meeting a schema or CDR payload it cannot parse.
        raise UnreadableBagError(bag, f'{path.name}: {type(exc).__name__}: {exc}') from exc

    if not any(counts.values()):
        raise ForeignBagError(bag, 'holds no messages')
    counts = {t: n for t, n in counts.items() if n}
    if IMU_TOPIC not in counts and not any(t.startswith(('controller/', 'trial/'))
                                           for t in counts):
        raise ForeignBagError(bag, f'none of the SGI topics; it holds {sorted(counts)}')
    if len(imu) < MIN_IMU_SAMPLES:
        raise MissingTopicError(
            bag, f'{IMU_TOPIC}: {len(imu)} messages (need >= {MIN_IMU_SAMPLES}); topics '
                 f'present: {sorted(counts)}')

    summary = metadata.get('trial_summary', {})
    condition = dict(metadata.get('trial_condition', {}))
    if not condition and isinstance(summary.get('condition'), dict):
        condition = dict(summary['condition'])
    condition.pop('name', None)
    release_ns = _pick_release(releases, summary, imu)
    if release_ns is None:
        raise MissingTopicError(bag, 'release: no release instant (no release message '
                                     'and no release_stamp_ns in a trial_summary record)')

    stamps, omega, non_finite, non_increasing = _clean_series(imu)
    trial = TrialBag(
        path=bag, imu_stamp_ns=stamps, imu_omega_z_rad_s=omega,
        pose_stamp_ns=np.array([p[0] for p in pose], dtype=np.int64),
        pose_x_m=np.array([p[1] for p in pose], dtype=float),
        pose_y_m=np.array([p[2] for p in pose], dtype=float),
        pose_theta_rad=np.array([p[3] for p in pose], dtype=float),
        pump_command_ns=np.array([c[0] for c in command], dtype=np.int64),
        pump_command_duty=np.array([c[1] for c in command], dtype=float),
        pump_duty_ns=np.array([d[0] for d in duty], dtype=np.int64),
        pump_duty=np.array([d[1] for d in duty], dtype=float),
        release_stamp_ns=release_ns, triggers=triggers, controller_states=states,
        gyro_bias=bias, condition=condition, summary=summary, topic_counts=counts,
        imu_dropped_non_finite=non_finite, imu_dropped_non_increasing=non_increasing)
    if pose:
        order = np.argsort(trial.pose_stamp_ns, kind='stable')
        trial.pose_stamp_ns = trial.pose_stamp_ns[order]
        trial.pose_x_m = trial.pose_x_m[order]
        trial.pose_y_m = trial.pose_y_m[order]
        trial.pose_theta_rad = trial.pose_theta_rad[order]
    return trial


def _pick_release(releases: list[int], summary: dict, imu: list[tuple[int, float]]
                  ) -> int | None:
    """This trial's release: the summary's, else the newest release message in the bag.

    Latched topics are replayed into every new bag, so an older trial's release can be in
    it too; the summary written by the trial runner names the right one.
    """
    from_summary = summary.get('release_stamp_ns')
    if isinstance(from_summary, int):
        return from_summary
    if not releases:
        return None
    last_imu = max(s for s, _ in imu)
    candidates = [r for r in releases if r <= last_imu]
    return max(candidates) if candidates else max(releases)


def _clean_series(imu: list[tuple[int, float]]) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Sort by stamp, drop non-finite samples and repeated stamps; count what was dropped."""
    stamps = np.array([s for s, _ in imu], dtype=np.int64)
    omega = np.array([w for _, w in imu], dtype=float)
    finite = np.isfinite(omega)
    non_finite = int((~finite).sum())
    stamps, omega = stamps[finite], omega[finite]
    order = np.argsort(stamps, kind='stable')
    stamps, omega = stamps[order], omega[order]
    keep = np.ones(stamps.size, dtype=bool)
    keep[1:] = np.diff(stamps) > 0
    return stamps[keep], omega[keep], non_finite, int((~keep).sum())
