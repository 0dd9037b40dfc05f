"""Where results go: one validated, all-or-nothing way to write an output directory or file.

Every command with ``-o`` uses this module (the conventions are in ``docs/cli.md``):

1. :func:`check_output` validates the target **before any work**: it is not an
   input, not inside an input directory, not above an input or the current
   directory (replacing it would delete them); an existing non-empty
   directory (or an existing file) is replaced only with ``force``, and with
   ``marker`` only if it holds that file (a previous result set of the same
   kind, never an unrelated directory); the nearest existing parent is a
   directory we can create entries in (probed, so that it also holds for
   root and read-only file systems).
2. :func:`output_directory` / :func:`output_file` yield a :class:`Staging`
   whose ``path`` is a temporary directory or file **beside** the target
   (``.NAME.KEY.tmp``, same file system, so the final rename is atomic). The
   writing process holds an exclusive ``flock`` on ``.NAME.KEY.lock`` beside it
   from before the staging exists until after it is gone; the kernel releases
   it when the process dies, however it dies (``kill -9`` included). Before
   staging, the staging of that same target whose lock can be taken — its
   writer is dead — is removed (:func:`remove_stale_staging`); a staging whose
   lock a live writer holds is left alone.
3. On success the staging is renamed into place; a previous result set is
   moved aside first and removed only after the new one is in place, so the
   target is at every moment either the complete old set or the complete new
   one.
4. On failure — any exception, ``KeyboardInterrupt`` included, or the caller
   calling :meth:`Staging.abandon` (e.g. an estimator that did not converge) —
   the staging is removed, parents this call created are removed again, and
   the previous result set is untouched.

Problems are :class:`cevkf.errors.OutputError` (exit code 3) naming the path,
a full disk while the results are written included (``ENOSPC``: the target
and the file being written are named, the previous result set is untouched).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import re
import secrets
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from cevkf.errors import OutputError

PathLike = str | os.PathLike[str]


@dataclass
class Staging:
    """A temporary output beside its target; write into ``path``.

    Attributes
    ----------
    path : Path
        The temporary directory (or file) to write the results into.
    target : Path
        Where the results go once complete.
    abandoned : bool
        Set by :meth:`abandon`: the staging is discarded, the target untouched.
    reason : str
        Why it was abandoned (for messages).
    """

    path: Path
    target: Path
    abandoned: bool = False
    reason: str = ""

    def abandon(self, reason: str = "") -> None:
        """Discard the staged results on exit; the target keeps what it had."""
        self.abandoned = True
        self.reason = reason


def _resolve(p: PathLike) -> Path:
    return Path(p).expanduser().resolve(strict=False)


def _is_within(child: Path, parent: Path) -> bool:
    return child == parent or parent in child.parents


def _nearest_existing(p: Path) -> Path:
    for candidate in (p, *p.parents):
        if candidate.exists():
            return candidate
    return Path(p.anchor or ".")  # pragma: no cover - the root always exists


def _probe_writable(directory: Path, target: Path) -> None:
    """Create and remove a temporary entry: the only test that root and read-only mounts honour."""
    if not directory.is_dir():
        raise OutputError(f"{directory} is not a directory", path=target)
    try:
        probe = tempfile.mkdtemp(prefix=".cevkf-probe.", dir=directory)
    except OSError as exc:
        raise OutputError(
            f"cannot write in {directory} ({exc.strerror or exc})", path=target
        ) from None
    Path(probe).rmdir()


def check_output(
    target: PathLike,
    *,
    directory: bool = True,
    force: bool = False,
    inputs: Iterable[PathLike | None] = (),
    marker: str | None = None,
    what: str = "result set",
) -> Path:
    """Validate an output target before any work is done; return it as a ``Path``.

    Parameters
    ----------
    target : str or path
        The output directory (``directory=True``) or file.
    directory : bool
        Whether the output is a directory of files or a single file.
    force : bool
        Replace an existing non-empty directory or an existing file.
    inputs : iterable of paths
        The command's inputs (shot directory, prior file, ...; ``None`` entries
        are skipped). The target may not be one of them, lie inside an input
        directory, or contain one.
    marker : str, optional
        A file every previous result set of this kind holds (``summary.json``,
        ``shot.json``): a non-empty directory without it is never replaced.
    what : str
        What the output is, for messages ("batch result set", "shot").

    Before judging the target, the staging that writers of it which died left beside
    it is removed (:func:`remove_stale_staging`): the only entries this touches.

    Raises
    ------
    OutputError
        With the target path and what is wrong.
    """
    raw = os.fspath(target)
    if raw == "":
        raise OutputError("empty output path")
    t = Path(raw)
    resolved = _resolve(t)
    for inp in inputs:
        if inp is None:
            continue
        r = _resolve(inp)
        if _is_within(r, resolved):
            raise OutputError(
                f"the output would contain the input {inp}; replacing it would delete the input",
                path=t,
            )
        if Path(inp).is_dir() and _is_within(resolved, r):
            raise OutputError(
                f"is inside the input directory {inp}: results never go into an input "
                "(choose an output outside it)",
                path=t,
            )
    cwd = Path.cwd().resolve()
    if _is_within(cwd, resolved):
        raise OutputError(
            "is the current directory or one of its parents: replacing it is refused", path=t
        )
    # What killed writers of this target left beside it goes first (a previous result set
    # they had set aside comes back, and is then judged like any existing target).
    remove_stale_staging(t, directory=directory)
    if t.exists() or t.is_symlink():
        if directory:
            if not t.is_dir():
                raise OutputError("exists and is not a directory", path=t)
            try:
                non_empty = any(t.iterdir())
            except OSError as exc:
                raise OutputError(f"cannot list it ({exc.strerror or exc})", path=t) from None
            if non_empty:
                if not force:
                    raise OutputError(
                        "directory exists and is not empty (use --force to replace it)", path=t
                    )
                if marker is not None and not (t / marker).is_file():
                    raise OutputError(
                        f"refusing to replace a directory that is not a {what} (it has no "
                        f"{marker})",
                        path=t,
                    )
        else:
            if t.is_dir():
                raise OutputError("is a directory (give a file name)", path=t)
            if not force:
                raise OutputError("file exists (use --force to replace it)", path=t)
    _probe_writable(_nearest_existing(resolved.parent), t)
    return t


def _make_parents(parent: Path, created: list[Path]) -> None:
    """``mkdir -p parent``, appending every directory created to ``created`` (deepest last)."""
    missing = [p for p in (parent, *parent.parents) if not p.exists()]
    for p in reversed(missing):
        p.mkdir()
        created.append(p)


def _remove_created(created: list[Path]) -> None:
    for p in reversed(created):
        with contextlib.suppress(OSError):
            p.rmdir()


def _mode(base: int) -> int:
    umask = os.umask(0)
    os.umask(umask)
    return base & ~umask


# --- staging and its lock ----------------------------------------------------------------------
#
# A writer of TARGET (= DIR/NAME) works with three entries in DIR, all named after one random
# KEY (8 hex digits, the writer's own):
#
#   .NAME.KEY.lock   a file the writer holds an exclusive flock on: created and locked
#                    first, removed last (then the lock let go), so that a staging or
#                    set-aside entry exists only while its lock file does and is held;
#   .NAME.KEY.tmp    the staging (a directory; for a file target .NAME.KEY.tmp.SUFFIX);
#   .NAME.KEY.old    a directory target's previous result set, while it is swapped out.
#
# The kernel releases a flock when the last descriptor of the open file goes away, that is
# when its process ends, however it ends (kill -9, the OOM killer): a lock file whose lock
# can be taken belongs to a writer that is gone, and what bears its KEY is stale. Nothing is
# guessed from process ids or ages.

_KEY = "[a-z0-9_]{8}"  # ours are hex; tempfile's alphabet matches the staging of older cevkfs
LOCK, STAGED, ASIDE = "lock", "tmp", "old"
# flock refused by the file system (some NFS set-ups): the staging is then written unlocked
# and no cleaner there can tell a dead writer from a live one (it leaves everything alone).
_NO_FLOCK = frozenset({errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EINVAL})
# The lock files this process holds: never judged by its own cleaner (where flock is
# emulated with POSIX record locks, as on NFS, a process's second lock on its own file
# would be granted).
_HELD: set[Path] = set()


def _entry_name(name: str, key: str, kind: str, suffix: str = "") -> str:
    return f".{name}.{key}.{kind}{suffix}"


def _same_file(fd: int, path: Path) -> bool:
    """Whether ``path`` still names the file open as ``fd``."""
    try:
        st = path.lstat()
    except FileNotFoundError:
        return False
    own = os.fstat(fd)
    return (st.st_dev, st.st_ino) == (own.st_dev, own.st_ino)


@dataclass
class _Lock:
    """The lock a writer holds on its ``.NAME.KEY.lock`` for as long as it writes."""

    path: Path
    fd: int

    def release(self) -> None:
        """Remove the lock file, then let go of the lock (in that order: a lock file found
        unlocked is always a dead writer's)."""
        with contextlib.suppress(OSError):
            self.path.unlink()
        _HELD.discard(self.path)
        os.close(self.fd)


def _lock_new_key(parent: Path, name: str) -> tuple[str, _Lock]:
    """A fresh KEY with its lock file created in ``parent`` and locked by this process."""
    for _ in range(100):
        key = secrets.token_hex(4)
        path = parent / _entry_name(name, key, LOCK)
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o600)
        except FileExistsError:
            continue
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX)
            except OSError as exc:
                if exc.errno not in _NO_FLOCK:
                    raise
            # Between its creation and the flock a cleaner may have taken the new file for
            # a dead writer's and removed it: then start again with another key.
            if _same_file(fd, path):
                _HELD.add(path)
                return key, _Lock(path, fd)
        except BaseException:  # interrupted while waiting for the lock: leave nothing behind
            if _same_file(fd, path):
                with contextlib.suppress(OSError):
                    path.unlink()
            os.close(fd)
            raise
        os.close(fd)
    raise FileExistsError(  # pragma: no cover - 100 collisions of 32 random bits
        errno.EEXIST, "no free staging name", str(parent / _entry_name(name, "*", LOCK))
    )


