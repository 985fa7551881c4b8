"""The firmware client against the real emulators over HTTP on 127.0.0.1: every contract
status and transport failure becomes the right typed error, with a message that helps and
never shows the token."""

from __future__ import annotations

import math

from fixtures.processes import wait_until
import pytest
import requests
from sgi_bridge import errors
from sgi_bridge.firmware_client import IntruderClient, ReleaseClient
from sgi_common.firmware.wire import DEVICE_INTRUDER, SAMPLE_COLUMNS

TOKEN = 's3cret-token-do-not-log'

# Generous: the machine is shared and loaded; timeouts are tested on their own.
SLOW_OK_S = 5.0


def test_info_reports_the_configuration_and_records_the_exchange(intruder_emulator):
    emulator = intruder_emulator(rate_hz=1000, gyro_fs_dps=2000, accel_fs_g=16, seed=3)
    client = IntruderClient(emulator.url, timeout_s=SLOW_OK_S)
    info = client.info()
    assert info.device == DEVICE_INTRUDER
    assert info.boot_id == emulator.boot_id and len(info.boot_id) == 8
    int(info.boot_id, 16)
    assert (info.imu.rate_hz, info.imu.gyro_fs_dps, info.imu.accel_fs_g) == (1000, 2000, 16)
    assert (info.imu.gyro_lsb_per_dps, info.imu.accel_lsb_per_g) == (16.4, 2048.0)
    assert info.imu.gyro_bias_counts == (0, 0, 0)
    assert info.buffer_len == 2048 and info.pump_duty == 0.0
    assert info.autonomous.enabled is False and info.autonomous.triggered is None
    exchange = client.last_exchange
    assert exchange is not None and exchange.t_send_ns <= exchange.t_recv_ns
    batch = client.samples(max_samples=5)
    assert batch.columns == SAMPLE_COLUMNS
    assert batch.boot_id == info.boot_id
    assert 1 <= len(batch.rows) <= 5 and batch.rows[-1][0] == batch.last_seq
    assert client.last_exchange is not exchange


def test_token_required_and_never_shown(intruder_emulator):
    emulator = intruder_emulator(token=TOKEN)
    for client in (IntruderClient(emulator.url, timeout_s=SLOW_OK_S),
                   IntruderClient(emulator.url, token='wrong', timeout_s=SLOW_OK_S)):
        with pytest.raises(errors.UnauthorizedError) as caught:
            client.info()
        assert caught.value.status == 401 and caught.value.path == '/api/v1/info'
        assert 'token' in str(caught.value)
    good = IntruderClient(emulator.url, token=TOKEN, timeout_s=SLOW_OK_S)
    assert good.info().boot_id == emulator.boot_id
    emulator.faults.error_probability = 1.0
    with pytest.raises(errors.DeviceError) as caught:
        good.samples()
    emulator.stop()
    with pytest.raises(errors.ConnectionFailedError) as refused:
        good.info()
    for text in (str(caught.value), repr(caught.value), str(refused.value), repr(good)):
        assert TOKEN not in text


def test_bad_values_are_400_with_the_value_in_the_message(intruder_emulator):
    client = IntruderClient(intruder_emulator().url, timeout_s=SLOW_OK_S)
    for call, needle in ((lambda: client.samples(max_samples=0), 'max=0'),
                         (lambda: client.samples(max_samples=1025), 'max=1025'),
                         (lambda: client.set_pump(1.5), '1.5'),
                         (lambda: client.set_pump(math.nan), 'duty=nan'),
                         (lambda: client.calibrate(8), 'samples=8'),
                         (lambda: client.set_autonomous(True, omega_start_dps=-5.0), '-5.0')):
        with pytest.raises(errors.BadRequestError) as caught:
            call()
        assert caught.value.status == 400 and needle in str(caught.value)


