"""The shared output rules: refuse clobbering, never inside an input, replace only as a whole."""

from __future__ import annotations

import errno
import fcntl
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from cevkf import outputs
from cevkf.errors import OutputError
from cevkf.outputs import check_output, output_directory, output_file, remove_stale_staging


def _tree(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): p.read_text() for p in sorted(root.rglob("*")) if p.is_file()}


def _previous(tmp_path: Path) -> Path:
    prev = tmp_path / "out"
    prev.mkdir()
    (prev / "summary.json").write_text("old summary")
    (prev / "estimates.csv").write_text("old estimates")
    return prev


def test_existing_non_empty_directory_needs_force(tmp_path: Path) -> None:
    prev = _previous(tmp_path)
    with pytest.raises(OutputError, match=r"not empty.*--force"):
        check_output(prev)
    assert check_output(prev, force=True, marker="summary.json") == prev
    (tmp_path / "empty").mkdir()
    assert check_output(tmp_path / "empty") == tmp_path / "empty"
    assert check_output(tmp_path / "new" / "deeper") == tmp_path / "new" / "deeper"


def test_never_inside_an_input_nor_above_one(tmp_path: Path) -> None:
    shot = tmp_path / "shot"
    shot.mkdir()
    (shot / "shot.json").write_text("{}")
    with pytest.raises(OutputError, match="inside the input directory"):
        check_output(shot / "results", inputs=[shot])
    with pytest.raises(OutputError, match="would contain the input"):
        check_output(shot, force=True, inputs=[shot])
    with pytest.raises(OutputError, match="would contain the input"):
        check_output(tmp_path, force=True, inputs=[shot])
    prior = tmp_path / "prior.json"
    prior.write_text("{}")
    with pytest.raises(OutputError, match="would contain the input"):
        check_output(prior, directory=False, force=True, inputs=[prior])
    with pytest.raises(OutputError, match="current directory"):
        check_output(Path.cwd(), force=True)


def test_marker_protects_a_directory_that_is_not_a_result_set(tmp_path: Path) -> None:
    home = tmp_path / "home"
    home.mkdir()
    (home / "thesis.tex").write_text("precious")
    with pytest.raises(OutputError, match=r"not a batch result set.*summary\.json"):
        check_output(home, force=True, marker="summary.json", what="batch result set")
    assert _tree(home) == {"thesis.tex": "precious"}


def test_success_replaces_the_previous_set_as_a_whole(tmp_path: Path) -> None:
    prev = _previous(tmp_path)
    with output_directory(prev, force=True, marker="summary.json") as out:
        assert out.path.parent == prev.parent and out.path != prev
        # Until the block ends the previous set is complete and untouched.
        assert _tree(prev) == {"estimates.csv": "old estimates", "summary.json": "old summary"}
        (out.path / "summary.json").write_text("new summary")
    assert _tree(prev) == {"summary.json": "new summary"}  # no file of the old set survives
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no staging or .old left


@pytest.mark.parametrize("how", ["exception", "interrupt", "abandon"])
def test_failure_leaves_the_previous_set_and_nothing_else(tmp_path: Path, how: str) -> None:
    prev = _previous(tmp_path)
    before = _tree(prev)

    class BoomError(Exception):
        pass

    def run() -> None:
        with output_directory(prev, force=True, marker="summary.json") as out:
            (out.path / "summary.json").write_text("half")
            if how == "exception":
                raise BoomError
            if how == "interrupt":
                raise KeyboardInterrupt
            out.abandon("did not converge")

    if how == "exception":
        with pytest.raises(BoomError):
            run()
    elif how == "interrupt":
        with pytest.raises(KeyboardInterrupt):
            run()
    else:
        run()
    assert _tree(prev) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_failed_first_run_creates_nothing(tmp_path: Path) -> None:
    target = tmp_path / "a" / "b" / "out"
    with output_directory(target) as out:
        (out.path / "x.csv").write_text("x")
        out.abandon()
    assert list(tmp_path.iterdir()) == []  # the parents it made are gone again


def test_output_file_rules(tmp_path: Path) -> None:
    fig = tmp_path / "fig.png"
    with output_file(fig) as out:
        out.path.write_bytes(b"one")
    assert fig.read_bytes() == b"one"
    with pytest.raises(OutputError, match="file exists"):
        check_output(fig, directory=False)
    with output_file(fig, force=True) as out:
        out.path.write_bytes(b"two")
    assert fig.read_bytes() == b"two"
    with pytest.raises(OutputError, match="is a directory"):
        check_output(tmp_path, directory=False, force=True)
    with pytest.raises(RuntimeError), output_file(fig, force=True) as out:
        out.path.write_bytes(b"half")
        raise RuntimeError
    assert fig.read_bytes() == b"two"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig.png"]


def test_unwritable_place_is_an_output_error_naming_it() -> None:
    # /sys refuses new entries even to root (permission bits do not stop root).
    target = Path("/sys/cevkf-test-output")
    try:
        target.mkdir()
    except OSError:
        pass
    else:  # pragma: no cover - a writable /sys: nothing to test here
        target.rmdir()
        pytest.skip("/sys is writable here")
    with pytest.raises(OutputError, match="cannot write in /sys") as info:
        check_output(target)
    assert str(target) in str(info.value)