def _dead_writer(lock: Path) -> tuple[bool, int | None]:
    """Whether the writer of ``lock`` is gone, and the lock taken in its place (if any).

    No lock file: gone (what bears its key is stale, or was left by a cevkf without
    locks). A lock another process holds, or one that cannot be tried: not gone.
    """
    try:
        fd = os.open(lock, os.O_RDWR | os.O_NOFOLLOW)
    except FileNotFoundError:
        return True, None
    except OSError:  # another user's, a symlink: not ours to judge
        return False, None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:  # BlockingIOError: a live writer holds it; else flock is not supported
        os.close(fd)
        return False, None
    if not _same_file(fd, lock):  # another cleaner removed it meanwhile
        os.close(fd)
        return False, None
    return True, fd


def _remove_entry(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    else:
        path.unlink()


def remove_stale_staging(target: PathLike, *, directory: bool = True) -> list[Path]:
    """Remove what writers of ``target`` that died left beside it; return those entries.

    The staging (``.NAME.KEY.tmp``, a file target's ``.NAME.KEY.tmp.SUFFIX``) and lock
    file of every writer whose lock can be taken (its process is gone: killed with
    ``kill -9``, out of memory, the machine reset), and staging without any lock file
    (left by a cevkf that had none). A previous result set such a writer had set aside
    (``.NAME.KEY.old``) is renamed back to ``target`` when ``target`` is missing (the
    writer died between swapping the old set out and the new one in), and removed
    otherwise. The staging of a writer that is still running (its lock held) is left
    alone, and so is anything not named after ``target``. Failures to remove are
    ignored: the next run tries again.
    """
    t = Path(os.fspath(target))
    parent = _resolve(t).parent
    name = t.name
    if not name:
        return []
    suffix = "" if directory else t.suffix
    pattern = re.compile(rf"\.{re.escape(name)}\.({_KEY})\.({LOCK}|{STAGED}|{ASIDE})(.*)", re.S)
    found: dict[str, list[tuple[str, Path]]] = {}
    try:
        entries = list(os.scandir(parent))
    except OSError:
        return []
    for entry in entries:
        m = pattern.fullmatch(entry.name)
        if m is None:
            continue
        key, kind, rest = m.groups()
        if rest != (suffix if kind == STAGED else ""):
            continue
        # Only the kind of entry this target's writers make.
        if kind == LOCK or (kind == STAGED and not directory):
            ok = entry.is_file(follow_symlinks=False)
        elif kind == STAGED:
            ok = entry.is_dir(follow_symlinks=False)
        else:
            ok = directory and (entry.is_dir(follow_symlinks=False) or entry.is_symlink())
        if ok:
            found.setdefault(key, []).append((kind, Path(entry.path)))
    removed: list[Path] = []
    for key, items in sorted(found.items()):
        lock = parent / _entry_name(name, key, LOCK)
        if lock in _HELD:
            continue
        gone, fd = _dead_writer(lock)
        if not gone:
            continue
        try:
            for kind, path in items:
                if kind == LOCK:
                    continue
                with contextlib.suppress(OSError):
                    final = parent / name
                    if kind == ASIDE and not (final.exists() or final.is_symlink()):
                        path.rename(final)
                    else:
                        _remove_entry(path)
                    removed.append(path)
            if fd is not None and _same_file(fd, lock):
                with contextlib.suppress(OSError):
                    lock.unlink()
                    removed.append(lock)
        finally:
            if fd is not None:
                os.close(fd)
    return removed


_WRITE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EIO})