def test_unknown_path_wrong_method_and_wrong_board(intruder_emulator, release_emulator):
    intruder = intruder_emulator()
    release = release_emulator()
    with pytest.raises(errors.NotFoundError) as caught:
        ReleaseClient(intruder.url, timeout_s=SLOW_OK_S).set_magnet(False)
    assert caught.value.path == '/api/v1/magnet' and '404' in str(caught.value)
    with pytest.raises(errors.MethodNotAllowedError) as caught:
        IntruderClient(intruder.url, timeout_s=SLOW_OK_S)._request('POST', 'info')
    assert 'GET' in str(caught.value)
    with pytest.raises(errors.WrongDeviceError) as caught:
        ReleaseClient(intruder.url, timeout_s=SLOW_OK_S).info()
    assert 'sgi-intruder' in str(caught.value)
    with pytest.raises(errors.WrongDeviceError):
        IntruderClient(release.url, timeout_s=SLOW_OK_S).info()


def test_5xx_are_typed_and_recovery_follows(intruder_emulator):
    emulator = intruder_emulator()
    client = IntruderClient(emulator.url, timeout_s=SLOW_OK_S)
    emulator.faults.error_probability = 1.0
    with pytest.raises(errors.ImuNotAnsweringError) as caught:
        client.samples()
    assert caught.value.status == 503 and 'IMU' in str(caught.value)
    with pytest.raises(errors.UnexpectedStatusError) as caught:
        client.info()
    assert caught.value.status == 500
    emulator.faults.clear()
    assert client.samples().boot_id == emulator.boot_id


def test_timeouts_refusals_and_dropped_requests(intruder_emulator):
    emulator = intruder_emulator()
    client = IntruderClient(emulator.url, timeout_s=0.2)
    emulator.faults.latency_ms = 600.0
    with pytest.raises(errors.DeviceTimeoutError) as caught:
        client.info()
    assert isinstance(caught.value, TimeoutError) and '0.2 s' in str(caught.value)
    emulator.faults.clear()
    client = IntruderClient(emulator.url, timeout_s=SLOW_OK_S)
    emulator.faults.drop_probability = 1.0
    with pytest.raises(errors.ConnectionFailedError) as caught:
        client.info()
    assert isinstance(caught.value, ConnectionError)
    emulator.faults.clear()
    assert wait_until(lambda: _answers(client), timeout=5.0)
    emulator.stop()
    with pytest.raises(errors.ConnectionFailedError) as caught:
        client.info()
    assert emulator.url.split('//')[1] in str(caught.value)
    emulator.start()  # same port again: the client reconnects by itself
    assert client.info().boot_id == emulator.boot_id


def _answers(client: IntruderClient) -> bool:
    try:
        client.info()
    except errors.DeviceError:
        return False
    return True


def test_malformed_truncated_and_oversized_replies(intruder_emulator):
    emulator = intruder_emulator()
    client = IntruderClient(emulator.url, max_body_bytes=1_000_000, timeout_s=SLOW_OK_S)
    cases = {'malformed_json_probability': 'not JSON',
             'truncated_body_probability': 'truncated',
             'oversized_body_probability': 'limit'}
    for knob, needle in cases.items():
        emulator.faults.clear()
        emulator.faults.update(**{knob: 1.0, 'oversized_body_bytes': 3_000_000})
        with pytest.raises(errors.MalformedReplyError) as caught:
            client.samples()
        assert needle in str(caught.value), (knob, str(caught.value))
    emulator.faults.clear()
    assert client.samples().boot_id == emulator.boot_id


def test_reply_fields_of_the_wrong_type_are_malformed(release_emulator):
    """A board answering 200 with a field of the wrong type (case the emulator's knobs do not
    make): served by a tiny real HTTP server, not a fake transport."""
    from sgi_bridge.emulator.http_server import JsonHttpServer, Reply

    bodies = [{'ok': True, 'device': 'sgi-release', 'fw': '1', 'boot_id': 'ab', 't_us': '5',
               'magnet_on': True},
              {'ok': False, 'device': 'sgi-release'},
              [1, 2, 3]]
    served = iter(bodies)
    server = JsonHttpServer({'/api/v1/info': {'GET': lambda request: Reply(200, next(served))}})
    server.start()
    try:
        client = ReleaseClient(server.url, timeout_s=SLOW_OK_S)
        for needle in ("'t_us'", '"ok" is False', 'JSON list'):
            with pytest.raises(errors.MalformedReplyError) as caught:
                client.info()
            assert needle in str(caught.value)
    finally:
        server.stop()


