"""Where the tool writes, and what it may replace: the user's files are never touched.

- A results folder (reproduce, sweep) is written beside its target as a hidden partial
  folder and moved into place at the end. An existing folder is replaced only when it
  holds the tool's manifest and nothing the manifest does not list.
- A single file (--json, --html, ...) is written atomically (a temporary file renamed
  over it). An existing file is replaced only when it carries the tool's mark.
- "", ".", "..", "/", the home folder, the working folder and their ancestors are never
  an output folder.
- One writer per folder: a lock file beside it, held with flock (released by the kernel
  when the process dies, even by SIGKILL).

Every check runs before any work, and fails with OutputPathError (one line).
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import shutil
import tempfile
import time
from pathlib import Path
from importlib.metadata import PackageNotFoundError, version

TOOL = "bounded-force"
MANIFEST = ".bounded-force-manifest.json"
# The mark a replaceable single file carries: HTML and CSV a first comment line, JSON a
# top-level key, Parquet and npz a "written_by" entry holding the tool's name.
HTML_MARK = f"<!-- written by {TOOL} -->"
CSV_MARK = f"# written by {TOOL}"
JSON_MARK_KEY = "written_by"
MAX_MARK_SCAN = 64 << 20


class OutputPathError(ValueError):
    """An output path the tool refuses, or cannot write (one line, naming the path)."""


def tool_version() -> str:
    try:
        return version(TOOL)
    except PackageNotFoundError:
        return "unknown"


def umask_mode(mode: int = 0o777) -> int:
    current = os.umask(0)
    os.umask(current)
    return mode & ~current


def _protected(path: Path) -> str | None:
    """Why `path` (resolved) may never be an output folder, or None."""
    home = Path.home().resolve()
    cwd = Path.cwd().resolve()
    if path == Path(path.anchor):
        return "the file system root"
    if path == home or path in home.parents:
        return "the home folder or one of its parents"
    if path == cwd or path in cwd.parents:
        return "the working folder or one of its parents"
    return None


def _nearest_existing(path: Path) -> Path:
    for candidate in (path, *path.parents):
        if candidate.exists() or candidate.is_symlink():
            return candidate
    return Path(path.anchor)


def _check_parent(path: Path, field: str) -> None:
    """The nearest existing ancestor of path's parent must be a writable folder."""
    existing = _nearest_existing(path.parent)
    if not existing.is_dir():
        raise OutputPathError(f"{field} {path}: {existing} is not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise OutputPathError(f"{field} {path}: {existing} is not writable")


def _carries_mark(path: Path) -> bool:
    try:
        with path.open("rb") as f:
            head = f.read(4096)
    except OSError:
        return False
    if HTML_MARK.encode() in head or head.startswith(CSV_MARK.encode()):
        return True
    try:
        raw = path.read_bytes() if path.stat().st_size < MAX_MARK_SCAN else b""
    except OSError:
        return False
    if path.suffix in (".parquet", ".npz"):
        return JSON_MARK_KEY.encode() in raw and TOOL.encode() in raw
    try:
        data = json.loads(raw)
    except ValueError:
        return False
    return isinstance(data, dict) and str(data.get(JSON_MARK_KEY, "")).startswith(TOOL)


def check_output_file(path, *, field: str) -> Path:
    """Checks, before any work, that the tool may write the file `path`."""
    if path is None or str(path).strip() == "":
        raise OutputPathError(f"{field}: an empty path")
    p = Path(path).expanduser().absolute()
    if p.is_dir():
        raise OutputPathError(f"{field} {path}: is a folder, not a file")
    if p.exists() or p.is_symlink():
        if p.is_symlink() or not p.is_file():
            raise OutputPathError(f"{field} {path}: exists and is not a regular file")
        if not _carries_mark(p):
            raise OutputPathError(f"{field} {path}: exists and was not written by {TOOL}; "
                                  f"remove it or choose another path")
    _check_parent(p, field)
    return p


def write_file_atomic(path, data: str | bytes, *, field: str = "output") -> Path:
    """Writes `data` to path via a temporary file beside it, renamed over it."""
    p = Path(path).expanduser().absolute()
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".partial", dir=p.parent)
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data.encode() if isinstance(data, str) else data)
            os.chmod(tmp, umask_mode(0o666))
            os.replace(tmp, p)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError as err:
        raise OutputPathError(f"{field} {path}: cannot write it: {err.strerror or err}") from None
    return p


def marked_json(payload: dict) -> str:
    """JSON text that carries the tool's mark, so a later run may replace it."""
    return json.dumps({JSON_MARK_KEY: f"{TOOL} {tool_version()}", **payload}, indent=2) + "\n"


def marked_html(html: str) -> str:
    return f"{HTML_MARK}\n{html}"


