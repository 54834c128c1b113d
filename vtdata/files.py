"""Small file and state helpers shared by the training stages (representation and policy).

- ``atomic_write(path, data)``: write bytes to a temporary file in the same folder, fsync, rename over
  `path`: a reader sees the old file or the new one, never half of one.
- ``sha256(data)``: "sha256:<hex>", the form checkpoints record their files under.
- ``json_default(value)``: ``json.dumps(..., default=json_default)`` for numpy scalars and arrays.
- ``rng_state()`` / ``set_rng_state(state)``: torch, numpy and Python RNG states as tensors and plain
  values (loadable with ``torch.load(weights_only=True)``), so a resumed run draws what it would have.

Crash-proofing (kill -9, full disks, read-only targets, concurrent runs):

- ``new_checkpoint_stage(out)`` / ``commit_checkpoint(out, stage, names)``: a checkpoint of several files,
  committed in one atomic step; the previous one stays whole until then (see there).
- ``lock_output(lock_file, what)``: one writer per output; a second one gets ``OutputBusyError``.
- ``die_with_parent(parent_pid)``: in a worker process, end it as soon as its parent dies.
- ``lock_dir(path)`` / ``remove_stale_temp_dirs(parent, pattern)``: temporary folders whose owner holds a lock
  on them while it uses them, so the next run removes those of killed runs, never a live one's;
  ``copy_into_place(src, dst)`` copies a folder that way.
- ``io_problem(exc)``: the one-line description of an environment I/O failure (full disk, read-only
  target, permission denied), or None; the CLI exits with ``EXIT_IO`` for them.
- ``pause_point(name)``: a test hook: with ``VT_PAUSE_AT`` naming the point, the process stops there (so a test
  kills it at a chosen point of a save window, deterministically).
"""

from __future__ import annotations

import contextlib
import errno
import faulthandler
import fcntl
import hashlib
import os
import random
import re
import shutil
import signal
import sys
import tempfile
import threading
import time
import uuid
import weakref
from pathlib import Path
from typing import Callable, Iterable

import numpy as np


def atomic_write(path: str | os.PathLike, data: bytes) -> None:
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if exc.filename is None:  # a failed write names no file: name the one being written
            raise OSError(exc.errno, exc.strerror, str(path)) from exc
        raise
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    fsync_dir(path.parent)


def fsync_dir(path: str | os.PathLike) -> None:
    """Make a folder's entries (renames, new files) durable; best effort."""
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def sha256(data: bytes) -> str:
    return "sha256:" + hashlib.sha256(data).hexdigest()


def rng_state() -> dict:
    import torch

    kind, keys, pos, has_gauss, cached = np.random.get_state()
    version, mt, gauss = random.getstate()
    return {"torch": torch.get_rng_state(),
            "numpy": {"kind": kind, "keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos),
                      "has_gauss": int(has_gauss), "cached_gaussian": float(cached)},
            "python": {"version": version, "state": torch.tensor(mt, dtype=torch.int64), "gauss": gauss}}