def test_row_faults_pass_through_the_client_unvalidated(intruder_emulator):
    emulator = intruder_emulator(rate_hz=1000)
    client = IntruderClient(emulator.url, timeout_s=SLOW_OK_S)
    assert wait_until(lambda: emulator.newest_seq >= 50, timeout=5.0)
    emulator.row_faults.update(nan_probability=1.0)
    rows = client.samples(after=0, max_samples=20).rows
    assert all(any(isinstance(v, float) and math.isnan(v) for v in row) for row in rows)
    emulator.row_faults.clear()
    emulator.row_faults.duplicate_probability = 1.0
    rows = client.samples(after=0, max_samples=10).rows
    seqs = [row[0] for row in rows]
    assert seqs == [seq for seq in range(1, 11) for _ in (0, 1)]
    emulator.row_faults.clear()
    emulator.row_faults.missing_column_probability = 1.0
    rows = client.samples(after=0, max_samples=10).rows
    assert all(len(row) == len(SAMPLE_COLUMNS) - 1 for row in rows)
    emulator.row_faults.clear()
    rows = client.samples(after=0, max_samples=10).rows
    assert [row[0] for row in rows] == list(range(1, 11))


def test_release_board_contract(release_emulator):
    release = release_emulator(token=TOKEN)
    client = ReleaseClient(release.url, token=TOKEN, timeout_s=SLOW_OK_S)
    info = client.info()
    assert info.magnet_on is True and info.boot_id == release.boot_id
    reply = client.set_magnet(False)
    assert reply.magnet_on is False and release.magnet_on is False
    assert len(release.release_times_ns) == 1
    assert client.set_magnet(True).magnet_on is True
    url = release.url + '/api/v1/magnet'
    auth = {'Authorization': f'Bearer {TOKEN}'}
    bad = requests.post(url, data=b'{"on": "yes"}', headers=auth, timeout=2)
    assert bad.status_code == 400 and bad.json()['ok'] is False and 'yes' in bad.json()['error']
    garbage = requests.post(url, data=b'{not json', headers=auth, timeout=2)
    assert garbage.status_code == 400 and garbage.json()['error'] == 'malformed JSON'
    assert requests.get(url, headers=auth, timeout=2).status_code == 405
    assert requests.get(release.url + '/nope', headers=auth, timeout=2).status_code == 404
    with pytest.raises(errors.UnauthorizedError):
        ReleaseClient(release.url, timeout_s=SLOW_OK_S).info()
    old = release.boot_id
    release.release_now()
    assert release.reboot() != old and client.info().magnet_on is True


def test_at_most_four_connections_the_idle_one_is_purged(intruder_emulator):
    emulator = intruder_emulator(max_connections=4)
    clients = [IntruderClient(emulator.url, timeout_s=SLOW_OK_S) for _ in range(6)]
    for client in clients:  # each keeps its keep-alive connection open
        client.info()
    assert emulator.server.counters.get('connections_purged', 0) >= 2
    assert len(emulator.server.open_sockets) <= 4
    for client in clients:  # the purged ones reconnect transparently
        assert client.info().boot_id == emulator.boot_id


