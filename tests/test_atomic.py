"""mission.atomic: what an output path from the command line may be, and all-or-nothing writes."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from mission.atomic import (
    HOST_TAG,
    OutputError,
    atomic_open,
    atomic_write_text,
    check_output,
    write_files,
)
from mission.cli import main as mission

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "pasture"


def _names(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir())


def test_symlink_is_written_through(tmp_path: Path) -> None:
    real = tmp_path / "real.json"
    real.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(real.name)
    atomic_write_text(link, "new")
    assert link.is_symlink() and os.readlink(link) == real.name
    assert real.read_text() == "new"
    assert _names(tmp_path) == ["link.json", "real.json"]


def test_dangling_symlink_creates_its_target(tmp_path: Path) -> None:
    (tmp_path / "sub").mkdir()
    link = tmp_path / "link.json"
    link.symlink_to("sub/target.json")
    atomic_write_text(link, "x")
    assert link.is_symlink() and (tmp_path / "sub" / "target.json").read_text() == "x"


@pytest.mark.parametrize("kind", ["fifo", "device", "directory", "symlink to fifo"])
def test_non_regular_target_is_refused_and_left_alone(tmp_path: Path, kind: str) -> None:
    if kind == "device":
        target = Path("/dev/null")
    elif kind == "directory":
        target = tmp_path / "out"
        target.mkdir()
    else:
        fifo = tmp_path / "fifo"
        os.mkfifo(fifo)
        target = fifo
        if kind == "symlink to fifo":
            target = tmp_path / "link"
            target.symlink_to(fifo)
    before = os.lstat(target)
    with pytest.raises(OutputError) as err:
        atomic_write_text(target, "data")
    assert err.value.exit_code == 2
    assert str(target) in str(err.value) and "not a regular file" in str(err.value)
    after = os.lstat(target)
    assert stat.S_IFMT(after.st_mode) == stat.S_IFMT(before.st_mode)
    assert not [n for n in _names(tmp_path) if ".tmp-" in n]


def test_parent_that_is_a_file_is_exit_2_naming_the_path(tmp_path: Path) -> None:
    (tmp_path / "afile").write_text("")
    target = tmp_path / "afile" / "plan.json"
    for call in (lambda: atomic_write_text(target, "x"), lambda: check_output(target)):
        with pytest.raises(OutputError) as err:
            call()
        assert err.value.exit_code == 2
        assert str(target) in str(err.value) and "is a file, not a directory" in str(err.value)


def test_new_file_mode_follows_the_umask(tmp_path: Path) -> None:
    old = os.umask(0o027)
    try:
        atomic_write_text(tmp_path / "a.txt", "x")
        with atomic_open(tmp_path / "b.txt") as fh:
            fh.write("y")
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.stat(tmp_path / "a.txt").st_mode) == 0o640
    assert stat.S_IMODE(os.stat(tmp_path / "b.txt").st_mode) == 0o640


def test_replaced_file_keeps_its_mode(tmp_path: Path) -> None:
    target = tmp_path / "plan.json"
    target.write_text("old")
    target.chmod(0o604)
    atomic_write_text(target, "new")
    assert stat.S_IMODE(os.stat(target).st_mode) == 0o604 and target.read_text() == "new"


def test_batch_writes_nothing_when_one_output_is_bad(tmp_path: Path) -> None:
    a = tmp_path / "a.json"
    a.write_text("old a")
    (tmp_path / "afile").write_text("")
    with pytest.raises(OutputError) as err:
        write_files(
            [(a, "new a"), (tmp_path / "new" / "b.json", b"b"), (tmp_path / "afile" / "c", "c")]
        )
    assert "afile" in str(err.value)
    assert a.read_text() == "old a"
    assert _names(tmp_path) == ["a.json", "afile"]


def test_batch_puts_back_renamed_files_when_a_later_rename_fails(
    tmp_path: Path, monkeypatch
) -> None:
    a, b, c = (tmp_path / n for n in ("a", "b", "c"))
    a.write_text("old a")
    c.write_text("old c")
    real_replace = os.replace
    calls = []

    def replace(src, dst):
        calls.append(Path(dst).name)
        if Path(dst) == c and Path(src).name.startswith(".c.tmp-"):
            raise OSError(28, "No space left on device")
        return real_replace(src, dst)

    monkeypatch.setattr("mission.atomic.os.replace", replace)
    with pytest.raises(OutputError) as err:
        write_files([(a, "new a"), (b, "new b"), (c, "new c")])
    assert str(c) in str(err.value) and "No space left" in str(err.value)
    assert calls[:3] == ["a", "b", "c"]
    assert a.read_text() == "old a" and c.read_text() == "old c" and not b.exists()
    assert _names(tmp_path) == ["a", "c"]


def _no_hard_links(monkeypatch) -> None:
    def link(src, dst, **kw):
        raise PermissionError(1, "Operation not permitted")  # vfat, SMB, protected_hardlinks

    monkeypatch.setattr("mission.atomic.os.link", link)


def _fail_rename_of(monkeypatch, victim: Path, also_restore: bool = False) -> None:
    """os.replace fails for ``victim``'s temp file (and, if asked, for every restore)."""
    real_replace = os.replace

    def replace(src, dst):
        if Path(dst) == victim and Path(src).name.startswith(f".{victim.name}.tmp-"):
            raise OSError(28, "No space left on device")
        if also_restore and Path(dst) != victim and Path(src).name.startswith("."):
            if Path(dst).exists() and Path(dst).read_bytes().startswith(b"new"):
                raise OSError(5, "Input/output error")
        return real_replace(src, dst)

    monkeypatch.setattr("mission.atomic.os.replace", replace)