def set_rng_state(state: dict) -> None:
    import torch

    torch.set_rng_state(state["torch"])
    n = state["numpy"]
    np.random.set_state((n["kind"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"],
                         n["cached_gaussian"]))
    p = state["python"]
    random.setstate((p["version"], tuple(int(x) for x in p["state"].tolist()), p["gauss"]))


def json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serializable: {type(value).__name__}")


# --- exit statuses and environment I/O failures ----------------------------------------------------------
EXIT_IO = 74  # sysexits.h EX_IOERR: the disk is full, the target is read-only or not writable
EXIT_BUSY = 75  # sysexits.h EX_TEMPFAIL: another live process writes the same output; rerun when it is done

_IO_ERRNOS = {errno.ENOSPC: "no space left on device", errno.EDQUOT: "disk quota exceeded",
              errno.EROFS: "read-only file system", errno.EACCES: "permission denied",
              errno.EPERM: "operation not permitted", errno.EIO: "input/output error",
              errno.EFBIG: "file too large for the file system"}


def io_problem(exc: BaseException | None) -> str | None:
    """'no space left on device (PATH)' when `exc` (or an exception it was raised from) is an OSError of the
    environment: a full disk, a read-only or unwritable target, an I/O error. None for anything else."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, OSError):
            code = exc.errno
            if code not in _IO_ERRNOS:  # pyarrow and others put the errno in the message only
                found = re.search(r"\[errno (\d+)\]", str(exc), re.IGNORECASE)
                code = int(found.group(1)) if found else code
            if code in _IO_ERRNOS:
                return _IO_ERRNOS[code] + (f" ({exc.filename})" if getattr(exc, "filename", None) else "")
        exc = exc.__cause__ or exc.__context__
    return None


# --- a test hook: stop at a named point ----------------------------------------------------------------
PAUSE_ENV = "VT_PAUSE_AT"  # comma-separated point names, each NAME (its first time) or NAME#N (its N-th time)
PAUSE_FILE_ENV = "VT_PAUSE_FILE"  # a line "NAME PID" is appended to this file when a process stops
_pause_counts: dict[str, int] = {}


def pause_point(name: str) -> None:
    """Where a fault-injection test wants to act (e.g. kill the process inside a save window): with
    ``VT_PAUSE_AT`` naming this point, append "NAME PID" to ``VT_PAUSE_FILE`` and wait there until killed,
    or until the file ``VT_PAUSE_FILE.go`` appears: then go on, or, if it says "enospc", fail here as a
    full disk would (at most 10 min, then exit 3). Without the variable (always, outside tests) it does
    nothing."""
    spec = os.environ.get(PAUSE_ENV)
    if not spec:
        return
    count = _pause_counts[name] = _pause_counts.get(name, 0) + 1
    for item in spec.split(","):
        point, _, nth = item.strip().partition("#")
        if point == name and count == (int(nth) if nth else 1):
            break
    else:
        return
    report = os.environ.get(PAUSE_FILE_ENV)
    if report:
        with open(report, "a", encoding="utf-8") as handle:
            handle.write(f"{name} {os.getpid()}\n")
    go = Path(f"{report}.go") if report else None
    deadline = time.monotonic() + 600
    while time.monotonic() < deadline:
        if go is not None and go.exists():
            if go.read_text().strip() == "enospc":
                raise OSError(errno.ENOSPC, "No space left on device (injected by a test)", name)
            return
        time.sleep(0.05)
    os._exit(3)


# --- worker processes end with their parent ------------------------------------------------------------
_PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int) -> None:
    """In a worker process: end it as soon as its parent `parent_pid` dies (kill -9 included).

    On Linux the kernel sends it SIGKILL when the parent dies (prctl PR_SET_PDEATHSIG; the parent must have
    started it from a thread that lives as long as the parent, as the main thread does); everywhere a
    daemon thread checks every 0.2 s that the parent is still its parent. Call it first in the worker."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    if os.getppid() != parent_pid:  # the parent died before the line above took effect
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(0.2)
        os._exit(1)

    threading.Thread(target=watch, name="vt-parent-watch", daemon=True).start()


def worker_init(parent_pid: int, shared_lock: str | None = None, env: dict[str, str] | None = None) -> None:
    """Initializer of vt's worker pools: die with the parent, hold `shared_lock` shared for life (so a later
    writer can wait until every worker of a killed run is gone: `wait_until_unlocked`), set `env`. A worker
    that a native crash kills (a segfault, glibc's abort on a corrupted heap) prints the Python stack it was
    in to stderr first (faulthandler)."""
    die_with_parent(parent_pid)
    faulthandler.enable()
    if env:
        os.environ.update(env)
    if shared_lock is not None:
        fd = os.open(shared_lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        fcntl.flock(fd, fcntl.LOCK_SH)
        _worker_fds.append(fd)


_worker_fds: list[int] = []


def call_dying_with_parent(parent_pid: int, fn: Callable, *args, **kwargs):
    """``fn(*args, **kwargs)`` in a worker process that ends with its parent (e.g. a SubprocVecEnv's env_fn)."""
    die_with_parent(parent_pid)
    return fn(*args, **kwargs)


def dataloader_worker_init(parent_pid: int, worker_id: int) -> None:
    """``DataLoader(worker_init_fn=functools.partial(dataloader_worker_init, os.getpid()))``."""
    die_with_parent(parent_pid)


# --- one writer per output --------------------------------------------------------------------------------
class OutputBusyError(RuntimeError):
    """Another live process writes this output (exit status EXIT_BUSY); the message names it."""


LOCK_HELD_ENV = "VT_OUTPUT_LOCK_HELD"  # "PID:LOCK_FILE": a lock that the parent process PID holds for its children


class OutputLock:
    """An exclusive flock on a lock file, held until release() or until the object is garbage (at the latest
    when the process ends, kill -9 included: the kernel drops the lock with the process)."""

    def __init__(self, path: Path, fd: int | None):
        self.path, self._fd = path, fd

    @property
    def held(self) -> bool:
        return self._fd is not None

    def release(self) -> None:
        fd, self._fd = self._fd, None
        if fd is not None:
            with contextlib.suppress(OSError):
                os.close(fd)

    def __del__(self):
        self.release()

    def __enter__(self) -> "OutputLock":
        return self

    def __exit__(self, *exc) -> None:
        self.release()


_held_locks: "weakref.WeakValueDictionary[str, OutputLock]" = weakref.WeakValueDictionary()


def _lock_pid(fd: int) -> int | None:
    with contextlib.suppress(OSError, ValueError):
        os.lseek(fd, 0, os.SEEK_SET)
        return int(os.read(fd, 64).decode().split()[0])
    return None


def lock_output(lock_file: str | os.PathLike, what: str) -> OutputLock:
    """Take `lock_file` (created if needed; its folder must exist) exclusively, for the life of the returned
    lock: one writer per output. Raises OutputBusyError naming the holder's pid when another process has it.
    Re-entrant in one process. The file is the first thing written, so a read-only or full target fails here,
    before any work."""
    lock_file = Path(lock_file)
    key = str(lock_file.absolute())
    held = _held_locks.get(key)
    if held is not None and held.held:
        return held
    if os.environ.get(LOCK_HELD_ENV) == f"{os.getppid()}:{key}":  # the parent process holds it for us
        return OutputLock(lock_file, None)
    while True:
        fd = os.open(lock_file, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _lock_pid(fd)
            os.close(fd)
            raise OutputBusyError(f"{what} is being written by another process"
                                  f"{f' (pid {holder})' if holder else ''}; wait for it to finish, or stop it, "
                                  f"and rerun") from None
        except BaseException:
            os.close(fd)
            raise
        try:
            same = os.fstat(fd).st_ino == os.stat(lock_file).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)  # a finishing writer removed the file meanwhile: take the new one
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
    except BaseException:
        os.close(fd)
        raise
    lock = OutputLock(lock_file, fd)
    _held_locks[key] = lock
    return lock


def wait_until_unlocked(lock_file: str | os.PathLike, timeout: float, what: str) -> None:
    """Wait until no process holds `lock_file` (workers of a killed run hold it shared until they are gone:
    see worker_init); OutputBusyError after `timeout` seconds."""
    lock_file = Path(lock_file)
    if not lock_file.exists():
        return
    fd = os.open(lock_file, os.O_RDWR | os.O_CLOEXEC)
    try:
        deadline = time.monotonic() + timeout
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                return
            except BlockingIOError:
                if time.monotonic() > deadline:
                    raise OutputBusyError(f"worker processes of an earlier run still write {what}; wait for them "
                                          f"to end, or stop them, and rerun") from None
                time.sleep(0.05)
    finally:
        os.close(fd)


# --- temporary folders: the next run removes those of killed runs -----------------------------------------
def lock_dir(path: str | os.PathLike) -> OutputLock:
    """Lock the folder `path` (flock on the folder itself) for the life of the returned lock: marks a
    temporary folder as in use, so that remove_stale_temp_dirs leaves it alone."""
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    fcntl.flock(fd, fcntl.LOCK_EX)
    return OutputLock(Path(path), fd)


def remove_tree(path: str | os.PathLike) -> None:
    """rmtree that also removes read-only files; a missing path is fine."""
    import stat

    def onexc(func, target, _exc):
        with contextlib.suppress(OSError):
            os.chmod(os.path.dirname(target), stat.S_IRWXU)
            os.chmod(target, stat.S_IRWXU)
        func(target)

    path = Path(path)
    if path.is_symlink() or path.is_file():
        path.unlink()
    elif path.exists():
        with contextlib.suppress(FileNotFoundError):
            shutil.rmtree(path, onexc=onexc)


def remove_stale_temp_dirs(parent: str | os.PathLike, pattern: str) -> list[Path]:
    """Remove the folders `parent/pattern` (glob) that no live process holds (see lock_dir): what killed
    runs left. Returns what was removed."""
    parent = Path(parent)
    removed: list[Path] = []
    if not parent.is_dir():
        return removed
    for path in sorted(parent.glob(pattern)):
        if path.is_symlink() or not path.is_dir():
            continue
        try:
            fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
        except OSError:
            continue
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:  # in use by a live run
                continue
            remove_tree(path)
            removed.append(path)
        finally:
            os.close(fd)
    return removed


def copy_into_place(src: str | os.PathLike, dst: str | os.PathLike, ignore: Iterable[str] = ()) -> None:
    """Copy the folder `src` to `dst` (symbolic links as links) through a locked temporary sibling and a
    rename, so a kill leaves the copy whole or absent, never half of it. Replaces what `dst` held."""
    src, dst = Path(src), Path(dst)
    remove_stale_temp_dirs(dst.parent, f".{dst.name}.copy-*")  # what killed copies left
    tmp = dst.parent / f".{dst.name}.copy-{uuid.uuid4().hex[:8]}"
    tmp.mkdir(parents=True)
    in_use = lock_dir(tmp)
    try:
        shutil.copytree(src, tmp, symlinks=True, dirs_exist_ok=True, ignore=shutil.ignore_patterns(*ignore))
        if os.path.lexists(dst):
            old = dst.parent / f".{dst.name}.copy-old-{uuid.uuid4().hex[:8]}"
            os.rename(dst, old)
            os.rename(tmp, dst)
            remove_tree(old)
        else:
            os.rename(tmp, dst)
        fsync_dir(dst.parent)
    except BaseException:
        remove_tree(tmp)
        raise
    finally:
        in_use.release()


# --- checkpoints committed in one atomic step --------------------------------------------------------------
CHECKPOINT_AREA = ".checkpoint"  # inside the output folder: one folder per generation, and the pointer
CHECKPOINT_POINTER = "current"


def _pointer_target(name: str) -> str:
    return f"{CHECKPOINT_AREA}/{CHECKPOINT_POINTER}/{name}"


def _through_pointer(path: Path, name: str) -> bool:
    return path.is_symlink() and os.readlink(path) == _pointer_target(name)


_LINK_ABOVE = 4 << 20  # bytes: smaller files are copied, larger ones hard-linked


def _link_or_copy_file(src: Path, dst: Path) -> None:
    """dst gets src's bytes: a copy, or for a large file a hard link (checkpoint files are never rewritten in
    place, only replaced; small ones are copied so that a caller who does rewrite one in place cannot reach
    the previous checkpoint's copy)."""
    src = Path(os.path.realpath(src))  # os.link uses link(2), which would link a symbolic link itself
    if src.stat().st_size >= _LINK_ABOVE:
        with contextlib.suppress(OSError):
            os.link(src, dst)
            return
    shutil.copyfile(src, dst)


def _replace_with_symlink(path: Path, target: str) -> None:
    tmp = path.parent / f".{path.name}.link-{uuid.uuid4().hex[:8]}"
    os.symlink(target, tmp)
    try:
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _set_pointer(area: Path, generation: str) -> None:
    """Point `area/current` at `generation` in one rename: the commit."""
    _replace_with_symlink(area / CHECKPOINT_POINTER, generation)
    fsync_dir(area)


def _new_generation(area: Path) -> Path:
    path = area / f"gen-{time.strftime('%Y%m%d-%H%M%S')}-{uuid.uuid4().hex[:8]}"
    path.mkdir()
    return path


def _fsync_files(folder: Path) -> None:
    for path in folder.iterdir():
        with open(path, "rb") as handle:
            os.fsync(handle.fileno())
    fsync_dir(folder)


def _adopt(out: Path, area: Path, names: list[str]) -> None:
    """Make every name of `out` go through the pointer, without a moment where it reads differently: the
    files as they are now (a checkpoint written by an earlier vt, or one copied or pulled) become a
    generation first, the pointer goes to it, then each name is swapped for a link to the same bytes."""
    pointer = area / CHECKPOINT_POINTER
    wrong = [n for n in names if os.path.lexists(out / n) and not _through_pointer(out / n, n)]
    if not wrong and (pointer.is_symlink() or not os.path.lexists(pointer)):
        return
    now = _new_generation(area)
    for name in names:
        if (out / name).is_file():
            _link_or_copy_file(out / name, now / name)
    _fsync_files(now)
    if os.path.lexists(pointer) and not pointer.is_symlink():  # not ours (e.g. a copy that followed links)
        os.rename(pointer, area / f"junk-{uuid.uuid4().hex[:8]}")
    _set_pointer(area, now.name)
    for name in wrong:
        _replace_with_symlink(out / name, _pointer_target(name))
    fsync_dir(out)


def new_checkpoint_stage(out: str | os.PathLike) -> Path:
    """An empty folder for the next checkpoint of the folder `out`: write its files there (plain writes), then
    commit_checkpoint. A stage that is never committed (the run failed or was killed) is removed by the next
    commit."""
    area = Path(out) / CHECKPOINT_AREA
    area.mkdir(parents=True, exist_ok=True)
    pause_point("checkpoint.stage")
    return _new_generation(area)


def commit_checkpoint(out: str | os.PathLike, stage: Path, names: Iterable[str],
                      finish: Callable[[Path], None] | None = None) -> None:
    """Make the checkpoint written in `stage` the checkpoint of `out`, in one atomic step.

    The files `names` that the stage lacks are carried over from the current checkpoint, then
    ``finish(stage)`` runs (e.g. to render a card from the complete checkpoint), everything is fsynced, and
    one rename switches ``out/.checkpoint/current`` to the stage. Every name is a symbolic link
    ``out/NAME -> .checkpoint/current/NAME``, so readers keep their paths and see either the previous
    checkpoint or this one, whole, wherever the process is killed. Earlier generations are removed after.
    Files that are not links through the pointer (a checkpoint written by an earlier vt, copied or pulled)
    are first adopted as a generation of their own, again without a moment where they read differently.
    """
    out, stage = Path(out), Path(stage)
    area = out / CHECKPOINT_AREA
    names = list(dict.fromkeys([*names, *sorted(p.name for p in stage.iterdir())]))
    for name in names:  # what this checkpoint does not rewrite stays as it was
        if not (stage / name).exists() and (out / name).is_file():
            _link_or_copy_file(out / name, stage / name)
    if finish is not None:
        finish(stage)
        names = list(dict.fromkeys([*names, *sorted(p.name for p in stage.iterdir())]))
    _fsync_files(stage)
    pause_point("checkpoint.staged")
    _adopt(out, area, names)
    for name in names:  # new names: links that resolve once the pointer moves
        if (stage / name).exists() and not os.path.lexists(out / name):
            _replace_with_symlink(out / name, _pointer_target(name))
    fsync_dir(out)
    _set_pointer(area, stage.name)  # the commit
    pause_point("checkpoint.committed")
    for name in names:
        if _through_pointer(out / name, name) and not (stage / name).exists():
            (out / name).unlink()
    for path in area.iterdir():  # earlier generations and what killed saves left
        if path.name not in (CHECKPOINT_POINTER, stage.name):
            remove_tree(path)
    fsync_dir(out)
