"""Returns run directories that are written whole or say how they ended (issue 14).

A run never writes into its ``--out`` directly. :class:`RunDir` takes a lock beside it
(``OUT.lock``, ``fcntl.flock``: a second writer of the same ``--out`` is refused, naming the
process that holds it), refuses an ``--out`` that holds a previous run unless ``overwrite``,
and hands out a fresh temporary directory beside it (``OUT.partial-PID``, on the same file
system). :meth:`RunDir.commit` writes ``manifest.json`` last (every file with its size and
sha256, and the run's id) and renames the directory into place, replacing the old one whole
with ``overwrite``; :meth:`RunDir.discard` removes it (a run refused before its first row
leaves nothing). Only a process killed outright (SIGKILL, power loss) leaves
``OUT.partial-PID`` behind, never a half-written ``OUT``.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import shutil
import uuid
from pathlib import Path
from typing import Any, Literal, Self

from bws_mj import __version__
from bws_mj.errors import BwsError

#: The file that lists a run directory's files; written last, before the rename.
MANIFEST = "manifest.json"
#: Files that mark a directory as a bws output (a run or a study's report), which
#: ``--overwrite`` may replace; any other non-empty directory is never removed.
OUTPUT_MARKERS = ("manifest.json", "metrics.json", "summary.json", "report.json", "safety.json",
                  "adaptation.json", "stability.json", "identify.json", "rope.json",
                  "controllers.json", "design.json")
#: Errors that mean "no room": no space left, a file-size limit (RLIMIT_FSIZE), a quota.
DISK_FULL_ERRNOS = frozenset({errno.ENOSPC, errno.EFBIG, errno.EDQUOT})


class DiskFullError(BwsError):
    """The disk (or a file-size limit, or a quota) had no room for a run's files."""

    exit_code = 4


def is_disk_full(exc: BaseException) -> bool:
    """Whether ``exc`` (or an exception it was raised from) is a write that found no room."""
    return disk_full_errno(exc) is not None


def disk_full_errno(exc: BaseException) -> OSError | None:
    """Returns the OSError of ``exc``'s chain that found no room, or None."""
    seen = 0
    while exc is not None and seen < 10:
        if isinstance(exc, OSError) and exc.errno in DISK_FULL_ERRNOS:
            return exc
        exc = exc.__cause__ or exc.__context__  # type: ignore[assignment]
        seen += 1
    return None


def new_run_id(material: str, *, deterministic: bool) -> str:
    """Returns a run's id: 32 hex digits, random, or (``deterministic``) a hash of
    ``material`` (the command line and set-up), so that a rerun gives the same bytes."""
    if deterministic:
        return hashlib.sha256(("bws-run\0" + material).encode()).hexdigest()[:32]
    return uuid.uuid4().hex


def check_out(out: Path, *, overwrite: bool, option: str = "--out") -> Path:
    """Returns ``out`` after checking that a run may be written there: not a file, and new,
    empty or (``overwrite``) a bws output (one of :data:`OUTPUT_MARKERS`) to replace whole;
    errors exit 2."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise BwsError(f"{option} {str(out)!r} exists and is not a directory")
    if out.is_dir():
        try:
            held = sorted(p.name for p in out.iterdir())
        except OSError as exc:
            raise BwsError(f"cannot read {option} directory {str(out)!r}: {exc.strerror}") from None
        if held and overwrite and not any(m in held for m in OUTPUT_MARKERS):
            raise BwsError(f"--overwrite: {option} {str(out)!r} does not hold a bws run (none of "
                           f"{', '.join(OUTPUT_MARKERS)}); not removed; valid: a new or empty "
                           "directory")
        if held and not overwrite:
            shown = ", ".join(held[:4]) + (", ..." if len(held) > 4 else "")
            raise BwsError(
                f"{option} {str(out)!r} is not empty (holds {shown}): a previous run; valid: a new "
                "or empty directory, or pass --overwrite to replace it whole"
            )
    return out


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
        os.fsync(fh.fileno())  # on disk before the rename makes it the run's
    return h.hexdigest()


def manifest(folder: Path, *, run_id: str, ended: str) -> dict[str, Any]:
    """Returns the manifest of ``folder``'s files (names sorted; the manifest itself left
    out): the run's id, how it ended, when it was written (``created_utc``: fixed under
    --deterministic / SOURCE_DATE_EPOCH), and each file's size [bytes] and sha256."""
    # Here, not at the top: it loads numpy, which importing this module does not.
    from bws_mj.mcap.provenance import now_utc

    files = []
    for p in sorted(folder.rglob("*")):
        if p.is_file() and p.name != MANIFEST:
            files.append({"name": p.relative_to(folder).as_posix(), "size_bytes": p.stat().st_size,
                          "sha256": _sha256(p)})
    return {"run_id": run_id, "ended": ended, "created_utc": now_utc(),
            "bws_mj_version": __version__, "files": files}