def test_batch_without_hard_links_still_puts_back_renamed_files(
    tmp_path: Path, monkeypatch
) -> None:
    a, b, c = (tmp_path / n for n in ("a", "b", "c"))
    a.write_text("old a")
    a.chmod(0o640)
    b.write_text("old b")
    c.write_text("old c")
    _no_hard_links(monkeypatch)
    _fail_rename_of(monkeypatch, c)
    with pytest.raises(OutputError) as err:
        write_files([(a, "new a"), (b, "new b"), (c, "new c")])
    assert str(c) in str(err.value) and "No space left" in str(err.value)
    assert (a.read_text(), b.read_text(), c.read_text()) == ("old a", "old b", "old c")
    assert stat.S_IMODE(a.stat().st_mode) == 0o640
    assert _names(tmp_path) == ["a", "b", "c"]
    write_files([(a, "new a"), (b, "new b")])  # and without a failure it just writes
    assert (a.read_text(), b.read_text()) == ("new a", "new b")
    assert _names(tmp_path) == ["a", "b", "c"]


def test_failed_roll_back_names_the_files_left_new(tmp_path: Path, monkeypatch) -> None:
    a, b, c = (tmp_path / n for n in ("a", "b", "c"))
    for f in (a, b, c):
        f.write_text(f"old {f.name}")
    _fail_rename_of(monkeypatch, c, also_restore=True)
    with pytest.raises(OutputError) as err:
        write_files([(a, "new a"), (b, "new b"), (c, "new c")])
    msg = str(err.value)
    assert "No space left" in msg and "NEW content" in msg
    assert f"{a}: Input/output error" in msg and f"{b}: Input/output error" in msg, msg
    assert c.read_text() == "old c"
    kept = sorted(n for n in _names(tmp_path) if n.startswith("."))  # the old bytes are kept
    assert len(kept) == 2 and all(n in msg for n in kept), (kept, msg)


def test_two_outputs_naming_one_file_are_refused(tmp_path: Path) -> None:
    a = tmp_path / "a"
    (tmp_path / "l").symlink_to("a")
    with pytest.raises(OutputError, match="same file"):
        write_files([(a, "1"), (tmp_path / "l", "2")])
    assert not a.exists()


def test_failed_rename_leaves_no_temp_file(tmp_path: Path, monkeypatch) -> None:
    target = tmp_path / "plan.json"
    target.write_text("old")

    def fail(src, dst):
        raise OSError(5, "Input/output error")

    monkeypatch.setattr("mission.atomic.os.replace", fail)
    with pytest.raises(OutputError):
        atomic_write_text(target, "new")
    assert target.read_text() == "old" and _names(tmp_path) == ["plan.json"]