def test_more_row_faults_wrong_type_out_of_range_out_of_order(intruder_emulator):
    emulator = intruder_emulator(rate_hz=1000, seed=2)
    client = IntruderClient(emulator.url, timeout_s=SLOW_OK_S)
    assert wait_until(lambda: emulator.newest_seq >= 50, timeout=5.0)
    emulator.row_faults.update(wrong_type_probability=1.0)
    rows = client.samples(after=0, max_samples=20).rows
    assert all(any(isinstance(v, str) for v in row) for row in rows)
    emulator.row_faults.clear()
    emulator.row_faults.update(out_of_range_probability=1.0)
    rows = client.samples(after=0, max_samples=20).rows
    assert all(any(abs(v) == 40000 for v in row[2:]) for row in rows)
    emulator.row_faults.clear()
    emulator.row_faults.update(out_of_order_probability=0.5)
    seqs = [row[0] for row in client.samples(after=0, max_samples=40).rows]
    assert sorted(seqs) == list(range(1, 41)) and seqs != sorted(seqs)
    with pytest.raises(errors.ConfigValueError, match='nan_probability=1.5'):
        emulator.row_faults.update(nan_probability=1.5)
    with pytest.raises(errors.ConfigValueError, match='unknown fault knob'):
        emulator.faults.update(explode_probability=1.0)


def test_added_delay_lies_within_latency_plus_jitter():
    import numpy as np
    from sgi_bridge.emulator import TransportFaults

    rng = np.random.default_rng(4)
    uniform = TransportFaults(latency_ms=5.0, jitter_ms=3.0)
    draws = np.array([uniform.delay_s(rng) for _ in range(2000)])
    assert draws.min() >= 0.005 and draws.max() <= 0.008
    assert abs(draws.mean() - 0.0065) < 0.0002
    normal = TransportFaults(latency_ms=5.0, jitter_ms=3.0, jitter_distribution='normal')
    draws = np.array([normal.delay_s(rng) for _ in range(2000)])
    assert draws.min() >= 0.005 and draws.max() > 0.011  # half-normal tail beyond 2 sigma
    with pytest.raises(errors.ConfigValueError, match='gauss'):
        TransportFaults(jitter_distribution='gauss').validate()


def test_a_body_that_stalls_midway_is_a_timeout():
    """Headers, then part of the body, then silence (no emulator knob makes this): a raw
    socket server on 127.0.0.1."""
    import socket
    import threading

    listener = socket.socket()
    listener.bind(('127.0.0.1', 0))
    listener.listen()
    release = threading.Event()

    def serve() -> None:
        connection, _ = listener.accept()
        with connection:
            connection.recv(4096)
            connection.sendall(b'HTTP/1.1 200 OK\r\nContent-Type: application/json\r\n'
                               b'Content-Length: 100\r\n\r\n{"ok": tr')
            release.wait(5.0)

    server = threading.Thread(target=serve, daemon=True)
    server.start()
    try:
        client = IntruderClient(f'http://127.0.0.1:{listener.getsockname()[1]}', timeout_s=0.3)
        with pytest.raises(errors.DeviceTimeoutError) as caught:
            client.info()
        assert isinstance(caught.value, TimeoutError) and 'not complete' in str(caught.value)
    finally:
        release.set()
        server.join(timeout=5.0)
        listener.close()


def test_errors_of_the_http_layer_are_json_too(intruder_emulator):
    emulator = intruder_emulator()
    for method in ('OPTIONS', 'BREW'):
        reply = requests.request(method, emulator.url + '/api/v1/info', timeout=SLOW_OK_S)
        assert reply.status_code == 405, method
        assert reply.json()['ok'] is False and method in reply.json()['error']
    assert requests.head(emulator.url + '/api/v1/info', timeout=SLOW_OK_S).status_code == 405
    reply = requests.post(emulator.url + '/api/v1/pump', data=b'{"duty": 0.5',
                          headers={'Content-Type': 'application/json'}, timeout=SLOW_OK_S)
    assert reply.status_code == 400 and reply.json() == {'ok': False, 'error': 'malformed JSON'}