def _read_manifest(folder: Path) -> dict | None:
    try:
        data = json.loads((folder / MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and data.get("tool") == TOOL else None


def _unlisted(folder: Path, manifest: dict) -> str | None:
    """The first entry of `folder` that its manifest does not list, or None. Everything
    below a folder named in the manifest's "owned_dirs" is the tool's."""
    listed = set(manifest.get("files", [])) | {MANIFEST}
    owned = set(manifest.get("owned_dirs", []))
    dirs = {str(Path(f).parent) for f in listed} - {"."}
    dirs |= {str(p) for d in list(dirs) for p in Path(d).parents} - {"."}
    for root, subdirs, files in os.walk(folder):
        rel_root = Path(root).relative_to(folder)
        if str(rel_root).split(os.sep)[0] in owned:
            continue
        for name in subdirs + files:
            rel = str(rel_root / name) if str(rel_root) != "." else name
            if rel not in listed and rel not in dirs and rel not in owned:
                return rel
    return None


class _GuardedFolder:
    """The checks and the lock shared by the two kinds of results folder."""

    owned_dirs: tuple = ()

    def __init__(self, out, *, command: str, field: str = "--out"):
        self.command, self.field = command, field
        if out is None or str(out).strip() in ("", ".", ".."):
            raise OutputPathError(f"{field} {str(out)!r}: refused (name a new or {TOOL}-written folder)")
        self.out = Path(out).expanduser().absolute()
        resolved = self.out.resolve()
        reason = _protected(resolved)
        if reason:
            raise OutputPathError(f"{field} {out}: refused, it is {reason}")
        self._check_target()
        _check_parent(self.out, field)
        self._lock_fd = None
        self.path = None

    def _check_target(self) -> None:
        out, field = self.out, self.field
        if out.is_symlink() or (out.exists() and not out.is_dir()):
            raise OutputPathError(f"{field} {out}: exists and is not a folder; refused")
        if out.is_dir():
            manifest = _read_manifest(out)
            if manifest is None:
                raise OutputPathError(f"{field} {out}: an existing folder that {TOOL} did not write "
                                      f"(no {MANIFEST}); choose a new folder")
            extra = _unlisted(out, manifest)
            if extra is not None:
                raise OutputPathError(f"{field} {out}: holds {extra!r}, which {TOOL} did not write; "
                                      f"move it away or choose another folder")

    def _write_manifest(self, folder: Path, *, state: str) -> None:
        files = sorted(str(p.relative_to(folder)) for p in folder.rglob("*")
                       if p.is_file() and p.name != MANIFEST
                       and p.relative_to(folder).parts[0] not in self.owned_dirs)
        manifest = {"tool": TOOL, "version": tool_version(), "command": self.command,
                    "state": state, "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                    "files": files, "owned_dirs": list(self.owned_dirs)}
        write_file_atomic(folder / MANIFEST, json.dumps(manifest, indent=2) + "\n", field=self.field)

    def _locked(self, prepare) -> None:
        """Takes the lock, then runs prepare(); any failure releases the lock again."""
        try:
            self.out.parent.mkdir(parents=True, exist_ok=True)
            self._lock()
            prepare()
        except OSError as err:
            self._unlock()
            raise OutputPathError(f"{self.field} {self.out}: cannot write here: "
                                  f"{err.strerror or err}") from None
        except BaseException:
            self._unlock()
            raise

    @property
    def _lock_path(self) -> Path:
        return self.out.parent / f".{self.out.name}.lock"

    def _lock(self) -> None:
        while True:
            fd = os.open(self._lock_path, os.O_RDWR | os.O_CREAT, umask_mode(0o666))
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as err:
                holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
                os.close(fd)
                if err.errno in (errno.EAGAIN, errno.EACCES):
                    raise OutputPathError(f"{self.field} {self.out}: another {TOOL} (pid {holder}) is "
                                          f"writing it; wait for it or choose another folder") from None
                raise
            # The holder before us may have unlinked the file after we opened it.
            try:
                same = os.stat(self._lock_path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._lock_fd = fd

    def _unlock(self) -> None:
        if self._lock_fd is not None:
            try:
                self._lock_path.unlink(missing_ok=True)
            finally:
                os.close(self._lock_fd)
                self._lock_fd = None


class OutputFolder(_GuardedFolder):
    """A results folder written whole or not at all. Use as a context manager:

        with OutputFolder(out, command="reproduce") as folder:
            (folder.path / "table2.md").write_text(...)   # folder.path: the partial folder
        # on success the partial folder replaces `out`; on any exception it is removed
    """

    def __enter__(self) -> "OutputFolder":
        def prepare():
            self._remove_stale()
            self._check_target()  # again, now that no one else can write it
            self.path = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.partial-", dir=self.out.parent))
            os.chmod(self.path, umask_mode())
            self._write_manifest(self.path, state="partial")
        self._locked(prepare)
        return self

    def __exit__(self, exc_type, exc, tb):
        try:
            if exc_type is None:
                self._commit()
            elif self.path is not None:
                shutil.rmtree(self.path, ignore_errors=True)
        finally:
            self._unlock()
        return False

    def _commit(self) -> None:
        self._write_manifest(self.path, state="complete")
        old = None
        if self.out.exists():
            old = self.out.parent / f".{self.out.name}.old-{os.getpid()}"
            os.rename(self.out, old)
        os.rename(self.path, self.out)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)

    def _remove_stale(self) -> None:
        """Partial and old folders of this target left by a killed run (we hold the lock,
        so no live run owns them); only ones that carry the tool's manifest."""
        for pattern in (f".{self.out.name}.partial-*", f".{self.out.name}.old-*"):
            for stale in self.out.parent.glob(pattern):
                if stale.is_dir() and not stale.is_symlink() and _read_manifest(stale) is not None:
                    shutil.rmtree(stale, ignore_errors=True)


class ResumableFolder(_GuardedFolder):
    """A results folder written in place, so that an interrupt keeps what was done and a
    rerun resumes (sweeps). Files below `owned_dirs` are the tool's whether or not the
    manifest lists them yet; the manifest is rewritten on exit, success or not."""

    owned_dirs = ("rows", "scenarios")

    def __enter__(self) -> "ResumableFolder":
        def prepare():
            self._check_target()  # again, now that no one else can write it
            if not self.out.exists():
                self.out.mkdir(mode=umask_mode())
            for name in self.owned_dirs:
                (self.out / name).mkdir(exist_ok=True)
            self._write_manifest(self.out, state="running")
        self._locked(prepare)
        self.path = self.out
        return self

    def __exit__(self, exc_type, exc, tb):
        try:
            self._write_manifest(self.out, state="complete" if exc_type is None else "interrupted")
        finally:
            self._unlock()
        return False
