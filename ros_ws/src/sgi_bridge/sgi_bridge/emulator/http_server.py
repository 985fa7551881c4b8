"""A small JSON-over-HTTP/1.1 server shaped like the ESP32 firmware's.

Keep-alive, at most ``max_connections`` connections served at once (the firmware serves
4), bearer-token check in constant time, 404/405 as the contract says, and the transport
faults of :class:`~sgi_bridge.emulator.faults.TransportFaults` injected per request.
Listens on 127.0.0.1, port 0 (any free port) unless told otherwise.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
import hmac
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
import json
import logging
import socket
import threading
import time
from urllib.parse import parse_qs, urlsplit

import numpy as np

from sgi_bridge.emulator.faults import TransportFaults
from sgi_bridge.errors import ConfigValueError

_log = logging.getLogger(__name__)
MAX_REQUEST_BODY_BYTES = 64 * 1024


@dataclass(frozen=True, slots=True)
class Request:
    """What a route sees: the query (last value of each key) and the raw body."""

    method: str
    path: str
    query: Mapping[str, str]
    body: bytes


@dataclass(frozen=True, slots=True)
class Reply:
    status: int
    body: dict


Route = Callable[[Request], Reply]


def error_reply(status: int, text: str, **extra: object) -> Reply:
    """``{"ok": false, "error": text, ...}`` with ``status``."""
    return Reply(status, {'ok': False, 'error': text, **extra})


def parse_json_object(request: Request) -> dict | Reply:
    """The request body as a JSON object, or the 400 reply to send."""
    try:
        value = json.loads(request.body or b'')
    except (ValueError, RecursionError):
        # ValueError covers JSONDecodeError, bad UTF-8 and an integer past Python's digit
        # limit; RecursionError deep nesting: a 400 as the firmware answers, not a crash.
        return error_reply(400, 'malformed JSON')
    if not isinstance(value, dict):
        return error_reply(400, 'body must be a JSON object')
    return value


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    block_on_close = False
    allow_reuse_address = True

    def __init__(self, address: tuple[str, int], handler: type, owner: JsonHttpServer) -> None:
        self.owner = owner
        super().__init__(address, handler)

    def process_request_thread(self, request: socket.socket, client_address: object) -> None:
        owner = self.owner
        # Like the firmware (esp_http_server with LRU purge): only max_connections are
        # served; a new one closes the least recently used IDLE keep-alive connection, or
        # waits for a slot (the TCP backlog) and is closed if none frees up in time.
        if not owner.slots.acquire(blocking=False):
            owner.purge_idle_connection()
            if not owner.slots.acquire(timeout=owner.slot_wait_s):
                owner.count('connection_refused_busy')
                self.shutdown_request(request)
                return
        with owner.lock:
            owner.open_sockets.add(request)
        try:
            super().process_request_thread(request, client_address)
        finally:
            with owner.lock:
                owner.open_sockets.discard(request)
                owner.idle_since.pop(request, None)
            owner.slots.release()


class _Handler(BaseHTTPRequestHandler):
    protocol_version = 'HTTP/1.1'
    server_version = 'sgi-esp32-emulator'
    sys_version = ''
    # Headers and body go out in two writes: without TCP_NODELAY, Nagle + the client's
    # delayed ACK hold every keep-alive reply back ~40 ms on loopback.
    disable_nagle_algorithm = True
    server: _Server

    def setup(self) -> None:
        self.timeout = self.server.owner.idle_timeout_s
        super().setup()

    def handle_one_request(self) -> None:
        owner = self.server.owner
        with owner.lock:
            owner.idle_since[self.connection] = time.monotonic()
        super().handle_one_request()

    def log_message(self, format: str, *args: object) -> None:  # noqa: A002 - base signature
        _log.debug('%s %s', self.address_string(), format % args)

    def send_error(self, code: int, message: str | None = None,
                   explain: str | None = None) -> None:
        """Errors raised by http.server itself (bad request line, unknown method) in the
        contract's form: JSON ``{"ok": false, "error": ...}``; an unknown method is 405."""
        if code == HTTPStatus.NOT_IMPLEMENTED:
            code = HTTPStatus.METHOD_NOT_ALLOWED
            message = f'method {getattr(self, "command", "?")} not allowed'
        text = message or HTTPStatus(code).phrase
        payload = json.dumps({'ok': False, 'error': text}).encode()
        self.send_response(code, HTTPStatus(code).phrase)
        self.send_header('Content-Type', 'application/json')
        self.send_header('Content-Length', str(len(payload)))
        self.send_header('Connection', 'close')
        self.end_headers()
        if getattr(self, 'command', None) != 'HEAD':
            self.wfile.write(payload)
        self.close_connection = True

    def do_HEAD(self) -> None:  # noqa: N802 - http.server naming
        self.send_error(HTTPStatus.METHOD_NOT_ALLOWED, 'HEAD not allowed')

    def do_GET(self) -> None:  # noqa: N802 - http.server naming
        self._dispatch('GET')

    def do_POST(self) -> None:  # noqa: N802
        self._dispatch('POST')

    def do_PUT(self) -> None:  # noqa: N802
        self._dispatch('PUT')

    def do_DELETE(self) -> None:  # noqa: N802
        self._dispatch('DELETE')

    def do_PATCH(self) -> None:  # noqa: N802
        self._dispatch('PATCH')

    def _dispatch(self, method: str) -> None:
        owner = self.server.owner
        with owner.lock:
            owner.idle_since.pop(self.connection, None)
        faults = owner.faults
        parts = urlsplit(self.path)
        length_text = self.headers.get('Content-Length', '0')
        length = int(length_text) if length_text.isdigit() else -1
        if length < 0 or length > MAX_REQUEST_BODY_BYTES:
            self._send(error_reply(400, f'bad Content-Length {length_text!r}'), close=True)
            return
        body = self.rfile.read(length) if length else b''
        owner.count('requests')
        rng = owner.rng
        with owner.rng_lock:
            drop = rng.random() < faults.drop_probability
            fail = rng.random() < faults.error_probability
            malformed = rng.random() < faults.malformed_json_probability
            truncated = rng.random() < faults.truncated_body_probability
            oversized = rng.random() < faults.oversized_body_probability
            delay_s = faults.delay_s(rng)
            split = rng.random()
        if drop:
            owner.count('dropped')
            self.close_connection = True
            return
        if delay_s > 0.0:
            time.sleep(delay_s * split)  # emulated network/firmware latency, by design
        reply = self._route(method, parts.path, parts.query, body, fail)
        if delay_s > 0.0:
            time.sleep(delay_s * (1.0 - split))
        if malformed:
            owner.count('malformed')
            self._send_bytes(reply.status, b'{"ok": true, "samples": [[1, 2, ', close=False)
        elif truncated:
            owner.count('truncated')
            payload = json.dumps(reply.body).encode()
            self._send_bytes(reply.status, payload, close=True, send_only=len(payload) // 2)
        elif oversized:
            owner.count('oversized')
            self._send_oversized(reply, faults.oversized_body_bytes)
        else:
            self._send(reply)

    def _route(self, method: str, path: str, query_text: str, body: bytes,
               fail: bool) -> Reply:
        owner = self.server.owner
        if owner.token is not None:
            given = self.headers.get('Authorization', '')
            expected = f'Bearer {owner.token}'
            if not hmac.compare_digest(given.encode(), expected.encode()):
                return error_reply(401, 'missing or wrong token')
        methods = owner.routes.get(path)
        if methods is None:
            return error_reply(404, f'unknown path {path}')
        route = methods.get(method)
        if route is None:
            return error_reply(405, f'{method} not allowed on {path}; use '
                               f'{", ".join(sorted(methods))}')
        if fail:
            owner.count('errors_injected')
            if path in owner.imu_paths:
                return error_reply(503, 'IMU not answering')
            return error_reply(500, 'internal error')
        query = {key: values[-1] for key, values in
                 parse_qs(query_text, keep_blank_values=True).items()}
        return route(Request(method, path, query, body))

    def _send(self, reply: Reply, close: bool = False) -> None:
        payload = json.dumps(reply.body).encode()
        self._send_bytes(reply.status, payload, close=close)

    def _send_bytes(self, status: int, payload: bytes, close: bool,
                    send_only: int | None = None) -> None:
        try:
            self.send_response(status)
            self.send_header('Content-Type', 'application/json')
            self.send_header('Content-Length', str(len(payload)))
            if close:
                self.send_header('Connection', 'close')
            self.end_headers()
            self.wfile.write(payload if send_only is None else payload[:send_only])
            self.wfile.flush()
        except OSError:
            # The client went away (timed out) before the reply: nothing to tell it.
            self.server.owner.count('client_gone')
            self.close_connection = True
            return
        if close:
            self.close_connection = True

    def _send_oversized(self, reply: Reply, size: int) -> None:
        head = json.dumps({**reply.body, 'padding': ''}).encode()
        # Valid JSON of about ``size`` bytes: the padding string is filled in before the
        # closing quote. No Content-Length: the body ends when the connection closes.
        prefix, suffix = head[:-2], head[-2:]
        try:
            self.send_response(reply.status)
            self.send_header('Content-Type', 'application/json')
            self.send_header('Connection', 'close')
            self.end_headers()
            self.wfile.write(prefix)
            chunk = b'x' * 65536
            for _ in range(max(size // len(chunk), 1)):
                self.wfile.write(chunk)
            self.wfile.write(suffix)
        except OSError:
            self.server.owner.count('client_gone')
        self.close_connection = True


class JsonHttpServer:
    """Serves ``routes`` (path -> method -> callable) on ``host:port`` in a thread."""

    def __init__(self, routes: Mapping[str, Mapping[str, Route]], *, host: str = '127.0.0.1',
                 port: int = 0, token: str | None = None,
                 faults: TransportFaults | None = None, rng: np.random.Generator | None = None,
                 imu_paths: frozenset[str] = frozenset(), max_connections: int = 4,
                 idle_timeout_s: float = 2.0, slot_wait_s: float = 2.0,
                 name: str = 'esp32-emulator') -> None:
        if max_connections < 1:
            raise ConfigValueError('max_connections', max_connections, 'must be >= 1')
        if token is not None and not token:
            raise ConfigValueError('token', '<empty>', 'use None for no token')
        self.routes = routes
        self.host = host
        self.requested_port = port
        self.token = token
        self.faults = faults if faults is not None else TransportFaults()
        self.rng = rng if rng is not None else np.random.default_rng()
        self.rng_lock = threading.Lock()
        self.imu_paths = imu_paths
        self.slots = threading.BoundedSemaphore(max_connections)
        self.idle_timeout_s = idle_timeout_s
        self.slot_wait_s = slot_wait_s
        self.name = name
        self.lock = threading.Lock()
        self.open_sockets: set[socket.socket] = set()
        #: Connections waiting for their next request, with the time they became idle.
        self.idle_since: dict[socket.socket, float] = {}
        self.counters: dict[str, int] = {}
        self._server: _Server | None = None
        self._thread: threading.Thread | None = None
        self._last_port = 0

    def __repr__(self) -> str:
        return f'JsonHttpServer({self.name}, {self.url if self._server else "stopped"})'

    def count(self, key: str) -> None:
        with self.lock:
            self.counters[key] = self.counters.get(key, 0) + 1

    def purge_idle_connection(self) -> bool:
        """Close the connection idle the longest (frees its slot); False if none is idle."""
        with self.lock:
            if not self.idle_since:
                return False
            oldest = min(self.idle_since, key=self.idle_since.__getitem__)
            del self.idle_since[oldest]
        try:
            oldest.shutdown(socket.SHUT_RDWR)
        except OSError:
            self.count('close_failed')
        self.count('connections_purged')
        return True

    @property
    def port(self) -> int:
        """The bound port (after a stop: the port it had, which a restart binds again)."""
        if self._server is None:
            if not self._last_port:
                raise ConfigValueError('port', None, f'{self.name} was never started')
            return self._last_port
        return int(self._server.server_address[1])

    @property
    def url(self) -> str:
        return f'http://{self.host}:{self.port}'

    @property
    def running(self) -> bool:
        return self._server is not None

    def start(self) -> None:
        if self._server is not None:
            return
        # A restart (after stop) binds the same port again, so clients find it where it was.
        port = self.requested_port or self._last_port
        self._server = _Server((self.host, port), _Handler, self)
        self._last_port = int(self._server.server_address[1])
        self._thread = threading.Thread(target=self._server.serve_forever,
                                        kwargs={'poll_interval': 0.05},
                                        name=f'{self.name}-http', daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop accepting, close every open connection, free the port."""
        server, self._server = self._server, None
        if server is None:
            return
        server.shutdown()
        server.server_close()
        with self.lock:
            sockets = list(self.open_sockets)
        for sock in sockets:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                self.count('close_failed')
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
