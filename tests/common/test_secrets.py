"""sgi_common.secrets: a token from a private file or an environment variable, never shown."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from sgi_common.errors import SgiError
from sgi_common.secrets import (
    INTRUDER_TOKEN_ENV,
    MAX_TOKEN_CHARS,
    SecretError,
    check_token,
    load_token,
    read_token_file,
    refuse_token_parameters,
)

TOKEN = 'Zq7-secret-token-never-shown'


def _write(path: Path, data: bytes | str, mode: int = 0o600) -> Path:
    path.write_bytes(data.encode() if isinstance(data, str) else data)
    os.chmod(path, mode)
    return path


def test_a_private_file_gives_its_token_without_the_line_end(tmp_path):
    assert read_token_file(_write(tmp_path / 't', TOKEN + '\n')) == TOKEN
    assert read_token_file(_write(tmp_path / 'crlf', f'  {TOKEN}\r\n', 0o400)) == TOKEN


@pytest.mark.parametrize('mode', [0o640, 0o604, 0o660, 0o644, 0o606, 0o610])
def test_a_file_the_group_or_others_can_access_is_refused(tmp_path, mode):
    path = _write(tmp_path / 'shared.token', TOKEN, mode)
    with pytest.raises(SecretError, match='chmod 600') as caught:
        read_token_file(path)
    assert str(path) in str(caught.value) and f'{mode:04o}' in str(caught.value)
    assert TOKEN not in str(caught.value)


@pytest.mark.parametrize('content, needle', [
    ('', 'empty'), ('\n\n', 'empty'), ('two words', 'visible ASCII'),
    ('line\nbreak', 'visible ASCII'), (b'\xff\xfe', 'ASCII'), ('t' * (MAX_TOKEN_CHARS + 10),
                                                               'longer')])
def test_a_file_that_does_not_hold_one_token_is_refused(tmp_path, content, needle):
    path = _write(tmp_path / 'bad.token', content)
    with pytest.raises(SecretError, match=needle) as caught:
        read_token_file(path)
    assert str(path) in str(caught.value)


def test_missing_file_and_directory_are_refused_with_the_path(tmp_path):
    with pytest.raises(SecretError, match='cannot open') as caught:
        read_token_file(tmp_path / 'nope')
    assert 'nope' in str(caught.value)
    private_dir = tmp_path / 'dir'
    private_dir.mkdir(mode=0o700)
    with pytest.raises(SecretError, match='not a regular file'):
        read_token_file(private_dir)


def test_a_symlink_is_judged_by_the_file_it_points_to(tmp_path):
    target = _write(tmp_path / 'target', TOKEN, 0o644)
    link = tmp_path / 'link'
    link.symlink_to(target)
    with pytest.raises(SecretError, match='chmod 600'):
        read_token_file(link)
    os.chmod(target, 0o600)
    assert read_token_file(link) == TOKEN


def test_load_token_file_wins_then_environment_then_none(tmp_path):
    path = _write(tmp_path / 't', 'from-file')
    env = {INTRUDER_TOKEN_ENV: 'from-env'}
    assert load_token(str(path), INTRUDER_TOKEN_ENV, env) == ('from-file', f'file {path}')
    assert load_token('', INTRUDER_TOKEN_ENV, env) == ('from-env', f'${INTRUDER_TOKEN_ENV}')
    assert load_token('', INTRUDER_TOKEN_ENV, {}) == (None, 'none')
    assert load_token('', INTRUDER_TOKEN_ENV, {INTRUDER_TOKEN_ENV: ''}) == (None, 'none')
    with pytest.raises(SecretError, match=INTRUDER_TOKEN_ENV) as caught:
        load_token('', INTRUDER_TOKEN_ENV, {INTRUDER_TOKEN_ENV: 'has a space'})
    assert 'has a space' not in str(caught.value)


def test_a_token_parameter_is_refused_with_what_to_do_instead():
    refuse_token_parameters({'device_url', 'token_file'}, INTRUDER_TOKEN_ENV)  # fine
    with pytest.raises(SecretError) as caught:
        refuse_token_parameters({'device_url', 'token'}, INTRUDER_TOKEN_ENV)
    text = str(caught.value)
    assert "'token' was removed" in text and 'token_file:=PATH' in text
    assert INTRUDER_TOKEN_ENV in text and 'chmod 600' in text
    with pytest.raises(SecretError, match='http.token_file'):
        refuse_token_parameters(['http.token'], 'SGI_SIM_TOKEN', names=('http.token',),
                                file_parameter='http.token_file')


def test_errors_are_sgi_errors_and_value_errors():
    with pytest.raises(SgiError):
        check_token('', 'somewhere')
    assert issubclass(SecretError, ValueError)
    assert check_token(TOKEN, 'x') == TOKEN
