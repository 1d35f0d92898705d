"""Atomic file output: write a temporary file beside the target, fsync, rename over it.

A failure never clobbers: the target keeps its old bytes until the rename, and the temporary
file is removed on any error. Every output of every command goes through :func:`write_files`
(or its one-file forms), which adds the rules an output path from the command line needs:

* A symlink is written *through*: the temporary file goes beside the link's final target and
  replaces that, so the link stays a link.
* Only a regular file (or nothing) is replaced. A directory, FIFO, socket or device
  (``-o /dev/stdout``) is refused with :class:`OutputError` (exit 2) rather than replaced by a
  regular file.
* A new file gets mode ``0o666 & ~umask`` (the kernel applies the umask to the ``open``); a
  replaced file keeps its mode.
* Several outputs of one command are all-or-nothing: every temporary file is written first,
  and every file about to be replaced is backed up (hard link, else a copy); then all are
  renamed, and if a rename fails, the ones already renamed are put back. Should putting back
  fail too, the error names each output left with its new content.
* :func:`check_output` finds most of this before the work starts, including a directory on a
  read-only file system or without write permission (as ``access(2)`` sees it: not for root).
* Temporary names (and batch backups) are ``.NAME.tmp-HOST-PID-RANDOM``. One left by a killed
  process is removed by a later write of the same target once it is from this host, its PID no
  longer runs, and it is 10 minutes old (see :func:`_clean_stale`).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import secrets
import shutil
import socket
import stat
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from mission.errors import InputError

# Room for the ".tmp-HOST-PID-RANDOM" suffix within the usual 255-byte file-name limit.
_NAME_KEEP = 200

# This host in temporary names: 8 hex digits of a hash of the host name (any characters, any
# length), so a sweep never judges another machine's temp files by PIDs of this one.
HOST_TAG = hashlib.sha256(socket.gethostname().encode("utf-8", "replace")).hexdigest()[:8]

# A killed writer's temp file is removed only once unchanged this long (seconds).
STALE_AFTER_S = 600.0


class OutputError(InputError):
    """An output that cannot be written where asked (exit 2; names the path)."""

    def __init__(self, message: str, path: str | os.PathLike[str]) -> None:
        super().__init__(message, file=os.fspath(path))


@dataclass
class _Pending:
    shown: str  # the path as given, for messages
    target: Path  # where the bytes go: the given path with symlinks resolved
    tmp: Path | None = None
    backup: Path | None = None  # the old file's bytes (hard link or copy) while a batch commits
    existed: bool = False


def write_files(outputs: Sequence[tuple[str | os.PathLike[str], bytes | str]]) -> None:
    """Write every ``(path, content)`` or none: all temporary files first, then the renames.

    ``str`` content is written as UTF-8. Raises :class:`OutputError` naming the path that
    cannot be written; then no target has changed.
    """
    pending: list[_Pending] = []
    seen: dict[Path, str] = {}
    for path, _ in outputs:
        check_output(path)  # every path first: a bad last one must not leave new directories
    try:
        for path, content in outputs:
            p = _resolve(path)
            if p.target in seen:
                raise OutputError(
                    f"names the same file as {seen[p.target]}; give each output its own path",
                    p.shown,
                )
            seen[p.target] = p.shown
            pending.append(p)
            data = content.encode("utf-8") if isinstance(content, str) else bytes(content)
            _write_temp(p, data)
        _commit(pending)
    finally:
        for p in pending:
            _remove(p.tmp)
            _remove(p.backup)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    write_files([(path, text)])


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    write_files([(path, data)])


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike[str], mode: str = "w", **kwargs) -> Iterator[IO]:
    """A file object on a temporary file beside ``path``; renamed over it on a clean exit.

    On an exception the temporary file is removed and ``path`` is left as it was.
    """
    p = _resolve(path)
    try:
        fd = _create_temp(p)
        with os.fdopen(fd, mode, **kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        _commit([p])
    finally:
        _remove(p.tmp)


# --- steps ------------------------------------------------------------------------------------


def check_output(path: str | os.PathLike[str]) -> None:
    """Refuse now an output path that :func:`write_files` would refuse later (nothing is
    created), so a long computation does not end in "cannot write".

    Besides what :func:`_resolve` refuses, the directory that will hold the file (or the
    nearest existing one, where the rest is created) must be writable: a read-only file system
    (for every user) or missing write/search permission. Permission is what ``access(2)``
    says, so it cannot see through root's bypass of mode bits (root is refused only on a
    read-only mount), ACL subtleties or a server that refuses later (NFS, FUSE): those still
    end in a clear "cannot write" after the work, with nothing replaced.
    """
    p = _resolve(path, create_parent=False)
    directory = next((d for d in p.target.parents if d.exists()), None)
    if directory is None or not directory.is_dir():
        return  # _resolve has refused a file in the way; nothing more to say here
    if _read_only(directory):
        raise OutputError(f"cannot write in {directory}: read-only file system", p.shown)
    mode = os.W_OK | os.X_OK
    eff = os.access in os.supports_effective_ids
    if not os.access(directory, mode, effective_ids=eff):
        raise OutputError(f"cannot write in {directory}: permission denied", p.shown)


def _read_only(directory: Path) -> bool:
    try:
        return bool(os.statvfs(directory).f_flag & os.ST_RDONLY)
    except (OSError, AttributeError):
        return False  # no statvfs here: the write will tell


def _resolve(path: str | os.PathLike[str], *, create_parent: bool = True) -> _Pending:
    """Where ``path`` really is, refusing anything an atomic rename must not replace."""
    shown = os.fspath(path)
    if not shown:
        raise OutputError("empty output path", "''")
    target = Path(os.path.realpath(shown))
    try:
        st = os.stat(shown)  # follows symlinks, as an open() would
    except FileNotFoundError:
        st = None  # a new file (or a dangling symlink: it is created at the link's target)
    except NotADirectoryError:
        raise OutputError(_parent_problem(Path(shown)), shown) from None
    except OSError as exc:
        raise OutputError(f"cannot write: {exc.strerror or exc}", shown) from None
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise OutputError(
            f"is {_kind(st.st_mode)}, not a regular file; outputs are written to a temporary "
            "file renamed over the target, so only a regular file can be replaced",
            shown,
        )
    if st is None and not create_parent:
        parent = next((d for d in target.parents if d.exists()), None)
        if parent is not None and not parent.is_dir():
            raise OutputError(_parent_problem(target), shown)
    elif st is None:
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
        except (FileExistsError, NotADirectoryError):
            raise OutputError(_parent_problem(target), shown) from None
        except OSError as exc:
            raise OutputError(
                f"cannot create the directory {target.parent}: {exc.strerror or exc}", shown
            ) from None
    return _Pending(shown=shown, target=target, existed=st is not None)


def _write_temp(p: _Pending, data: bytes) -> None:
    fd = _create_temp(p)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
    except OSError as exc:
        raise OutputError(f"cannot write: {exc.strerror or exc}", p.shown) from None


def _create_temp(p: _Pending) -> int:
    """Create ``.NAME.tmp-PID-RANDOM`` beside the target (after sweeping stale ones)."""
    _clean_stale(p.target)
    mode = 0o666  # the kernel takes the umask (or the directory's default ACL) off this
    existing = None
    if p.existed:
        with contextlib.suppress(OSError):
            existing = stat.S_IMODE(os.stat(p.target).st_mode)
    for _ in range(8):
        tmp = p.target.with_name(_temp_name(p.target.name))
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, mode)
        except FileExistsError:
            continue
        except OSError as exc:
            raise OutputError(
                f"cannot write in {p.target.parent}: {exc.strerror or exc}", p.shown
            ) from None
        p.tmp = tmp
        if existing is not None:
            with contextlib.suppress(OSError):
                os.fchmod(fd, existing)  # a replaced file keeps its mode
        return fd
    raise OutputError(f"cannot create a temporary file in {p.target.parent}", p.shown)


def _commit(pending: list[_Pending]) -> None:
    """Rename every temporary file over its target; on a failure put back the renamed ones.

    For several outputs every replaced file gets a backup *before the first rename* (a hard
    link, or a copy of its bytes where the file system has no hard links: vfat, exFAT, SMB,
    some FUSE, ``protected_hardlinks``), so a failed rename can always be undone. A backup
    that cannot be made fails the write with nothing replaced.
    """
    if len(pending) > 1:
        for p in pending:
            if p.existed:
                _make_backup(p)
    done: list[_Pending] = []
    for p in pending:
        assert p.tmp is not None
        try:
            os.replace(p.tmp, p.target)
        except OSError as exc:
            reason = f"cannot write: {exc.strerror or exc}"
            stuck = _roll_back(done)
            if stuck:
                reason += (
                    "; putting back the outputs already written failed, so these now hold "
                    "the NEW content: " + "; ".join(stuck)
                )
            raise OutputError(reason, p.shown) from None
        p.tmp = None
        done.append(p)
    for parent in {p.target.parent for p in pending}:
        _sync_dir(parent)


def _make_backup(p: _Pending) -> None:
    """A second name for the old bytes of ``p.target``: a hard link, else a copy."""
    for _ in range(8):
        backup = p.target.with_name(_temp_name(p.target.name))
        try:
            os.link(p.target, backup)
        except FileExistsError:
            continue
        except OSError:
            break  # no hard links here: copy the bytes instead
        p.backup = backup
        return
    for _ in range(8):
        backup = p.target.with_name(_temp_name(p.target.name))
        try:
            fd = os.open(backup, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o600)
        except FileExistsError:
            continue
        except OSError as exc:
            raise OutputError(
                f"cannot back up the old file before replacing it: {exc.strerror or exc}",
                p.shown,
            ) from None
        p.backup = backup
        try:
            with os.fdopen(fd, "wb") as out, open(p.target, "rb") as old:
                shutil.copyfileobj(old, out)
                out.flush()
                os.fsync(out.fileno())
            shutil.copystat(p.target, backup)  # the mode too: a rollback restores it
        except OSError as exc:
            raise OutputError(
                f"cannot back up the old file before replacing it: {exc.strerror or exc}",
                p.shown,
            ) from None
        return
    raise OutputError(f"cannot create a backup file in {p.target.parent}", p.shown)


def _roll_back(done: list[_Pending]) -> list[str]:
    """Put back the old file (or remove the new one) of each renamed output, last first.

    Returns a line for each output that could not be put back (it keeps the new content).
    """
    stuck: list[str] = []
    for q in reversed(done):
        try:
            if q.backup is not None:
                os.replace(q.backup, q.target)
                q.backup = None
            elif not q.existed:
                os.unlink(q.target)
        except OSError as exc:
            kept = f" (old content kept in {q.backup})" if q.backup is not None else ""
            stuck.append(f"{q.shown}: {exc.strerror or exc}{kept}")
            q.backup = None  # never remove the only copy of the old bytes
    return stuck


# --- helpers ----------------------------------------------------------------------------------


def _temp_name(name: str) -> str:
    return f".{name[:_NAME_KEEP]}.tmp-{HOST_TAG}-{os.getpid()}-{secrets.token_hex(4)}"


def _clean_stale(target: Path) -> None:
    """Remove temporary files and backups of ``target`` left by a killed writer.

    One is stale only if all three hold: this host wrote it (its tag; on NFS another machine's
    PIDs mean nothing here), its PID no longer runs, and it has not changed for
    :data:`STALE_AFTER_S` (the PID check is blind across PID namespaces that share a host name:
    a container's writer). Earlier versions' ``.NAME.XXXXXXXX.tmp`` go once an hour old.
    """
    pattern = re.compile(
        re.escape(f".{target.name[:_NAME_KEEP]}.tmp-") + r"([0-9a-f]{8})-(\d+)-[0-9a-f]{8}"
    )
    legacy = re.compile(re.escape(f".{target.name}.") + r"[a-z0-9_]{8}\.tmp")
    try:
        entries = list(os.scandir(target.parent))
    except OSError:
        return
    now = time.time()
    for entry in entries:
        m = pattern.fullmatch(entry.name)
        if m is not None:
            pid = int(m.group(2))
            stale = (
                m.group(1) == HOST_TAG
                and pid != os.getpid()
                and not _alive(pid)
                and _older(entry, now, STALE_AFTER_S)
            )
        else:
            stale = legacy.fullmatch(entry.name) is not None and _older(entry, now, 3600.0)
        if stale:
            with contextlib.suppress(OSError):
                if entry.is_file(follow_symlinks=False):
                    os.unlink(entry.path)


def _older(entry: os.DirEntry, now: float, seconds: float) -> bool:
    """Unchanged for ``seconds``: ctime as well as mtime (a hard-link backup or a copy keeps
    the old file's mtime, but linking or creating it sets the ctime)."""
    try:
        st = entry.stat(follow_symlinks=False)
    except OSError:
        return False
    return now - max(st.st_mtime, st.st_ctime) > seconds


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return True  # another user's process (or a PID we cannot ask about): leave it
    return True


def _remove(path: Path | None) -> None:
    if path is not None:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)


def _sync_dir(directory: Path) -> None:
    """Make the renames durable (best effort: not every file system can fsync a directory)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _parent_problem(path: Path) -> str:
    for parent in path.parents:
        if parent.exists() and not parent.is_dir():
            return f"{parent} is a file, not a directory"
    return "a parent of the path is not a directory"


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO (pipe)"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"
