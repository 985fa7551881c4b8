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
    bad[1] = (bad[1] + 10 * PERIOD_US) % 2**32
    samples, rep = v.validate(batch([row(1), row(2), bad, row(4)]))
    assert [s.seq for s in samples] == [1, 2, 4] and rep.rejected == {TIME_INCONSISTENT: 1}


def test_counts_to_si():
    scale = ImuScale.from_lsb(65.5, 8192.0)
    v = TelemetryValidator()
    (s,), _ = v.validate(batch([row(1, ay=8192, gz=655)]))
    gx, gy, gz = scale.gyro_rad_s(s)
    assert gz == pytest.approx(math.radians(10.0))
    assert scale.accel_m_s2(s)[1] == pytest.approx(STANDARD_GRAVITY_M_S2)
    with pytest.raises(ValueError, match='gyro_lsb_per_dps'):
        ImuScale.from_lsb(0.0, 8192.0)