def _dead_pid() -> int:
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    return dead.pid


def _later(monkeypatch, seconds: float) -> None:
    """The sweep's clock, ``seconds`` ahead (file times cannot be set back: ctime)."""
    import time
    from types import SimpleNamespace

    monkeypatch.setattr("mission.atomic.time", SimpleNamespace(time=lambda: time.time() + seconds))


def test_stale_temp_of_a_killed_writer_is_cleaned_on_the_next_write(
    tmp_path: Path, monkeypatch
) -> None:
    dead = _dead_pid()
    stale = tmp_path / f".plan.json.tmp-{HOST_TAG}-{dead}-0123abcd"
    stale.write_text("half a plan")
    live = tmp_path / f".plan.json.tmp-{HOST_TAG}-{os.getppid()}-0123abcd"  # running: kept
    live.write_text("in progress")
    other = tmp_path / f".other.json.tmp-{HOST_TAG}-{dead}-0123abcd"  # another target: kept
    other.write_text("")
    legacy = tmp_path / ".plan.json.a1b2c3d4.tmp"  # earlier versions' mkstemp names
    legacy.write_text("")
    atomic_write_text(tmp_path / "plan.json", "{}")
    assert stale.exists(), "a fresh temp is kept: its PID may be another PID namespace's"
    _later(monkeypatch, 11 * 60)
    atomic_write_text(tmp_path / "plan.json", "{}")
    assert not stale.exists() and live.exists() and other.exists()
    assert legacy.exists()  # maybe still being written: an hour
    _later(monkeypatch, 3601)
    atomic_write_text(tmp_path / "plan.json", "{}")
    assert not legacy.exists() and live.exists()


def test_temp_of_another_host_is_never_judged_by_pid(tmp_path: Path, monkeypatch) -> None:
    """On NFS another machine's live writer has a PID that is dead here."""
    _later(monkeypatch, 86_400)
    tag = "0" * 8 if HOST_TAG != "0" * 8 else "1" * 8
    foreign = tmp_path / f".plan.json.tmp-{tag}-{_dead_pid()}-0123abcd"
    foreign.write_text("another machine writing")
    write_files([(tmp_path / "plan.json", "{}"), (tmp_path / "other", "x")])
    assert foreign.exists()


def test_batch_backup_of_an_old_file_survives_a_sweep(tmp_path: Path, monkeypatch) -> None:
    """A hard-link backup has the old file's mtime; a sweep by a writer that cannot see this
    one's PID (another PID namespace) must still leave it, or the roll-back has nothing."""
    import mission.atomic as atomic

    a, b = tmp_path / "a", tmp_path / "b"
    a.write_text("old a")
    os.utime(a, (0, 0))  # an old file: its backup link has an mtime of 1970
    b.write_text("old b")
    real_replace = os.replace

    def replace(src, dst):
        if Path(dst) == b:
            with monkeypatch.context() as m:  # another writer of `a` sweeps, seeing no PIDs
                m.setattr(atomic, "_alive", lambda pid: False)
                m.setattr(atomic.os, "getpid", lambda: 1)
                atomic._clean_stale(a)
            raise OSError(28, "No space left on device")
        return real_replace(src, dst)

    monkeypatch.setattr("mission.atomic.os.replace", replace)
    with pytest.raises(OutputError):
        write_files([(a, "new a"), (b, "new b")])
    assert a.read_text() == "old a" and b.read_text() == "old b"
    assert _names(tmp_path) == ["a", "b"]