def _write_error(exc: OSError, target: Path, staging: Path) -> OutputError | None:
    """``exc`` as an :class:`OutputError` naming ``target`` (and the file in it being written)
    when it is a write's failure (a full disk, a quota) in the staging; else None."""
    if exc.errno not in _WRITE_ERRNOS:
        return None
    where = ""
    if exc.filename is not None:
        name = Path(os.fsdecode(exc.filename))
        try:
            rel = _resolve(name).relative_to(_resolve(staging))
        except ValueError:
            return None  # not one of the outputs (an input read in the block)
        where = "" if rel == Path() else f" {rel.as_posix()}"
    return OutputError(
        f"cannot write{where} ({os.strerror(exc.errno)}); nothing was replaced", path=target
    )


@contextlib.contextmanager
def output_directory(
    target: PathLike,
    *,
    force: bool = False,
    inputs: Iterable[PathLike | None] = (),
    marker: str | None = None,
    what: str = "result set",
) -> Iterator[Staging]:
    """Stage a result directory beside ``target`` and swap it into place on success.

    Parameters are those of :func:`check_output`. Yields a :class:`Staging`:
    write the files into ``staging.path``; call ``staging.abandon()`` to
    discard them (the target is then left exactly as it was). While the block
    runs this process holds the staging's lock (see :func:`remove_stale_staging`).

    Raises
    ------
    OutputError
        The target cannot be written, or a write in the block failed for want of
        space (``ENOSPC``, ``EDQUOT``, ...): the message names the target and the
        file; the previous result set is untouched.

    Examples
    --------
    >>> with output_directory(args.output, force=args.force, inputs=[args.shot],
    ...                       marker="summary.json") as out:          # doctest: +SKIP
    ...     write_results(out.path)
    ...     if not converged:
    ...         out.abandon("not converged")
    """
    inputs = list(inputs)
    t = check_output(target, directory=True, force=force, inputs=inputs, marker=marker, what=what)
    parent = _resolve(t).parent
    created: list[Path] = []
    lock: _Lock | None = None
    try:
        _make_parents(parent, created)
        key, lock = _lock_new_key(parent, t.name)
        tmp = parent / _entry_name(t.name, key, STAGED)
        tmp.mkdir(mode=0o700)
    except OSError as exc:
        if lock is not None:
            lock.release()
        _remove_created(created)
        raise OutputError(f"cannot create it ({exc.strerror or exc})", path=t) from None
    staging = Staging(tmp, t)
    try:
        try:
            yield staging
            if staging.abandoned:
                return
            tmp.chmod(_mode(0o777))
            # Checked again at commit: something may have appeared there meanwhile.
            check_output(t, directory=True, force=force, inputs=inputs, marker=marker, what=what)
            _swap_in(tmp, t, parent / _entry_name(t.name, key, ASIDE))
        except OSError as exc:
            error = _write_error(exc, t, tmp)
            if error is None:
                raise
            raise error from exc
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
        lock.release()
        if staging.abandoned or not t.exists():
            _remove_created(created)


