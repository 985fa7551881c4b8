"""HTTP clients of the two SGI boards (firmware contract ``shared/esp32_http_api.md``).

Blocking, one request at a time per client (use one client per thread). Every call has a
timeout, records :attr:`last_exchange` (host clock around the exchange, for clock sync;
``time.monotonic_ns`` unless a ``clock_ns`` is given)
and raises a typed :class:`~sgi_bridge.errors.DeviceError` subclass on any failure.
"""

from __future__ import annotations

from collections.abc import Callable
import json
import math
import time
from typing import Any
from urllib.parse import urlsplit

import requests
from sgi_common.firmware.wire import (
    API_PREFIX,
    CALIBRATE_MAX_SAMPLES,
    CALIBRATE_MIN_SAMPLES,
    DEVICE_INTRUDER,
    DEVICE_RELEASE,
    Exchange,
    IntruderInfo,
    MagnetReply,
    PumpReply,
    ReleaseInfo,
    ReplyDecodeError,
    SampleBatch,
    WireFormatError,
    decode_bias,
    decode_intruder_info,
    decode_magnet_reply,
    decode_pump_reply,
    decode_release_info,
    decode_sample_batch,
    field,
    parse_json,
)

from sgi_bridge import errors

_READ_CHUNK_BYTES = 64 * 1024
#: Slowest rate the board supports, Hz: bounds how long a calibration may block.
_SLOWEST_RATE_HZ = 100
_TIMEOUT_REASONS = frozenset({'ReadTimeoutError', 'ConnectTimeoutError', 'TimeoutError',
                              'timeout'})