# --- issue 20: staging a killed writer left is recognised by its lock and removed -------------

WRITER = """
import sys, time
from cevkf.outputs import output_directory, output_file

target, kind = sys.argv[1], sys.argv[2]
if kind == "directory":
    with output_directory(target, force=True, marker="summary.json") as out:
        (out.path / "summary.json").write_text("half written")
        print(out.path, flush=True)
        time.sleep(600)
else:
    with output_file(target, force=True) as out:
        out.path.write_bytes(b"half written")
        print(out.path, flush=True)
        time.sleep(600)
"""

HOLDER = """
import fcntl, os, sys, time
fd = os.open(sys.argv[1], os.O_RDWR)
fcntl.flock(fd, fcntl.LOCK_EX)
print("locked", flush=True)
time.sleep(600)
"""


def _key(staging: Path, name: str) -> str:
    """The KEY of ``.NAME.KEY.tmp[.SUFFIX]``."""
    assert staging.name.startswith(f".{name}.")
    return staging.name[len(name) + 2 :][:8]


def _beside(tmp_path: Path, name: str) -> list[str]:
    return sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(f".{name}."))


def _start(code: str, *args: object) -> tuple[subprocess.Popen[str], str]:
    proc = subprocess.Popen(
        [sys.executable, "-c", code, *map(str, args)], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None
    line = proc.stdout.readline().strip()  # once the writer is mid-write
    assert line, "the writer ended early"
    return proc, line


def _kill_9(proc: subprocess.Popen[str]) -> None:
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL


@pytest.mark.parametrize("kind", ["directory", "file"])
def test_staging_of_a_writer_killed_with_sigkill_is_removed_by_the_next_run(
    tmp_path: Path, kind: str
) -> None:
    if kind == "directory":
        target = _previous(tmp_path)
        before = _tree(target)
    else:
        target = tmp_path / "fig.png"
        target.write_bytes(b"old figure")
    proc, staged = _start(WRITER, target, kind)
    try:
        staging = Path(staged)
        lock = tmp_path / f".{target.name}.{_key(staging, target.name)}.lock"
        assert staging.parent == tmp_path and staging.exists() and lock.is_file()
        # A run on the same target while that writer is alive leaves its staging alone.
        if kind == "directory":
            with output_directory(target, force=True, marker="summary.json") as out:
                (out.path / "summary.json").write_text("new summary")
            assert _tree(target) == {"summary.json": "new summary"}
        else:
            with output_file(target, force=True) as out:
                out.path.write_bytes(b"new figure")
            assert target.read_bytes() == b"new figure"
        assert _beside(tmp_path, target.name) == sorted([staging.name, lock.name])
    finally:
        _kill_9(proc)
    # Dead, it left its staging behind (nothing can run in a process killed with SIGKILL)...
    assert staging.exists() and lock.exists()
    # ... which the next run on that target recognises by its free lock and removes.
    if kind == "directory":
        check_output(target, force=True, marker="summary.json")
        assert _tree(target) == {"summary.json": "new summary"}
        assert before != _tree(target)
    else:
        check_output(target, directory=False, force=True)
        assert target.read_bytes() == b"new figure"
    assert _beside(tmp_path, target.name) == []


def test_a_staging_whose_lock_another_process_holds_is_left_alone(tmp_path: Path) -> None:
    target = _previous(tmp_path)
    staging = tmp_path / ".out.0123abcd.tmp"
    staging.mkdir()
    (staging / "summary.json").write_text("being written")
    lock = tmp_path / ".out.0123abcd.lock"
    lock.write_text("")
    holder, _ = _start(HOLDER, lock)
    try:
        assert remove_stale_staging(target) == []
        with output_directory(target, force=True, marker="summary.json") as out:
            (out.path / "summary.json").write_text("new summary")
        assert _beside(tmp_path, "out") == [".out.0123abcd.lock", ".out.0123abcd.tmp"]
        assert (staging / "summary.json").read_text() == "being written"
    finally:
        _kill_9(holder)
    assert remove_stale_staging(target) == [staging, lock]
    assert _beside(tmp_path, "out") == [] and _tree(target) == {"summary.json": "new summary"}


def test_dead_and_lockless_staging_go_and_nothing_else_does(tmp_path: Path) -> None:
    target = _previous(tmp_path)
    before = _tree(target)
    dead = tmp_path / ".out.0123abcd.tmp"  # its writer is gone: the lock file is free
    (dead / "batch").mkdir(parents=True)
    (dead / "batch" / "estimates.csv").write_text("half")
    (tmp_path / ".out.0123abcd.lock").write_text("")
    (tmp_path / ".out.99999999.lock").write_text("")  # died before its staging existed
    legacy = tmp_path / ".out.k3j_x9zq.tmp"  # an earlier cevkf's, which had no locks
    legacy.mkdir()
    keep = [
        ".outer.0123abcd.tmp",  # another target's
        ".out.0123abcd.tmp.png",  # a file target's staging, not this directory's
        ".out.0123abc.tmp",  # not a staging name
        ".out.0123abcd.tmp.d",
        "notes.txt",
    ]
    for name in keep:
        (tmp_path / name).mkdir()
    removed = remove_stale_staging(target)
    assert sorted(p.name for p in removed) == sorted(
        [".out.0123abcd.tmp", ".out.0123abcd.lock", ".out.99999999.lock", ".out.k3j_x9zq.tmp"]
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["out", *keep])
    assert _tree(target) == before


def test_a_previous_set_a_killed_writer_had_set_aside_comes_back(tmp_path: Path) -> None:
    # Killed between moving the old set aside and renaming the new one in: the target is
    # missing, the old set is beside it; the next run puts it back before judging the target.
    prev = _previous(tmp_path)
    before = _tree(prev)
    prev.rename(tmp_path / ".out.0123abcd.old")
    (tmp_path / ".out.0123abcd.tmp").mkdir()
    (tmp_path / ".out.0123abcd.lock").write_text("")
    with pytest.raises(OutputError, match="not empty"):
        check_output(prev)  # it is back, so it needs --force like any previous set
    assert _tree(prev) == before and _beside(tmp_path, "out") == []
    # Killed after the new set was in place: the set-aside old one is removed.
    (tmp_path / ".out.4567cdef.old").mkdir()
    (tmp_path / ".out.4567cdef.old" / "summary.json").write_text("older")
    assert check_output(prev, force=True, marker="summary.json") == prev
    assert _tree(prev) == before and _beside(tmp_path, "out") == []


def test_the_lock_is_held_for_the_whole_write_and_gone_after(tmp_path: Path) -> None:
    target = tmp_path / "out"
    with output_directory(target) as out:
        lock = tmp_path / f".out.{_key(out.path, 'out')}.lock"
        fd = os.open(lock, os.O_RDWR)
        try:
            with pytest.raises(BlockingIOError):
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        finally:
            os.close(fd)
        assert remove_stale_staging(target) == []  # its own staging, never judged stale
        (out.path / "summary.json").write_text("x")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_a_lock_file_removed_before_it_was_locked_is_made_anew(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # A cleaner may take a just-created lock file for a dead writer's and remove it before
    # its writer locks it: the writer must notice and lock another, never write unlocked.
    real = fcntl.flock
    removed: list[str] = []

    def flock(fd: int, op: int) -> None:
        if op == fcntl.LOCK_EX and not removed:
            path = Path(f"/proc/self/fd/{fd}").readlink()
            path.unlink()
            removed.append(str(path))
        real(fd, op)

    monkeypatch.setattr(outputs.fcntl, "flock", flock)
    with output_directory(tmp_path / "out") as out:
        lock = tmp_path / f".out.{_key(out.path, 'out')}.lock"
        assert removed and str(lock) != removed[0] and lock.is_file()
        (out.path / "summary.json").write_text("x")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


# --- issue 20: a full disk names the output, and the previous one is intact -----------------


def _full(*_: object, **__: object) -> None:
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def test_a_full_disk_is_an_output_error_naming_the_target(tmp_path: Path) -> None:
    prev = _previous(tmp_path)
    before = _tree(prev)
    with (
        pytest.raises(OutputError, match="No space left on device") as info,
        output_directory(prev, force=True, marker="summary.json") as out,
    ):
        (out.path / "summary.json").write_text("new")
        _full()  # what write() raises: no file named
    assert str(prev) in str(info.value) and "nothing was replaced" in str(info.value)
    assert _tree(prev) == before and sorted(p.name for p in tmp_path.iterdir()) == ["out"]


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="no /dev/full")
def test_a_full_disk_names_the_file_being_written(tmp_path: Path) -> None:
    from cevkf.tables import atomic_path

    prev = _previous(tmp_path)
    before = _tree(prev)
    with (
        pytest.raises(OutputError) as info,
        output_directory(prev, force=True, marker="summary.json") as out,
    ):
        (out.path / "batch").mkdir()
        with atomic_path(out.path / "batch" / "estimates.csv"), Path("/dev/full").open("w") as fh:
            fh.write("x" * 100_000)  # the kernel's own ENOSPC
    msg = str(info.value)
    assert msg.startswith(f"{prev}: cannot write batch/estimates.csv (No space left on device)")
    assert _tree(prev) == before and sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    fig = tmp_path / "fig.png"
    fig.write_bytes(b"old")
    with pytest.raises(OutputError, match=r"fig\.png: cannot write"), output_file(fig, force=True):
        _full()
    assert fig.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig.png", "out"]


def test_an_input_error_in_the_block_is_not_called_an_output_error(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError) as info, output_directory(tmp_path / "out"):
        (tmp_path / "missing-input.csv").read_text()
    assert not isinstance(info.value, OutputError)
    assert list(tmp_path.iterdir()) == []