def verify_manifest(folder: Path) -> list[str]:
    """Returns what is wrong with ``folder`` against its manifest.json (empty: every file is
    listed, with its size and hash, and no other file is there)."""
    folder = Path(folder)
    try:
        m = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        return [f"no readable {MANIFEST}: {exc}"]
    problems = []
    listed = {f["name"]: f for f in m.get("files", [])}
    present = {p.relative_to(folder).as_posix() for p in folder.rglob("*")
               if p.is_file() and p.name != MANIFEST}
    for name in sorted(present - set(listed)):
        problems.append(f"{name}: not in the manifest")
    for name, f in sorted(listed.items()):
        p = folder / name
        if not p.is_file():
            problems.append(f"{name}: listed but missing")
        elif p.stat().st_size != f["size_bytes"] or _sha256(p) != f["sha256"]:
            problems.append(f"{name}: size or sha256 differs from the manifest")
    return problems


class _Lock:
    """An exclusive ``flock`` on ``path`` (created; removed on release), holding this pid."""

    def __init__(self, path: Path, what: str):
        self.path = path
        self.what = what
        self.fd: int | None = None

    def acquire(self) -> None:
        # Here, not at the top: fcntl: POSIX only.
        import fcntl

        for _ in range(20):
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise BwsError(f"cannot create the lock {str(self.path)!r} of {self.what}: "
                               f"{exc.strerror}") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
                os.close(fd)
                raise BwsError(
                    f"another process (pid {holder}) is writing {self.what} (it holds "
                    f"{str(self.path)!r}); valid: wait for it to end, or choose another --out"
                ) from None
            try:  # the holder before us may have removed the file between our open and lock
                same = os.path.samestat(os.fstat(fd), os.stat(self.path))
            except FileNotFoundError:
                same = False
            if not same:
                os.close(fd)
                continue
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            self.fd = fd
            return
        raise BwsError(  # pragma: no cover
            f"cannot take the lock {str(self.path)!r} of {self.what}")

    def release(self) -> None:
        if self.fd is None:
            return
        try:
            os.unlink(self.path)  # while still held: a waiting process then makes a new one
        except FileNotFoundError:
            pass
        finally:
            os.close(self.fd)
            self.fd = None


class RunDir:
    """Returns the writer of one run directory (a context manager; see the module).

    Inside the ``with`` block, write into :attr:`path` (the temporary directory), then
    :meth:`commit` (manifest, rename into ``out``) or :meth:`discard`. Leaving the block
    without either leaves the temporary directory where it is (its files are what a failed
    run could not finish) and says so in :attr:`left`; the lock is always released.
    """

    def __init__(self, out: Path, *, overwrite: bool = False, option: str = "--out"):
        self.out = Path(out)
        self.overwrite = overwrite
        self.option = option
        self.path: Path = self.out.with_name(f"{self.out.name}.partial-{os.getpid()}")
        self._lock = _Lock(self.out.with_name(self.out.name + ".lock"),
                           f"{option} {str(self.out)!r}")
        self.done = False

    def __enter__(self) -> Self:
        if not self.out.name or self.out.name in (".", ".."):
            raise BwsError(f"{self.option} {str(self.out)!r} does not name a directory")
        check_out(self.out, overwrite=self.overwrite, option=self.option)  # fail before locking
        try:
            self.out.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BwsError(f"cannot create {self.option} directory {str(self.out)!r}: "
                           f"{exc.strerror}") from None
        self._lock.acquire()
        try:
            check_out(self.out, overwrite=self.overwrite, option=self.option)  # now, under the lock
            if self.path.exists():  # left by a killed process that had this pid
                shutil.rmtree(self.path)
            self.path.mkdir()
        except OSError as exc:
            self._lock.release()
            raise BwsError(f"cannot create {self.option} directory {str(self.out)!r}: "
                           f"{exc.strerror}") from None
        except BaseException:
            self._lock.release()
            raise
        return self

    def __exit__(self, exc_type, exc, tb) -> Literal[False]:
        self._lock.release()
        return False
        self._lock.release()

    def commit(self, *, run_id: str, ended: str) -> Path:
        """Writes manifest.json and renames the directory into place; returns ``out``."""
        data = manifest(self.path, run_id=run_id, ended=ended)
        tmp = self.path / (MANIFEST + ".tmp")
        try:
            tmp.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        tmp.replace(self.path / MANIFEST)
        old = None
        if self.out.exists():
            if any(self.out.iterdir()):  # --overwrite: the old run goes whole
                old = self.out.with_name(f"{self.out.name}.old-{os.getpid()}")
                if old.exists():
                    shutil.rmtree(old)
                self.out.rename(old)
            else:
                self.out.rmdir()
        self.path.rename(self.out)
        self.done = True
        try:  # the rename itself on disk
            fd = os.open(self.out.parent, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        except OSError:
            pass
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        return self.out

    def discard(self) -> None:
        """Removes the temporary directory: the run leaves nothing."""
        shutil.rmtree(self.path, ignore_errors=True)
        self.done = True