class _BoardClient:
    """Transport shared by both clients: session, auth, timeouts, body limit, errors."""

    expected_device = ''

    def __init__(self, base_url: str, token: str | None = None, timeout_s: float = 0.5,
                 clock_ns: Callable[[], int] = time.monotonic_ns,
                 max_body_bytes: int = 4_000_000) -> None:
        parts = urlsplit(base_url)
        if parts.scheme not in ('http', 'https') or not parts.netloc:
            raise errors.ConfigValueError('base_url', base_url, 'expected http://host[:port]')
        if not (timeout_s > 0 and math.isfinite(timeout_s)):
            raise errors.ConfigValueError('timeout_s', timeout_s, 'must be a finite value > 0')
        if max_body_bytes < 1024:
            raise errors.ConfigValueError('max_body_bytes', max_body_bytes, 'must be >= 1024')
        self.base_url = base_url.rstrip('/')
        self.timeout_s = float(timeout_s)
        self.max_body_bytes = int(max_body_bytes)
        self._clock_ns = clock_ns
        self._session = requests.Session()
        # The boards are on the lab LAN: no proxy or .netrc lookup (a stat() and an
        # environment scan on every request otherwise, ~1 ms at 100 requests/s).
        self._session.trust_env = False
        self._session.headers['Accept'] = 'application/json'
        self._auth_headers = {'Authorization': f'Bearer {token}'} if token else {}
        self.last_exchange: Exchange | None = None

    def __repr__(self) -> str:
        auth = 'token' if self._auth_headers else 'no token'
        return f'{type(self).__name__}({self.base_url!r}, {auth}, timeout_s={self.timeout_s})'

    def close(self) -> None:
        """Close the keep-alive connections."""
        self._session.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # -- transport -------------------------------------------------------------------------
    def _request(self, method: str, name: str, *, params: dict | None = None,
                 body: dict | None = None, timeout_s: float | None = None) -> dict[str, Any]:
        """Send one request and return the reply object (``ok`` true checked)."""
        path = f'{API_PREFIX}/{name}'
        timeout = self.timeout_s if timeout_s is None else timeout_s
        data = None
        headers = dict(self._auth_headers)
        if body is not None:
            data = json.dumps(body).encode()
            headers['Content-Type'] = 'application/json'
        t_send = self._clock_ns()
        try:
            with self._session.request(method, self.base_url + path, params=params,
                                       data=data, headers=headers, timeout=timeout,
                                       stream=True) as response:
                raw = self._read_limited(response, path)
                status = response.status_code
        except requests.exceptions.Timeout as exc:
            raise errors.DeviceTimeoutError(
                f'{path}: no reply within {timeout:g} s ({type(exc).__name__})',
                path=path) from None
        except requests.exceptions.ChunkedEncodingError as exc:
            raise errors.MalformedReplyError(
                f'{path}: reply body truncated ({_reason(exc)})', path=path) from None
        except requests.exceptions.ConnectionError as exc:
            reason = _reason(exc)
            if reason in _TIMEOUT_REASONS:
                # requests reports a timeout while reading the body as a ConnectionError.
                raise errors.DeviceTimeoutError(
                    f'{path}: reply not complete within {timeout:g} s ({reason})',
                    path=path) from None
            raise errors.ConnectionFailedError(
                f'{path}: connection to {self.base_url} failed ({reason})',
                path=path) from None
        except requests.exceptions.RequestException as exc:
            raise errors.ConnectionFailedError(
                f'{path}: request failed ({type(exc).__name__})', path=path) from None
        t_recv = self._clock_ns()
        self.last_exchange = Exchange(t_send, t_recv)
        return self._decode(raw, status, path)

    def _read_limited(self, response: requests.Response, path: str) -> bytes:
        declared = response.headers.get('Content-Length')
        if declared is not None and declared.isdigit() and int(declared) > self.max_body_bytes:
            raise errors.MalformedReplyError(
                f'{path}: reply of {declared} bytes exceeds the limit of '
                f'{self.max_body_bytes} bytes', path=path, status=response.status_code)
        chunks = []
        size = 0
        for chunk in response.iter_content(_READ_CHUNK_BYTES):
            size += len(chunk)
            if size > self.max_body_bytes:
                raise errors.MalformedReplyError(
                    f'{path}: reply larger than the limit of {self.max_body_bytes} bytes '
                    f'(stopped reading)', path=path, status=response.status_code)
            chunks.append(chunk)
        return b''.join(chunks)

    def _decode(self, raw: bytes, status: int, path: str) -> dict[str, Any]:
        try:
            # Not json.loads: a hostile body (a 5000-digit integer, deep nesting) raises
            # ValueError or RecursionError there, which must not escape the typed errors.
            reply = parse_json(raw)
        except ReplyDecodeError:
            reply = None
        if status != 200:
            self._raise_status(reply, raw, status, path)
        if not isinstance(reply, dict):
            what = 'not JSON' if reply is None else f'a JSON {type(reply).__name__}'
            raise errors.MalformedReplyError(
                f'{path}: reply is {what}, not an object: {errors.excerpt(raw)!r}',
                path=path, status=status, device_error=errors.excerpt(raw))
        if reply.get('ok') is not True:
            raise errors.MalformedReplyError(
                f'{path}: HTTP 200 but "ok" is {reply.get("ok", "missing")!r}: '
                f'{errors.excerpt(raw)!r}', path=path, status=status,
                device_error=str(reply.get('error', '')))
        return reply

    def _raise_status(self, reply: Any, raw: bytes, status: int, path: str) -> None:
        if isinstance(reply, dict) and isinstance(reply.get('error'), str):
            text = reply['error']
        else:
            text = errors.excerpt(raw) or '(empty body)'
        if status == 409:
            boot_id = reply.get('boot_id') if isinstance(reply, dict) else None
            raise errors.ConflictError(path, status, text,
                                       boot_id if isinstance(boot_id, str) else None)
        raise errors.STATUS_ERRORS.get(status, errors.UnexpectedStatusError)(path, status, text)

    def _check_device(self, reply: dict[str, Any], path: str) -> None:
        device = _decoded(lambda r: field(r, 'device', str), reply, path)
        if device != self.expected_device:
            raise errors.WrongDeviceError(
                f'{path}: expected device {self.expected_device!r}, got {device!r} at '
                f'{self.base_url}', path=path, status=200, device_error=device)


