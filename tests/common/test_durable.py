"""sgi_common.durable: atomic replacement with fsync of the file and its directory."""

from __future__ import annotations

import os
import stat

import pytest
from sgi_common import durable
from sgi_common.durable import DurableWriteError, write_atomic


@pytest.fixture
def fsyncs(monkeypatch) -> list[int]:
    """Every os.fsync call (the real one still runs), as the inode each fd refers to."""
    calls: list[int] = []
    real = os.fsync

    def counting(fd: int) -> None:
        calls.append(os.fstat(fd).st_ino)
        real(fd)

    monkeypatch.setattr(os, 'fsync', counting)
    return calls


def test_writes_and_replaces_with_fsync_of_file_and_directory(tmp_path, fsyncs):
    path = tmp_path / 'state.json'
    assert write_atomic(path, '{"a": 1}\n') == path
    assert path.read_text() == '{"a": 1}\n'
    # The new file's inode, then the directory's: both on disk before write_atomic returns.
    assert fsyncs == [path.stat().st_ino, tmp_path.stat().st_ino]
    write_atomic(path, b'{"a": 2}\n', mode=0o600)
    assert path.read_bytes() == b'{"a": 2}\n'
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert sorted(p.name for p in tmp_path.iterdir()) == ['state.json']


def test_a_crash_between_write_and_rename_leaves_the_old_file(tmp_path, monkeypatch):
    path = tmp_path / 'summary.json'
    write_atomic(path, 'old\n')

    def power_cut(*_args: object) -> None:
        raise OSError(5, 'Input/output error')

    monkeypatch.setattr(os, 'replace', power_cut)
    with pytest.raises(DurableWriteError, match='summary.json') as caught:
        write_atomic(path, 'new\n')
    assert isinstance(caught.value, OSError)
    assert path.read_text() == 'old\n'
    assert [p.name for p in tmp_path.iterdir()] == ['summary.json']  # no temporary left


def test_a_failed_fsync_leaves_the_old_file(tmp_path, monkeypatch):
    path = tmp_path / 'metadata.yaml'
    write_atomic(path, 'old\n')
    monkeypatch.setattr(durable, 'fsync', lambda fd: (_ for _ in ()).throw(
        OSError(28, 'No space left on device')))
    with pytest.raises(DurableWriteError, match='No space left'):
        write_atomic(path, 'new\n')
    assert path.read_text() == 'old\n'
    assert [p.name for p in tmp_path.iterdir()] == ['metadata.yaml']


def test_an_interrupt_while_writing_leaves_no_temporary(tmp_path, monkeypatch):
    path = tmp_path / 'x'
    monkeypatch.setattr(os, 'chmod', lambda *a: (_ for _ in ()).throw(KeyboardInterrupt))
    with pytest.raises(KeyboardInterrupt):
        write_atomic(path, 'new')
    assert list(tmp_path.iterdir()) == []


def test_a_missing_directory_is_a_durable_write_error(tmp_path):
    with pytest.raises(DurableWriteError, match='cannot create a temporary file'):
        write_atomic(tmp_path / 'no' / 'such' / 'file', 'x')
