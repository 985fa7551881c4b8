"""The sim node's ROS-free core: IMU model kinematics and counts, lockstep clock, plants, boards.

Tolerances: the specific-force formula is checked to 1e-12 m/s^2 (same arithmetic, other
route); counts exactly (noise off: the MPU model is deterministic rounding).
"""

import math
from pathlib import Path

import numpy as np
import pytest
from sgi_sim.imu_model import ImuModel, ImuModelConfig, RigidBodySample, specific_force_body
from sgi_sim.plant import HoldAfter, ScriptedPlant
from sgi_sim.sim_clock import ActuationQueue, LockstepGate, PlantStepper, SampleClock
from sgi_sim.sim_errors import BoardStateError, SimConfigError
from sgi_sim.sim_params import PARAMETER_SPECS, check_value
from sgi_sim.virtual_boards import VirtualIntruderBoard, VirtualReleaseBoard
import yaml

G = 9.80665
TOP = Path(__file__).resolve().parents[2]


def _rotation_analytic(theta, omega, alpha, r_body):
    """Specific force in the body frame for a pure rotation about the CoM, derived in the
    BODY frame: gravity R^T (0, g) = g (sin t, cos t); centripetal -w^2 r; tangential
    alpha z x r = alpha (-r_y, r_x)."""
    rx, ry = r_body
    return np.array([G * math.sin(theta) - omega ** 2 * rx - alpha * ry,
                     G * math.cos(theta) - omega ** 2 * ry + alpha * rx, 0.0])


@pytest.mark.parametrize('theta', [0.0, 0.3, -1.2, 2.9])
@pytest.mark.parametrize('r_body', [(0.0, -0.02), (0.015, 0.01), (0.0, 0.0)])
def test_specific_force_steady_rotation_matches_analytic(theta, r_body):
    omega = math.radians(105.0)
    sample = RigidBodySample(theta, omega, 0.0, 0.0, 0.0)
    got = specific_force_body(sample, r_body, G)
    np.testing.assert_allclose(got, _rotation_analytic(theta, omega, 0.0, r_body), atol=1e-12)
    if r_body != (0.0, 0.0):
        # The centripetal term is there and points from the sensor toward the CoM.
        at_com = specific_force_body(sample, (0.0, 0.0), G)
        radial = got[:2] - at_com[:2]
        assert np.dot(radial, r_body) < 0
        assert math.isclose(np.linalg.norm(radial), omega ** 2 * math.hypot(*r_body),
                            rel_tol=1e-12)


def test_specific_force_tangential_and_linear_terms():
    r_body = (0.02, -0.01)
    theta, omega, alpha = 0.7, 1.5, -40.0
    sample = RigidBodySample(theta, omega, alpha, 0.0, 0.0)
    np.testing.assert_allclose(specific_force_body(sample, r_body, G),
                               _rotation_analytic(theta, omega, alpha, r_body), atol=1e-12)
    # Free fall at theta 0 reads zero on every axis at the CoM.
    falling = RigidBodySample(0.0, 0.0, 0.0, 0.0, -G)
    np.testing.assert_allclose(specific_force_body(falling, (0.0, 0.0), G), 0.0, atol=1e-12)


def test_counts_quantize_and_saturate_at_the_configured_range():
    model = ImuModel(ImuModelConfig(rate_hz=500, gyro_fs_dps=500, accel_fs_g=4,
                                    offset_body_m=(0.0, -0.02), noise=False),
                     np.random.default_rng(0))
    omega = math.radians(70.0)
    counts = model.counts(RigidBodySample(0.0, omega, 0.0, 0.0, 0.0))
    ax, ay, az, gx, gy, gz = counts
    assert gz == round(70.0 * 65.5) and gx == gy == 0
    # Sensor 2 cm below the CoM: centripetal +w^2 * 0.02 upward (toward the CoM) on y.
    assert ay == round((G + omega ** 2 * 0.02) / G * 8192.0)
    assert ax == 0 and az == 0
    # Beyond full scale: the registers saturate, never wrap.
    fast = model.counts(RigidBodySample(0.0, math.radians(900.0), 0.0, 0.0, 0.0))
    assert fast[5] == 32767
    hard = model.counts(RigidBodySample(0.0, 0.0, 0.0, -10 * G, 0.0))
    assert hard[0] == -32768
    coarse = ImuModel(ImuModelConfig(gyro_fs_dps=2000, accel_fs_g=16, noise=False),
                      np.random.default_rng(0))
    assert coarse.counts(RigidBodySample(0.0, math.radians(900.0), 0.0, 0.0, 0.0))[5] == round(
        900.0 * 16.4)


