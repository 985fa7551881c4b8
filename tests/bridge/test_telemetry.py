"""TelemetryValidator: nothing invalid passes, every loss is counted where it happened."""

import math

import pytest
from sgi_bridge.telemetry import (
    DUPLICATE_SEQ,
    MALFORMED_ROW,
    NOT_INTEGER,
    OUT_OF_ORDER_SEQ,
    OUT_OF_RANGE,
    STANDARD_GRAVITY_M_S2,
    TIME_INCONSISTENT,
    WRONG_COLUMNS,
    ImuScale,
    TelemetryValidator,
)
from sgi_common.firmware.wire import SAMPLE_COLUMNS, SampleBatch

PERIOD_US = 2000


def row(seq, t0=4_000_000_000, **counts):
    values = {'ax': 1, 'ay': 8192, 'az': -3, 'gx': 5, 'gy': -2, 'gz': 4585} | counts
    t_us = (t0 + seq * PERIOD_US) % 2**32
    return [seq, t_us] + [values[k] for k in SAMPLE_COLUMNS[2:]]


def batch(rows, boot_id='5f3a9c1e', dropped=0, columns=SAMPLE_COLUMNS):
    last = rows[-1][0] if rows and isinstance(rows[-1], list) else 0
    return SampleBatch(boot_id=boot_id, last_seq=last, dropped=dropped, battery_v=8.6,
                       pump_duty=0.0, triggered=None, columns=tuple(columns), rows=rows)


def test_clean_batches_pass_and_time_unwraps_across_the_wrap():
    v = TelemetryValidator(sample_period_us=PERIOD_US)
    # t0 near the wrap: 2^32 - 4e9 us = ~295 s -> wraps around seq 147 000; start close.
    first = [row(s, t0=2**32 - 5 * PERIOD_US) for s in range(10)]
    samples, rep = v.validate(batch(first))
    assert [s.seq for s in samples] == list(range(10))
    assert rep.rejected_total == 0 and rep.lost_on_link == 0 and not rep.rebooted
    steps = [b.device_us - a.device_us for a, b in zip(samples, samples[1:], strict=False)]
    assert steps == [PERIOD_US] * 9
    assert samples[-1].t_us < samples[0].t_us  # the raw counter wrapped


@pytest.mark.parametrize('bad, reason', [
    ([1, 2, 3], MALFORMED_ROW),
    ('not a row', MALFORMED_ROW),
    (None, MALFORMED_ROW),
    ('ax=1.5', NOT_INTEGER),
    ('gz=nan', NOT_INTEGER),
    ('gx=true', NOT_INTEGER),
    ('gy="12"', NOT_INTEGER),
    ('az=40000', OUT_OF_RANGE),
    ('ax=-32769', OUT_OF_RANGE),
])
def test_each_kind_of_bad_row_is_rejected_with_its_reason(bad, reason):
    v = TelemetryValidator(sample_period_us=PERIOD_US)
    if isinstance(bad, str) and '=' in bad:
        key, text = bad.split('=')
        value = {'nan': math.nan, 'true': True, '"12"': '12'}.get(text)
        value = value if value is not None else (float(text) if '.' in text else int(text))
        bad_row = row(3, **{key: value})
    else:
        bad_row = bad
    rows = [row(1), row(2), bad_row, row(4)]
    samples, rep = v.validate(batch(rows))
    assert [s.seq for s in samples] == [1, 2, 4]
    assert rep.rejected == {reason: 1}
    # The rejected row explains the seq gap: nothing counted as lost on the link.
    assert rep.lost_on_link == 0
    assert reason in rep.first_detail


def test_duplicate_out_of_order_and_gaps():
    v = TelemetryValidator(sample_period_us=PERIOD_US)
    samples, rep = v.validate(batch([row(1), row(2), row(2), row(1), row(3), row(7)]))
    assert [s.seq for s in samples] == [1, 2, 3, 7]
    assert rep.rejected == {DUPLICATE_SEQ: 1, OUT_OF_ORDER_SEQ: 1}
    assert rep.lost_on_link == 3
    # Swapped rows: 9 first (8 counted lost), then 8 late: rejected, no longer lost.
    samples, rep = v.validate(batch([row(9), row(8), row(10)]))
    assert [s.seq for s in samples] == [9, 10]
    assert rep.rejected == {OUT_OF_ORDER_SEQ: 1} and rep.lost_on_link == 0
    # Next batch repeating the tail: duplicates again, never accepted twice.
    samples, rep = v.validate(batch([row(10), row(11)]))
    assert [s.seq for s in samples] == [11] and rep.rejected == {DUPLICATE_SEQ: 1}


def test_ring_overflow_is_counted_as_dropped_not_lost():
    v = TelemetryValidator(sample_period_us=PERIOD_US)
    v.validate(batch([row(10)]))
    samples, rep = v.validate(batch([row(s) for s in range(61, 64)], dropped=50))
    assert [s.seq for s in samples] == [61, 62, 63]
    assert rep.dropped_in_ring == 50 and rep.lost_on_link == 0


