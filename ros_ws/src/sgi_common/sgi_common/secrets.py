"""The boards' bearer tokens: read from a file or an environment variable, never a parameter.

A token given as a ROS parameter value is readable by anyone on the domain (parameter
get/list), sent on ``/parameter_events`` at start-up, visible in ``ps`` (``-p token:=...``)
and can end up in a bag. So a node takes only the PATH of a token file (``token_file``) or
reads an environment variable (:data:`INTRUDER_TOKEN_ENV`, :data:`RELEASE_TOKEN_ENV`,
:data:`SIM_TOKEN_ENV`); the token itself goes no further than the HTTP client.

A token file must be a regular file that only its owner may access (``chmod 600``): one
readable by the group or others is refused, as ssh refuses such a private key. Its content
is the token; surrounding whitespace (the trailing newline of ``echo t > file``) is dropped.
A token is 1 to :data:`MAX_TOKEN_CHARS` visible ASCII characters (it goes into an HTTP
header, where a space or a line break would split it).

No message of this module ever contains a token, only paths and variable names. ROS-free.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
import os
from pathlib import Path
import stat

from sgi_common.errors import SgiError

__all__ = ['INTRUDER_TOKEN_ENV', 'MAX_TOKEN_CHARS', 'RELEASE_TOKEN_ENV', 'SIM_TOKEN_ENV',
           'SecretError', 'check_token', 'load_token', 'read_token_file',
           'refuse_token_parameters']

#: Environment variable with the intruder board's token (bridge_node).
INTRUDER_TOKEN_ENV = 'SGI_INTRUDER_TOKEN'
#: Environment variable with the release board's token (release_node).
RELEASE_TOKEN_ENV = 'SGI_RELEASE_TOKEN'
#: Environment variable with the token of sim_node's emulated boards (http interface).
SIM_TOKEN_ENV = 'SGI_SIM_TOKEN'
#: Longest token accepted, characters (a file larger than this is not a token file).
MAX_TOKEN_CHARS = 4096
#: Permission bits a token file must not have: any access by the group or others.
_FORBIDDEN_MODE = stat.S_IRWXG | stat.S_IRWXO


class SecretError(SgiError, ValueError):
    """A token cannot be read or is not acceptable; the message names the file or the
    variable and the reason, never the token."""


def check_token(token: str, source: str) -> str:
    """Return ``token`` if it is 1..MAX_TOKEN_CHARS visible ASCII characters, else raise
    SecretError naming ``source`` (a path or variable name), not the token."""
    if not token:
        raise SecretError(f'{source}: the token is empty')
    if len(token) > MAX_TOKEN_CHARS:
        raise SecretError(f'{source}: the token is longer than {MAX_TOKEN_CHARS} characters')
    if not all('\x21' <= ch <= '\x7e' for ch in token):
        raise SecretError(f'{source}: the token may hold only visible ASCII characters (no '
                          'spaces, line breaks or control characters inside it)')
    return token


def read_token_file(path: str | os.PathLike[str]) -> str:
    """The token in file ``path``; SecretError if the file is missing, not a regular file,
    accessible by the group or others, or does not hold one token."""
    shown = os.fspath(path)
    try:
        # Open first, then check what was opened (no window for a swap between the two).
        fd = os.open(shown, os.O_RDONLY | getattr(os, 'O_CLOEXEC', 0))
    except OSError as exc:
        raise SecretError(f'token file {shown}: cannot open ({exc.strerror})') from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise SecretError(f'token file {shown}: not a regular file')
        if info.st_mode & _FORBIDDEN_MODE:
            raise SecretError(
                f'token file {shown}: accessible by group or others (mode '
                f'{stat.S_IMODE(info.st_mode):04o}); make it private with chmod 600')
        with os.fdopen(fd, 'rb', closefd=False) as stream:
            data = stream.read(MAX_TOKEN_CHARS + 3)
    except OSError as exc:
        raise SecretError(f'token file {shown}: cannot read ({exc.strerror})') from None
    finally:
        os.close(fd)
    if len(data) > MAX_TOKEN_CHARS + 2:  # + 2: a CRLF line end
        raise SecretError(f'token file {shown}: longer than {MAX_TOKEN_CHARS} characters')
    try:
        text = data.decode('ascii')
    except UnicodeDecodeError:
        raise SecretError(f'token file {shown}: not ASCII text') from None
    return check_token(text.strip(), f'token file {shown}')


def load_token(token_file: str, env_var: str,
               environ: Mapping[str, str] | None = None) -> tuple[str | None, str]:
    """The token and where it came from: ``(token, source)``.

    ``token_file`` (a path; '' for none) wins; otherwise environment variable ``env_var``
    (``environ``, default ``os.environ``) if set and not empty; otherwise ``(None, 'none')``.
    ``source`` names the file or variable, for a log line that shows where the token came
    from without showing it.
    """
    if token_file:
        path = Path(token_file).expanduser()
        return read_token_file(path), f'file {path}'
    env = os.environ if environ is None else environ
    value = env.get(env_var, '')
    if not value:
        return None, 'none'
    return check_token(value.strip(), f'environment variable {env_var}'), f'${env_var}'


def refuse_token_parameters(given: Iterable[str], env_var: str,
                            names: Iterable[str] = ('token',),
                            file_parameter: str = 'token_file') -> None:
    """Raise SecretError if a parameter that would hold a token was given (``-p token:=...``
    or a parameter file): the parameter no longer exists, and the message says what to use
    instead. ``given``: the names of the node's start-up parameter overrides."""
    given = set(given)
    for name in names:
        if name in given:
            raise SecretError(
                f'parameter {name!r} was removed: a token in a parameter is readable by '
                f'anyone on the ROS domain and on the command line. Put the token in a file '
                f'only you can read (chmod 600) and pass {file_parameter}:=PATH, or set the '
                f'environment variable {env_var}')