def test_counts_noise_is_seeded():
    def run(seed):
        model = ImuModel(ImuModelConfig(noise=True), np.random.default_rng(seed))
        return [model.counts(RigidBodySample(0.1, 0.5, 0.0, 0.0, 0.0)) for _ in range(200)]

    assert run(3) == run(3)
    assert run(3) != run(4)


def test_imu_config_rejects_bad_values():
    with pytest.raises(SimConfigError, match='imu.rate_hz=300'):
        ImuModelConfig(rate_hz=300).validate()
    with pytest.raises(SimConfigError, match='offset_body_m'):
        ImuModelConfig(offset_body_m=(0.0, float('nan'))).validate()


def test_stepper_applies_delayed_commands_at_their_instant():
    plant = ScriptedPlant()
    clock = SampleClock(500, 1_000_000_000)
    stepper = PlantStepper(plant, clock, ActuationQueue(0.003))
    stepper.command('release')  # received at t = 1.000 s, effective 1.003 s
    first = stepper.step()
    assert first.stamp_ns == 1_002_000_000 and not first.state.released
    second = stepper.step()
    assert second.state.released and [c.kind for c in second.applied] == ['release']
    assert second.applied[0].effective_ns == 1_003_000_000
    # The plant ran 1 ms since the release inside that sample period.
    assert math.isclose(plant.state().t_s, 0.004, abs_tol=1e-12)
    with pytest.raises(SimConfigError):
        stepper.command('explode')


def test_scripted_plant_pump_grows_bladder_and_slows_rotation():
    def run(pump_at):
        plant = ScriptedPlant()
        plant.release()
        for k in range(300):  # 0.6 s at 2 ms
            if k == pump_at:
                plant.set_pump(1.0)
            plant.advance(0.002)
        return plant.state()

    passive, pumped = run(None), run(75)
    assert passive.bladder_radius_m == pytest.approx(1e-4)
    assert pumped.bladder_radius_m > 6e-3
    assert abs(pumped.theta_rad) < abs(passive.theta_rad)


def test_scripted_plant_pump_on_before_the_release_slows_the_fall():
    """Mode "on": the pump is switched on at the arm, before the release."""
    def run(pump_before_release):
        plant = ScriptedPlant()
        if pump_before_release:
            plant.set_pump(1.0)
        plant.advance(0.01)
        plant.release()
        for _ in range(300):  # 0.6 s at 2 ms
            plant.advance(0.002)
        return plant.state()

    passive, pumped = run(False), run(True)
    assert pumped.bladder_radius_m > passive.bladder_radius_m
    assert abs(pumped.theta_rad) < 0.5 * abs(passive.theta_rad)


def test_hold_after_freezes_the_plant():
    plant = HoldAfter(ScriptedPlant(), 0.1)
    plant.release()
    for _ in range(100):
        state = plant.advance(0.002)
    assert plant.frozen and state.omega_rad_s == 0.0 and state.t_s == pytest.approx(0.2)


def test_lockstep_gate():
    gate = LockstepGate(True, timeout_s=1.0)
    assert gate.may_advance(0.0, ack_publishers=1)
    gate.published(5, wall_s=0.0)
    assert not gate.may_advance(0.5, ack_publishers=1)
    gate.ack(4)
    assert not gate.may_advance(0.5, ack_publishers=1)
    gate.ack(5)
    assert gate.may_advance(0.5, ack_publishers=1)
    gate.published(6, wall_s=1.0)
    assert gate.may_advance(2.5, ack_publishers=1) and gate.acks_missed == 1
    gate.published(7, wall_s=3.0)
    assert gate.may_advance(3.0, ack_publishers=0) and gate.free_run_samples == 1