def test_new_boot_id_resets_sequence_and_counts_reboot():
    v = TelemetryValidator(sample_period_us=PERIOD_US)
    v.validate(batch([row(s) for s in range(500, 505)]))
    samples, rep = v.validate(batch([row(s, t0=1234) for s in range(3, 6)], boot_id='0c77d2a1'))
    assert rep.rebooted and [s.seq for s in samples] == [3, 4, 5]
    assert rep.lost_on_link == 3  # seq 0..2 of the new boot never arrived


def test_wrong_column_set_rejects_the_whole_batch_and_reordered_columns_work():
    v = TelemetryValidator(sample_period_us=PERIOD_US)
    cols = ('seq', 't_us', 'ax', 'ay', 'az', 'gx', 'gy')
    samples, rep = v.validate(batch([row(1)[:7]], columns=cols))
    assert samples == [] and rep.rejected == {WRONG_COLUMNS: 1}
    reordered = ('t_us', 'seq') + SAMPLE_COLUMNS[2:]
    r = row(2)
    samples, rep = v.validate(batch([[r[1], r[0]] + r[2:]], columns=reordered))
    assert [s.seq for s in samples] == [2] and samples[0].t_us == r[1]


def test_t_us_that_disagrees_with_seq_is_rejected():
    v = TelemetryValidator(sample_period_us=PERIOD_US)
    bad = row(3)
    bad[1] = (bad[1] + 500 * PERIOD_US) % 2**32  # 1 s late: no loop delay explains it
    samples, rep = v.validate(batch([row(1), row(2), bad, row(4)]))
    assert [s.seq for s in samples] == [1, 2, 4] and rep.rejected == {TIME_INCONSISTENT: 1}
    assert 'off the schedule' in rep.first_detail


def test_a_jittered_board_loses_no_sample_across_the_wrap():
    # The read times the intruder emulator's jittered loop gives (contract 1.1): spacings
    # from 80 us to ~20 ms; the old rule (a step more than half a period off) refused about
    # a fifth of such rows as time_inconsistent.
    import numpy as np
    from sgi_bridge.emulator.faults import LoopJitter, LoopSchedule

    schedule = LoopSchedule(LoopJitter(), PERIOD_US, np.random.default_rng(4))
    t0 = 2**32 - 10_000_000
    rows = []
    for seq in range(20_000):
        r = row(seq)
        r[1] = (t0 + schedule.read_us(seq)) % 2**32
        rows.append(r)
    spacings = np.diff([schedule.read_us(s) for s in range(20_000)])
    assert spacings.min() < PERIOD_US / 2 and spacings.max() > 5 * PERIOD_US
    v = TelemetryValidator(sample_period_us=PERIOD_US)
    accepted = 0
    for k in range(0, len(rows), 256):
        samples, rep = v.validate(batch(rows[k:k + 256]))
        assert rep.rejected_total == 0, rep
        accepted += len(samples)
    assert accepted == 20_000 and samples[-1].device_us > 2**32


def test_rows_early_against_the_schedule_are_rejected_one_odd_anchor_does_not_block():
    v = TelemetryValidator(sample_period_us=PERIOD_US)
    early = row(100)
    early[1] = row(5)[1] + 1  # seq 100 only a few ms after seq 0: 190 ms early
    samples, rep = v.validate(batch([row(0), row(1), early]))
    assert [s.seq for s in samples] == [0, 1] and rep.rejected == {TIME_INCONSISTENT: 1}
    # A corrupt first t_us (+1 s) becomes the reference: the rows after it are refused
    # until REANCHOR_AFTER of them in a row say it was the odd one, then the stream goes on.
    from sgi_bridge.telemetry import REANCHOR_AFTER, TIME_NOT_INCREASING

    v = TelemetryValidator(sample_period_us=PERIOD_US)
    odd = row(0)
    odd[1] += 1_000_000
    samples, rep = v.validate(batch([odd] + [row(s) for s in range(1, 40)]))
    assert rep.rejected == {TIME_NOT_INCREASING: REANCHOR_AFTER}
    assert [s.seq for s in samples] == [0] + list(range(REANCHOR_AFTER + 1, 40))


def test_counts_to_si():
    scale = ImuScale.from_lsb(65.5, 8192.0)
    v = TelemetryValidator()
    (s,), _ = v.validate(batch([row(1, ay=8192, gz=655)]))
    gx, gy, gz = scale.gyro_rad_s(s)
    assert gz == pytest.approx(math.radians(10.0))
    assert scale.accel_m_s2(s)[1] == pytest.approx(STANDARD_GRAVITY_M_S2)
    with pytest.raises(ValueError, match='gyro_lsb_per_dps'):
        ImuScale.from_lsb(0.0, 8192.0)