def test_a_killed_write_leaves_only_a_recognisable_temp(tmp_path: Path, monkeypatch) -> None:
    """SIGKILL while the temp file is open: the target is untouched and the next write cleans."""
    target = tmp_path / "plan.json"
    target.write_text("old")
    code = (
        "import os, sys\n"
        "from mission.atomic import atomic_open\n"
        f"with atomic_open({str(target)!r}) as fh:\n"
        "    fh.write('partial'); fh.flush(); print('ready', flush=True); sys.stdin.read()\n"
    )
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parent.parent))
    proc = subprocess.Popen(
        [sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env
    )
    try:
        assert proc.stdout.readline().strip() == b"ready"
    finally:
        proc.kill()
        proc.wait(timeout=10)
    left = [n for n in _names(tmp_path) if n != "plan.json"]
    assert len(left) == 1 and left[0].startswith(f".plan.json.tmp-{HOST_TAG}-{proc.pid}-"), left
    assert target.read_text() == "old"
    _later(monkeypatch, 11 * 60)  # swept once 10 minutes old
    atomic_write_text(target, "new")
    assert _names(tmp_path) == ["plan.json"] and target.read_text() == "new"


def test_plan_cli_refuses_a_bad_plot_path_before_planning_and_keeps_the_plan(
    tmp_path: Path, capsys
) -> None:
    plan = tmp_path / "plan.json"
    plan.write_text("old plan")
    (tmp_path / "afile").write_text("")
    code = mission(
        [
            "plan",
            str(EXAMPLE / "survey.csv"),
            "-o",
            str(plan),
            "--plot",
            str(tmp_path / "afile" / "plan.png"),
            "-q",
        ]
    )
    err = capsys.readouterr().err
    assert code == 2 and "afile" in err and "Traceback" not in err
    assert plan.read_text() == "old plan"


@pytest.mark.parametrize("bad", ["dir", "/dev/null"])
def test_export_cli_output_that_is_not_a_file_is_exit_2(tmp_path: Path, capsys, bad) -> None:
    from test_mavlink_items import make_plan, write_plan

    plan = write_plan(tmp_path, make_plan())
    out = tmp_path / "d" if bad == "dir" else Path(bad)
    if bad == "dir":
        out.mkdir()
    code = mission(["export", "--plan", str(plan), "--format", "geojson", "-o", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and str(out) in err and "not a regular file" in err


def _check_as_non_root(path: Path) -> str:
    """check_output(path) as a user without root's bypass of mode bits; the error text."""
    if os.geteuid() != 0:
        with pytest.raises(OutputError) as err:
            check_output(path)
        return str(err.value)
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: drop to nobody, check, report through the pipe, never return
        code = 1
        try:
            os.close(r)
            os.setgid(65534)
            os.setuid(65534)
            try:
                check_output(path)
                os.write(w, b"accepted")
            except OutputError as exc:
                os.write(w, str(exc).encode())
                code = 0
        finally:
            os._exit(code)
    os.close(w)
    with os.fdopen(r, "rb") as fh:
        text = fh.read().decode()
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0, text
    return text


def test_output_directory_without_write_permission_is_refused_before_the_work() -> None:
    import tempfile

    base = Path(tempfile.mkdtemp(prefix="atomic-ro-"))  # not under root's private tmp_path
    try:
        base.chmod(0o755)
        ro = base / "ro"
        ro.mkdir(mode=0o555)
        ro.chmod(0o555)
        text = _check_as_non_root(ro / "plan.json")
        assert str(ro) in text and "permission denied" in text, text
        text = _check_as_non_root(ro / "new" / "sub" / "plan.png")  # its parents to be created
        assert str(ro) in text and "permission denied" in text, text
    finally:
        (base / "ro").chmod(0o755)
        import shutil

        shutil.rmtree(base)


def test_read_only_file_system_is_refused_for_every_user(tmp_path: Path, monkeypatch, capsys):
    real = os.statvfs

    class ReadOnly:
        def __init__(self, st):
            self.f_flag = st.f_flag | os.ST_RDONLY

    monkeypatch.setattr(
        "mission.atomic.os.statvfs",
        lambda d: ReadOnly(real(d)) if Path(d) == tmp_path / "ro" else real(d),
    )
    (tmp_path / "ro").mkdir()
    with pytest.raises(OutputError, match="read-only file system") as err:
        check_output(tmp_path / "ro" / "plan.json")
    assert err.value.exit_code == 2
    check_output(tmp_path / "plan.json")  # elsewhere: fine
    out = tmp_path / "ro" / "plan.json"
    code = mission(["plan", str(EXAMPLE / "survey.csv"), "-o", str(out), "-q"])
    err_text = capsys.readouterr().err
    assert code == 2 and "read-only file system" in err_text and not out.exists(), err_text