def _swap_in(tmp: Path, target: Path, aside: Path) -> None:
    """Rename ``tmp`` to ``target``; an existing ``target`` is moved to ``aside``, then removed."""
    if not (target.exists() or target.is_symlink()):
        tmp.rename(target)
        return
    target.rename(aside)
    try:
        tmp.rename(target)
    except BaseException:
        aside.rename(target)
        raise
    if aside.is_dir() and not aside.is_symlink():
        shutil.rmtree(aside, ignore_errors=True)
    else:
        aside.unlink()


@contextlib.contextmanager
def output_file(
    target: PathLike,
    *,
    force: bool = False,
    inputs: Iterable[PathLike | None] = (),
) -> Iterator[Staging]:
    """Stage one output file beside ``target`` and rename it into place on success.

    Same rules as :func:`output_directory` for a single file (a figure, an
    anchored database): an existing file is replaced only with ``force``, an
    existing directory never; ``staging.path`` is the temporary file to write
    (``.NAME.KEY.tmp.SUFFIX``, locked the same way).
    """
    inputs = list(inputs)
    t = check_output(target, directory=False, force=force, inputs=inputs)
    parent = _resolve(t).parent
    created: list[Path] = []
    lock: _Lock | None = None
    try:
        _make_parents(parent, created)
        key, lock = _lock_new_key(parent, t.name)
        tmp = parent / _entry_name(t.name, key, STAGED, t.suffix)
        os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
    except OSError as exc:
        if lock is not None:
            lock.release()
        _remove_created(created)
        raise OutputError(f"cannot create it ({exc.strerror or exc})", path=t) from None
    staging = Staging(tmp, t)
    try:
        try:
            yield staging
            if staging.abandoned:
                return
            tmp.chmod(_mode(0o666))
            check_output(t, directory=False, force=force, inputs=inputs)
            tmp.replace(t)
        except OSError as exc:
            error = _write_error(exc, t, tmp)
            if error is None:
                raise
            raise error from exc
    finally:
        if tmp.exists():
            tmp.unlink()
        lock.release()
        if staging.abandoned or not t.exists():
            _remove_created(created)
