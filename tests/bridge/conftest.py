"""The module-scoped ``bridge_rig`` fixture of the bridge node tests (helpers: _bridge_rig)."""

from __future__ import annotations

from collections.abc import Iterator

from _bridge_rig import TOKEN, BridgeRig
from fixtures.devices import write_token_file
from fixtures.processes import ProcessLauncher, wait_until
from fixtures.ros import SpinningNode
import pytest


@pytest.fixture(scope='module')
def bridge_rig(tmp_path_factory) -> Iterator[BridgeRig]:
    from diagnostic_msgs.msg import DiagnosticArray
    from sgi_bridge.emulator import IntruderEmulator, IntruderEmulatorConfig
    from sgi_bridge.emulator.faults import TransportFaults
    from sgi_bridge.motion import ScriptedRotation
    from sgi_bridge.ros_conv import ImuStreamRecorder
    from sgi_common.ros.qos import QosKind, profile
    from std_msgs.msg import Float32, String

    emulator = IntruderEmulator(
        IntruderEmulatorConfig(rate_hz=500, drift_ppm=50.0, seed=11, token=TOKEN,
                               t_us_start=2**32 - 5_000_000,
                               transport=TransportFaults(jitter_ms=1.0)),
        motion=ScriptedRotation()).start()
    log_dir = tmp_path_factory.mktemp('bridge_rig')
    launcher = ProcessLauncher(log_dir)
    spinning = SpinningNode('bridge_rig_observer')
    recorder = ImuStreamRecorder(spinning.node, keep_raw=True)
    bridge = launcher.ros_run('sgi_bridge', 'bridge_node', params={
        'device_url': emulator.url, 'token_file': str(write_token_file(log_dir, TOKEN)),
        'diagnostics_period_s': 0.2,
        # Two shared cores: a loaded machine can stall a healthy reply past 0.3 s.
        'request_timeout_s': 1.0})
    rig = BridgeRig(emulator, bridge, spinning, recorder, launcher)

    def on_diag(msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name == 'sgi_bridge: intruder link':
                with rig.lock:
                    # diagnostic_msgs/DiagnosticStatus.level is a byte.
                    level = status.level if isinstance(status.level, int) else ord(status.level)
                    rig.diagnostics.append(
                        (level, status.message, {kv.key: kv.value for kv in status.values}))

    latched = profile(QosKind.LATCHED)
    node = spinning.node
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 50)
    for topic in ('autonomous/triggered', 'gyro_bias'):
        node.create_subscription(
            String, topic, lambda m, t=topic: rig.strings.setdefault(t, []).append(m.data),
            latched)
    node.create_subscription(Float32, 'pump/duty', lambda m: rig.pump_duty.append(m.data), 50)
    try:
        bridge.wait_for_output(r'intruder link up', timeout=30)
        assert wait_until(lambda: len(recorder.imu) > 100, 30), bridge.output()[-3000:]
        yield rig
    finally:
        launcher.stop_all()
        spinning.close()
        rig.emulator.stop()