class IntruderClient(_BoardClient):
    """Client of the intruder board (``"device": "sgi-intruder"``)."""

    expected_device = DEVICE_INTRUDER

    def __init__(self, base_url: str, token: str | None = None, timeout_s: float = 0.5,
                 clock_ns: Callable[[], int] = time.monotonic_ns,
                 max_body_bytes: int = 4_000_000) -> None:
        super().__init__(base_url, token, timeout_s, clock_ns, max_body_bytes)
        self._rate_hz_hint = _SLOWEST_RATE_HZ

    def info(self) -> IntruderInfo:
        """``GET /api/v1/info``; raises :class:`WrongDeviceError` for another board."""
        path = f'{API_PREFIX}/info'
        reply = self._request('GET', 'info')
        self._check_device(reply, path)
        info = _decoded(decode_intruder_info, reply, path)
        if info.imu.rate_hz > 0:
            self._rate_hz_hint = info.imu.rate_hz
        return info

    def samples(self, after: int | None = None, max_samples: int = 256) -> SampleBatch:
        """``GET /api/v1/samples?after=&max=``; ``rows`` are returned unvalidated."""
        path = f'{API_PREFIX}/samples'
        params: dict[str, int] = {'max': int(max_samples)}
        if after is not None:
            params['after'] = int(after)
        reply = self._request('GET', 'samples', params=params)
        return _decoded(decode_sample_batch, reply, path)

    def set_pump(self, duty: float, lease_ms: int | None = None) -> PumpReply:
        """``POST /api/v1/pump``: PWM duty 0..1 (409 while autonomous mode is enabled).

        ``lease_ms`` (contract 1.1, 50..10000): the board turns the pump off itself when no
        further pump request arrives within that long; None: no lease (as in 1.0).
        """
        path = f'{API_PREFIX}/pump'
        body: dict[str, Any] = {'duty': float(duty)}
        if lease_ms is not None:
            body['lease_ms'] = int(lease_ms)
        reply = self._request('POST', 'pump', body=body)
        return _decoded(decode_pump_reply, reply, path)

    def calibrate(self, samples: int = 256, timeout_s: float | None = None
                  ) -> tuple[int, int, int]:
        """``POST /api/v1/calibrate``: new gyro bias in counts.

        Blocks for ``samples`` / rate seconds of device time; the default timeout adds that
        duration (at the rate last seen in :meth:`info`, else 100 Hz) to ``timeout_s``.
        Raises :class:`ConflictError` with ``.moving`` when the board was not at rest.
        """
        path = f'{API_PREFIX}/calibrate'
        if timeout_s is None:
            count = min(max(int(samples), CALIBRATE_MIN_SAMPLES), CALIBRATE_MAX_SAMPLES)
            timeout_s = self.timeout_s + 1.5 * count / self._rate_hz_hint
        reply = self._request('POST', 'calibrate', body={'samples': int(samples)},
                              timeout_s=timeout_s)
        return _decoded(lambda r: decode_bias(r, 'gyro_bias_counts'), reply, path)

    def set_autonomous(self, enabled: bool, omega_start_dps: float = 70.0, duty: float = 1.0,
                       latch: bool = True, max_on_ms: int | None = None) -> None:
        """``POST /api/v1/autonomous``: arm (threshold deg/s, duty 0..1, latch) or disarm.

        ``max_on_ms`` (contract 1.1, 10..10000): the board turns the pump it started off
        again after that long; None: no limit (as in 1.0).
        """
        body: dict[str, Any] = {'enabled': bool(enabled)}
        if enabled:
            body.update(omega_start_dps=float(omega_start_dps), duty=float(duty),
                        latch=bool(latch))
            if max_on_ms is not None:
                body['max_on_ms'] = int(max_on_ms)
        self._request('POST', 'autonomous', body=body)


class ReleaseClient(_BoardClient):
    """Client of the release board (``"device": "sgi-release"``)."""

    expected_device = DEVICE_RELEASE

    def info(self) -> ReleaseInfo:
        """``GET /api/v1/info``; raises :class:`WrongDeviceError` for another board."""
        path = f'{API_PREFIX}/info'
        reply = self._request('GET', 'info')
        self._check_device(reply, path)
        return _decoded(decode_release_info, reply, path)

    def set_magnet(self, on: bool) -> MagnetReply:
        """``POST /api/v1/magnet``: ``False`` releases the intruder, ``True`` holds the next."""
        path = f'{API_PREFIX}/magnet'
        reply = self._request('POST', 'magnet', body={'on': bool(on)})
        return _decoded(decode_magnet_reply, reply, path)


# -- reply checks ------------------------------------------------------------------------------
def _decoded(decode: Callable[[dict[str, Any]], Any], reply: dict[str, Any], path: str) -> Any:
    """``decode(reply)`` (a codec of :mod:`sgi_common.firmware.wire`); a reply that is not
    what the contract says becomes :class:`MalformedReplyError` naming the path."""
    try:
        return decode(reply)
    except WireFormatError as exc:
        raise errors.MalformedReplyError(f'{path}: {exc}', path=path, status=200) from None


def _reason(exc: BaseException) -> str:
    """The innermost cause's class name: refused / reset / remote disconnected."""
    inner: BaseException = exc
    seen = {id(exc)}
    while True:
        reason = getattr(inner, 'reason', None)
        first = inner.args[0] if inner.args else None
        nxt = next((c for c in (reason, first, inner.__cause__, inner.__context__)
                    if isinstance(c, BaseException) and id(c) not in seen), None)
        if nxt is None:
            return type(inner).__name__
        seen.add(id(nxt))
        inner = nxt