class _RawBodyServer:
    """Answers every request on 127.0.0.1 with ``status`` and the raw ``body`` bytes (bodies
    no emulator knob makes, e.g. hostile JSON); one thread per connection, ``close()`` ends
    them."""

    def __init__(self, status: int, body: bytes) -> None:
        import socket
        import threading

        self._listener = socket.socket()
        self._listener.bind(('127.0.0.1', 0))
        self._listener.listen()
        self._head = (f'HTTP/1.1 {status} X\r\nContent-Type: application/json\r\n'
                      f'Content-Length: {len(body)}\r\nConnection: close\r\n\r\n').encode()
        self._body = body
        self.url = f'http://127.0.0.1:{self._listener.getsockname()[1]}'
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        while True:
            try:
                connection, _ = self._listener.accept()
            except OSError:
                return  # closed
            with connection:
                connection.recv(65536)
                connection.sendall(self._head + self._body)

    def close(self) -> None:
        import socket

        # close() alone does not wake a thread blocked in accept() on Linux: shutdown does.
        try:
            self._listener.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass  # not connected, on some platforms: close() is then enough
        self._listener.close()
        self._thread.join(timeout=5.0)
        assert not self._thread.is_alive(), 'the raw server thread did not end'


HUGE_INTEGER = b'1' * 5000  # past Python's 4300-digit int conversion limit: ValueError
DEEP_NESTING = b'[' * 200_000 + b']' * 200_000  # past the recursion limit: RecursionError


@pytest.mark.parametrize('status', [200, 500])
@pytest.mark.parametrize('body, needle', [
    (b'{"ok": true, "device": "sgi-intruder", "t_us": ' + HUGE_INTEGER + b'}', 'reply is'),
    (b'{"ok": true, "device": ' + DEEP_NESTING + b'}', 'reply is'),
    (DEEP_NESTING, 'reply is')])
def test_hostile_json_is_a_typed_error_not_a_crash(status, body, needle):
    """A reply with a 5000-digit integer or nesting deeper than the parser's recursion limit
    raised ValueError / RecursionError out of the client (and killed the bridge's services
    and the release node); now it is the client's MalformedReplyError (200) or the status'
    typed error (5xx), with a short message."""
    server = _RawBodyServer(status, body)
    try:
        for client in (IntruderClient(server.url, timeout_s=SLOW_OK_S),
                       ReleaseClient(server.url, timeout_s=SLOW_OK_S)):
            expected = errors.MalformedReplyError if status == 200 else errors.DeviceError
            with pytest.raises(expected) as caught:
                client.info()
            if status == 200:
                assert needle in str(caught.value)
            else:
                assert isinstance(caught.value, errors.HttpStatusError), type(caught.value)
            assert len(str(caught.value)) < 400
            client.close()
    finally:
        server.close()


def test_parse_json_turns_every_decode_failure_into_one_error():
    from sgi_common.firmware.wire import ReplyDecodeError, parse_json

    assert parse_json(b'{"a": [1, 2.5, null]}') == {'a': [1, 2.5, None]}
    for raw, needle in ((HUGE_INTEGER, 'cannot be decoded'), (DEEP_NESTING, 'nested'),
                        (b'\xff\xfe{', 'UTF-8'), (b'{"a": ', 'not JSON')):
        with pytest.raises(ReplyDecodeError, match=needle):
            parse_json(raw)


@pytest.mark.parametrize('body', [b'{"duty": ' + HUGE_INTEGER + b'}',
                                  b'[' * 20_000 + b']' * 20_000,  # within the 64 KiB limit
                                  b'\xff{"duty": 1}'])
def test_the_emulator_answers_hostile_request_json_with_400(intruder_emulator, body):
    """The emulator read request bodies with json.loads catching only JSONDecodeError: a
    5000-digit integer or deep nesting killed the request's handler instead of the 400 the
    firmware answers."""
    emulator = intruder_emulator()
    reply = requests.post(f'{emulator.url}/api/v1/pump', data=body, timeout=SLOW_OK_S,
                          headers={'Content-Type': 'application/json'})
    assert reply.status_code == 400 and reply.json() == {'ok': False,
                                                          'error': 'malformed JSON'}
    assert IntruderClient(emulator.url, timeout_s=SLOW_OK_S).info().pump_duty == 0.0