def test_virtual_board_autonomous_and_calibration():
    board = VirtualIntruderBoard(np.random.default_rng(1), gyro_lsb_per_dps=65.5)
    board.set_autonomous(True, 70.0, 0.8, latch=False)
    with pytest.raises(BoardStateError, match='autonomous'):
        board.set_pump(1.0)
    below = board.take_sample((0, 8192, 0, 0, 0, round(69.9 * 65.5)), 0, 10, 0.002)
    assert below.triggered is None and board.pump_duty == 0.0
    above = board.take_sample((0, 8192, 0, 0, 0, round(70.0 * 65.5)), 2000, 12, 0.002)
    assert above.triggered.seq == 1 and above.pump_change == 0.8
    off = board.take_sample((0, 8192, 0, 0, 0, 0), 4000, 14, 0.002)
    assert off.pump_change == 0.0
    board.set_autonomous(False)
    board.start_calibration(16)
    rng = np.random.default_rng(2)
    for k in range(16):
        result = board.take_sample((0, 0, 0, 30, -20, 40 + int(rng.integers(-3, 4))),
                                   6000 + k, 0, 0.002)
    assert result.calibration.bias_counts[:2] == (30, -20)
    assert board.take_sample((0, 0, 0, 30, -20, 40), 0, 0, 0.002).counts[3:5] == (0, 0)
    board.start_calibration(16)
    for k in range(16):  # rotating at +-100 deg/s: std far above 2 deg/s
        result = board.take_sample((0, 0, 0, 0, 0, (-1) ** k * 6550), 0, 0, 0.002)
    assert result.calibration.bias_counts is None and board.bias_counts[:2] == (30, -20)
    release = VirtualReleaseBoard(np.random.default_rng(0))
    release.release()
    with pytest.raises(BoardStateError, match='not holding'):
        release.release()


def test_virtual_board_runs_the_firmware_models_rules():
    """The rules the virtual board shares with the HTTP emulator (sgi_common.firmware): a
    disarm turns off the pump the mode turned on (the next sample reports it), a pump
    command below the battery cut-off is refused, the threshold must be within full scale."""
    board = VirtualIntruderBoard(np.random.default_rng(1), gyro_lsb_per_dps=65.5,
                                 battery_start_v=6.6, battery_drain_v_per_s=1.0)
    board.set_autonomous(True, 70.0, 1.0, latch=True)
    assert board.take_sample((0, 8192, 0, 0, 0, 6550), 0, 0, 0.002).pump_change == 1.0
    board.set_autonomous(False)
    assert board.pump_duty == 0.0 and board.triggered is None
    assert board.take_sample((0, 8192, 0, 0, 0, 6550), 2000, 2, 0.002).pump_change == 0.0
    assert board.set_pump(1.0) == 1.0
    for k in range(60):  # 1 V/s at full duty: below 6.5 V within 0.1 s
        sample = board.take_sample((0, 8192, 0, 0, 0, 0), 4000 + 2000 * k, 4 + 2 * k, 0.002)
        if sample.pump_change is not None:
            break
    assert sample.pump_change == 0.0 and board.battery_v < 6.5
    with pytest.raises(BoardStateError, match='battery low'):
        board.set_pump(0.5)
    with pytest.raises(SimConfigError, match='omega_start_dps'):
        board.set_autonomous(True, 600.0)  # above the 500 deg/s full scale


def test_config_yaml_equals_declared_defaults():
    data = yaml.safe_load((TOP / 'ros_ws/src/sgi_sim/config/sim_node.yaml').read_text())
    params = data['/**']['ros__parameters']
    assert params == {name: spec.default for name, spec in PARAMETER_SPECS.items()}


@pytest.mark.parametrize('name,value', [
    ('real_time_factor', float('nan')), ('real_time_factor', -1.0), ('imu.rate_hz', 300),
    ('plant', 'lammps'), ('imu.offset_from_com_m', [0.0]), ('actuation_delay_s', 2.0)])
def test_parameter_values_rejected_with_reason(name, value):
    with pytest.raises(SimConfigError, match=name):
        check_value(name, value)


def test_buffered_motion_tracks_host_time_and_delays_the_pump():
    """http mode's buffer: the plant starts at the magnet opening, runs at most the delay
    ahead of host time, samples interpolate, a pump change acts delay later in plant time."""
    import threading

    from sgi_sim.sim_http import BufferedSimMotion

    host = {'ns': 10_000_000_000}
    clock = SampleClock(500, 1_000_000_000)
    stepper = PlantStepper(ScriptedPlant(), clock, ActuationQueue(0.004))
    imu = ImuModel(ImuModelConfig(noise=False), np.random.default_rng(0))
    motion = BufferedSimMotion(stepper, imu, delay_s=0.004, wait_s=0.5,
                               clock_ns=lambda: host['ns'])
    stop = threading.Event()
    omega, force = motion.sample(None)
    assert omega[2] == 0.0 and force[1] == pytest.approx(G)
    assert motion.work(stop, idle_wait_s=0.001) is None  # hanging: nothing to compute
    motion.on_release(host['ns'] / 1e9)
    host['ns'] += 100_000_000  # 0.1 s of host time after the release
    steps = 0
    while motion.work(stop, idle_wait_s=0.001) is not None:
        steps += 1
    # The plant is released delay (4 ms) after the current sample (t_s = 0 from then on)
    # and caught up to host time + delay (t_s = 0.104 s), not beyond: 54 samples of 2 ms.
    assert steps == 54
    expected = ScriptedPlant()
    expected.release()
    for _ in range(50):
        state = expected.advance(0.002)
    omega, _ = motion.sample(0.1)
    assert omega[2] == pytest.approx(state.omega_rad_s, rel=1e-9)
    omega_mid, _ = motion.sample(0.101)
    after = expected.advance(0.002).omega_rad_s
    assert omega_mid[2] == pytest.approx(0.5 * (state.omega_rad_s + after), rel=1e-9)
    motion.on_pump(1.0, 0.1)  # takes effect at plant t = 0.104 s
    host['ns'] += 20_000_000
    while motion.work(stop, idle_wait_s=0.001) is not None:
        pass
    assert stepper.last_state.bladder_radius_m > 1e-4
    assert motion.late_commands == 0 and motion.gave_up == 0
    # Asking beyond what host time allows: waits, then holds the last state (counted).
    motion.sample(5.0)
    assert motion.gave_up == 1


def test_interfaces_doc_lists_every_parameter_with_its_default():
    doc = (TOP / 'docs/interfaces.md').read_text()
    section = doc[doc.index('<!-- section:sgi_sim -->'):doc.index('<!-- /section:sgi_sim -->')]
    for name, spec in PARAMETER_SPECS.items():
        rows = [line for line in section.splitlines() if line.startswith(f'| `{name}` |')]
        assert len(rows) == 1, name
        assert spec.description in rows[0], name


def test_lockstep_gate_waits_for_the_pump_commands_an_ack_counts():
    gate = LockstepGate(True, timeout_s=1.0)
    gate.published(5, wall_s=0.0)
    gate.ack(5, pump_commands=2)  # the ack overtook two commands
    assert not gate.complete and not gate.may_advance(0.5, ack_publishers=1)
    gate.pump_command()
    assert not gate.may_advance(0.5, ack_publishers=1)
    gate.pump_command()
    assert gate.complete and gate.may_advance(0.5, ack_publishers=1)
    # A command that never comes: the timeout advances anyway, counted both ways.
    gate.published(6, wall_s=1.0)
    gate.ack(6, pump_commands=3)
    assert not gate.may_advance(1.5, ack_publishers=1)
    assert gate.may_advance(2.0, ack_publishers=1)
    assert gate.acks_missed == 1 and gate.commands_missing == 1
    # A second publisher's commands only make it wait less (the count is a lower bound).
    gate.published(7, wall_s=3.0)
    for _ in range(3):
        gate.pump_command()
    gate.ack(7, pump_commands=3)
    assert gate.complete


class CountingPlant(ScriptedPlant):
    """The scripted plant, counting how often it is advanced."""

    def __init__(self) -> None:
        super().__init__()
        self.advances = 0

    def advance(self, dt_s: float):
        self.advances += 1
        return super().advance(dt_s)


def test_hold_after_inflates_a_held_bladder_then_holds_again():
    """Mode on: the pump before the release grows the bladder (the plant is advanced with the
    intruder hanging) until it is full; then the plant rests until the release."""
    inner = CountingPlant()
    plant = HoldAfter(inner, 0.5)
    plant.advance(0.002)
    assert inner.advances == 0
    plant.set_pump(1.0)
    radii = [plant.advance(0.002).bladder_radius_m for _ in range(100)]  # 0.2 s
    full = radii[-1]
    # The paper's bubble fills in 0.1 s at duty 1: full by then, not advanced after.
    assert radii[0] < full and radii[60] == full and full == pytest.approx(7e-3)
    assert 50 <= inner.advances <= 60
    state = plant.advance(0.002)
    assert state.omega_rad_s == 0.0 and state.t_s == pytest.approx(0.204)
    held_advances = inner.advances
    plant.release()
    assert plant.advance(0.002).bladder_radius_m == full
    assert inner.advances == held_advances + 1
