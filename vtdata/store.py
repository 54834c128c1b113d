"""Dataset references, the local dataset store and content hashes.

A reference names one immutable version of a dataset:

- ``NAME@VERSION`` is a version in the local store (``$VT_HOME``, default ``~/.cache/vt``);
- ``hf:OWNER/NAME@REVISION`` is a revision (a tag, a branch or a commit sha) of a dataset repo on the
  Hugging Face Hub (see :mod:`vtdata.hub`).

The local store keeps finalized LeRobot v3.0 dataset directories::

    <home>/datasets/<NAME>/<VERSION>/        the dataset (files read-only)
    <home>/datasets/<NAME>/<VERSION>.json    its manifest (name, version, content hash, ...)

A version is visible once its manifest exists; it is written last, atomically, after the directory has
been copied, fsynced and renamed into place. Versions are immutable: publishing one that exists fails.
The temporary copy is locked while it is made, so the next publish of that name removes what killed ones
left (never a live one's); manifests are read-only, like the data they describe.

Trained models (directories written by ``vtmodels.train``) live beside them with the same guarantees,
under ``<home>/models/<NAME>/<VERSION>/`` (see :mod:`vtdata.model_store`).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import fcntl
import hashlib
import json
import os
import re
import shutil
import stat
import tempfile
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

from .files import fsync_dir

CODEBASE_VERSION = "v3.0"  # the LeRobot dataset format this project writes (lerobot 0.6.1)
HASH_PREFIX = "sha256:"
SKIPPED_DIRS = ("images",)  # LeRobot's temporary image staging folder: never part of a dataset version

_NAME = r"[A-Za-z0-9][A-Za-z0-9._-]*"
_VERSION = r"[A-Za-z0-9][A-Za-z0-9._-]*"
_LOCAL_RE = re.compile(rf"(?P<name>{_NAME})@(?P<version>{_VERSION})")
_HUB_RE = re.compile(rf"hf:(?P<owner>{_NAME})/(?P<name>{_NAME})@(?P<version>{_VERSION})")
_MAX_PART = 96

REF_FORMS = ("NAME@VERSION (a version in the local store, e.g. peg-insertion@v1) or "
             "hf:OWNER/NAME@REVISION (a tag, branch or commit of a dataset repo on the Hugging Face Hub, "
             "e.g. hf:my-org/peg-insertion@v1); NAME and OWNER: letters, digits, '-', '_', '.'; "
             "VERSION: letters, digits, '.', '-', '_', e.g. v1, v1.2, 1.0.0, 2026-12-13")


# --- errors -------------------------------------------------------------------------
class StoreError(Exception):
    """Base class of the errors of the dataset store and the Hub layer."""


class NotALeRobotDatasetError(StoreError, ValueError):
    """A directory that is not a finalized LeRobot v3.0 dataset."""


class VersionExistsError(StoreError, ValueError):
    """The version exists already; versions are immutable."""


class VersionNotFoundError(StoreError, LookupError, ValueError):
    """No such dataset or version; the message lists the versions that exist."""


class IntegrityError(StoreError):
    """A stored version no longer matches the content hash in its manifest."""


# --- references -----------------------------------------------------------------------
@dataclass(frozen=True)
class DatasetRef:
    """One dataset version: in the local store (``owner is None``) or on the Hub."""

    name: str
    version: str
    owner: str | None = None

    @property
    def is_hub(self) -> bool:
        return self.owner is not None

    @property
    def is_local(self) -> bool:
        return self.owner is None

    @property
    def repo_id(self) -> str:
        """``OWNER/NAME`` (Hub references only)."""
        if self.owner is None:
            raise ValueError(f"{self} is a local-store reference; it has no Hub repo id")
        return f"{self.owner}/{self.name}"

    @property
    def revision(self) -> str:
        return self.version

    def __str__(self) -> str:
        if self.owner is None:
            return f"{self.name}@{self.version}"
        return f"hf:{self.owner}/{self.name}@{self.version}"


def _bad_ref(text: str, why: str) -> ValueError:
    return ValueError(f"bad dataset reference {text!r}: {why}; expected {REF_FORMS}")


def parse_ref(text: str) -> DatasetRef:
    """Parse ``NAME@VERSION`` (local store) or ``hf:OWNER/NAME@REVISION`` (Hub); ValueError otherwise."""
    if not isinstance(text, str):
        raise _bad_ref(repr(text), "not a string")
    raw = text.strip()
    if raw.startswith("hf:"):
        match = _HUB_RE.fullmatch(raw)
        if match is None:
            if "/" not in raw:
                why = "a Hub reference needs OWNER/NAME"
            elif "@" not in raw:
                why = "no @REVISION"
            else:
                why = "a part has characters that are not allowed"
            raise _bad_ref(text, why)
        owner, name, version = match["owner"], match["name"], match["version"]
    else:
        match = _LOCAL_RE.fullmatch(raw)
        if match is None:
            if "@" not in raw:
                why = "no @VERSION"
            elif "/" in raw or ":" in raw:
                why = "a local reference has no OWNER/ or scheme (Hub references start with 'hf:')"
            else:
                why = "a part is empty or has characters that are not allowed"
            raise _bad_ref(text, why)
        owner, name, version = None, match["name"], match["version"]
    for part in (owner, name, version):
        if part is not None and len(part) > _MAX_PART:
            raise _bad_ref(text, f"{part[:20]!r}... is longer than {_MAX_PART} characters")
    if version.endswith(".json") or version.endswith(".lock") or version.endswith("."):
        raise _bad_ref(text, f"VERSION may not end in '.json', '.lock' or '.' (got {version!r})")
    if ".." in name or ".." in version or (owner and ".." in owner):
        raise _bad_ref(text, "'..' is not allowed")
    return DatasetRef(name=name, version=version, owner=owner)


def _check_name_version(name: str, version: str) -> DatasetRef:
    ref = parse_ref(f"{name}@{version}")
    if ref.name != name or ref.version != version:  # surrounding whitespace
        raise _bad_ref(f"{name}@{version}", "surrounding whitespace")
    return ref


# --- content hash ------------------------------------------------------------------------
def _dataset_files(root: Path) -> list[tuple[str, Path]]:
    """(posix relative path, absolute path) of every file of a dataset, sorted by relative path.

    Skipped: the temporary ``images/`` folder at the top level and anything (file or folder, at any
    depth) whose name starts with ``.``. Symlinks to files are followed; other entries are ignored.
    """
    root = Path(root)
    found: list[tuple[str, Path]] = []
    for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
        here = Path(dirpath)
        rel_dir = here.relative_to(root)
        dirnames[:] = sorted(d for d in dirnames
                             if not d.startswith(".") and not (rel_dir == Path(".") and d in SKIPPED_DIRS))
        for filename in filenames:
            if filename.startswith("."):
                continue
            path = here / filename
            if path.is_file():
                found.append(((rel_dir / filename).as_posix(), path))
    found.sort(key=lambda item: item[0])
    return found


def _hash_entry_header(rel: str, size: int) -> bytes:
    return rel.encode("utf-8") + b"\0" + str(size).encode("ascii") + b"\0"


def content_hash(directory: str | os.PathLike) -> str:
    """``sha256:<hex>`` over the sorted relative paths, sizes and bytes of every file of a dataset.

    Deterministic (independent of timestamps, permissions and walk order); skips ``images/`` and
    dot-files (so a Hub snapshot's ``.gitattributes`` or a ``.cache`` folder do not count).
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise NotALeRobotDatasetError(f"{directory} is not a directory")
    digest = hashlib.sha256()
    for rel, path in _dataset_files(directory):
        digest.update(_hash_entry_header(rel, path.stat().st_size))
        with open(path, "rb") as handle:
            for chunk in iter(lambda: handle.read(1 << 20), b""):
                digest.update(chunk)
    return HASH_PREFIX + digest.hexdigest()


# --- is this a LeRobot dataset? ---------------------------------------------------------------
def read_info(directory: str | os.PathLike) -> dict[str, Any]:
    """meta/info.json, with vt's provenance block from meta/vt.json (if any) under "vt" (older vt datasets
    kept it in info.json itself, which makes lerobot warn about an unknown field)."""
    path = Path(directory) / "meta" / "info.json"
    try:
        info = json.loads(path.read_text(encoding="utf-8"))
        vt_path = path.with_name("vt.json")
        if isinstance(info, dict) and vt_path.is_file():
            info["vt"] = json.loads(vt_path.read_text(encoding="utf-8"))
        return info
    except FileNotFoundError:
        raise NotALeRobotDatasetError(f"{directory} is not a LeRobot dataset: no meta/info.json") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise NotALeRobotDatasetError(f"{directory} is not a LeRobot dataset: meta/info.json is unreadable "
                                      f"({exc})") from None


def _check_parquet(path: Path, root: Path) -> int:
    """Read every row group of a parquet file; return its row count. Names the file on failure."""
    import pyarrow.parquet as pq

    rel = path.relative_to(root).as_posix()
    try:
        parquet = pq.ParquetFile(path)
        rows = 0
        for group in range(parquet.num_row_groups):
            rows += parquet.read_row_group(group).num_rows
        if rows != parquet.metadata.num_rows:
            raise ValueError(f"{rows} rows read, the footer says {parquet.metadata.num_rows}")
        return rows
    except Exception as exc:  # pyarrow raises ArrowInvalid, OSError, ...
        raise NotALeRobotDatasetError(
            f"{root}: parquet file {rel} is unreadable or truncated ({type(exc).__name__}: {exc}); "
            "was the dataset finalized (LeRobotDataset.finalize())?") from None


def check_dataset_dir(path: str | os.PathLike) -> dict[str, Any]:
    """Check that ``path`` is a finalized LeRobot v3.0 dataset; return its meta/info.json.

    Raises NotALeRobotDatasetError (a ValueError) naming the problem: not a directory, no meta/info.json,
    a codebase_version other than "v3.0", a parquet file under data/ or meta/ (or listed by the episodes
    metadata) that is missing, unreadable or truncated, or row counts that disagree with info.json.
    """
    root = Path(path)
    if not root.exists():
        raise NotALeRobotDatasetError(f"{root} does not exist")
    if not root.is_dir():
        raise NotALeRobotDatasetError(f"{root} is not a directory")
    info = read_info(root)
    if not isinstance(info, dict):
        raise NotALeRobotDatasetError(f"{root} is not a LeRobot dataset: meta/info.json is not an object")
    found = info.get("codebase_version")
    if found != CODEBASE_VERSION:
        raise NotALeRobotDatasetError(
            f"{root} has codebase_version {found!r} in meta/info.json; expected {CODEBASE_VERSION!r} "
            "(LeRobot dataset format v3.0, lerobot 0.6.1)")
    for key in ("features", "fps", "total_episodes", "total_frames"):
        if key not in info:
            raise NotALeRobotDatasetError(f"{root} is not a LeRobot dataset: meta/info.json has no {key!r}")

    parquet_files = sorted(p for sub in ("data", "meta") for p in (root / sub).rglob("*.parquet"))
    rows = {p.relative_to(root).as_posix(): _check_parquet(p, root) for p in parquet_files}

    total_episodes = int(info.get("total_episodes") or 0)
    episode_files = [rel for rel in rows if rel.startswith("meta/episodes/")]
    if total_episodes > 0 and not episode_files:
        raise NotALeRobotDatasetError(f"{root}: info.json says {total_episodes} episodes but there is no "
                                      "meta/episodes/*.parquet; was the dataset finalized?")
    if episode_files:
        listed = _listed_files(root, info, episode_files)
        for rel in sorted(listed):
            if not (root / rel).is_file():
                raise NotALeRobotDatasetError(f"{root}: {rel}, listed in meta/episodes, is missing")
        episode_rows = sum(rows[rel] for rel in episode_files)
        if episode_rows != total_episodes:
            raise NotALeRobotDatasetError(f"{root}: meta/episodes lists {episode_rows} episodes, info.json "
                                          f"says {total_episodes}")
    data_rows = sum(n for rel, n in rows.items() if rel.startswith("data/"))
    if data_rows != int(info.get("total_frames") or 0):
        raise NotALeRobotDatasetError(f"{root}: data/ holds {data_rows} frames, info.json says "
                                      f"{info.get('total_frames')}")
    return info


def _listed_files(root: Path, info: dict, episode_files: list[str]) -> set[str]:
    """Data and video files that meta/episodes refers to."""
    import pyarrow.parquet as pq

    listed: set[str] = set()
    data_path = info.get("data_path")
    video_path = info.get("video_path")
    video_keys = [k for k, ft in info.get("features", {}).items() if isinstance(ft, dict) and ft.get("dtype") == "video"]
    for rel in episode_files:
        table = pq.read_table(root / rel)
        columns = set(table.column_names)
        if data_path and {"data/chunk_index", "data/file_index"} <= columns:
            for chunk, file in zip(table["data/chunk_index"].to_pylist(), table["data/file_index"].to_pylist()):
                listed.add(data_path.format(chunk_index=chunk, file_index=file))
        for key in video_keys:
            cols = (f"videos/{key}/chunk_index", f"videos/{key}/file_index")
            if video_path and set(cols) <= columns:
                for chunk, file in zip(table[cols[0]].to_pylist(), table[cols[1]].to_pylist()):
                    listed.add(video_path.format(video_key=key, chunk_index=chunk, file_index=file))
    return listed


# --- copying ---------------------------------------------------------------------------
def copy_dataset(src: Path, dst: Path, *, read_only: bool = False, exist_ok: bool = False) -> str:
    """Copy the files of a dataset (as counted by content_hash) from src to the new folder dst (with
    exist_ok: an empty folder that exists).

    Every file is fsynced; returns the content hash of what was written (computed while copying).
    """
    src, dst = Path(src), Path(dst)
    dst.mkdir(parents=True, exist_ok=exist_ok)
    digest = hashlib.sha256()
    made_dirs = {dst}
    for rel, path in _dataset_files(src):
        target = dst / rel
        if target.parent not in made_dirs:
            target.parent.mkdir(parents=True, exist_ok=True)
            parent = target.parent
            while parent not in made_dirs:
                made_dirs.add(parent)
                parent = parent.parent
        size = path.stat().st_size
        digest.update(_hash_entry_header(rel, size))
        copied = 0
        with open(path, "rb") as fin, open(target, "wb") as fout:
            for chunk in iter(lambda: fin.read(1 << 20), b""):
                fout.write(chunk)
                digest.update(chunk)
                copied += len(chunk)
            fout.flush()
            os.fsync(fout.fileno())
        if copied != size:
            raise StoreError(f"{path} changed size while it was being copied ({size} -> {copied} bytes)")
        if read_only:
            os.chmod(target, stat.S_IRUSR | stat.S_IRGRP | stat.S_IROTH)
    for directory in sorted(made_dirs, key=lambda p: len(p.parts), reverse=True):
        fsync_dir(directory)
    return HASH_PREFIX + digest.hexdigest()


def _remove_tree(path: Path) -> None:
    """rmtree that also removes read-only files."""

    def onexc(func, target, _exc):
        with contextlib.suppress(OSError):
            os.chmod(target, stat.S_IWUSR | stat.S_IRUSR | stat.S_IXUSR)
            os.chmod(os.path.dirname(target), stat.S_IWUSR | stat.S_IRUSR | stat.S_IXUSR)
        func(target)

    if path.exists() or path.is_symlink():
        shutil.rmtree(path, onexc=onexc)


def materialize(src: Path, to_dir: str | os.PathLike, *, expected_hash: str | None = None) -> Path:
    """Copy a dataset into a new folder ``to_dir`` through a temporary sibling and an atomic rename.

    ``to_dir`` must not exist (or be an empty folder). Returns the resolved path.
    """
    target = Path(to_dir).expanduser().resolve()
    if target.exists():
        if not target.is_dir() or any(target.iterdir()):
            raise ValueError(f"{target} exists and is not an empty folder; choose a new folder to pull into")
    target.parent.mkdir(parents=True, exist_ok=True)
    from vtdata.files import lock_dir, remove_stale_temp_dirs

    remove_stale_temp_dirs(target.parent, f".{target.name}.tmp-*")  # what killed pulls left
    tmp = target.parent / f".{target.name}.tmp-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    in_use = lock_dir(tmp)
    try:
        digest = copy_dataset(src, tmp, exist_ok=True)
        if expected_hash is not None and digest != expected_hash:
            raise IntegrityError(f"the copy of {src} hashes to {digest}, expected {expected_hash}")
        if target.exists():
            target.rmdir()  # empty, checked above
        os.rename(tmp, target)
        fsync_dir(target.parent)
    except BaseException:
        _remove_tree(tmp)
        raise
    finally:
        in_use.release()
    return target


# --- the local store ------------------------------------------------------------------------
def default_home() -> Path:
    home = os.environ.get("VT_HOME")
    return Path(home).expanduser() if home else Path("~/.cache/vt").expanduser()


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat().replace("+00:00", "Z")


class LocalStore:
    """Immutable dataset versions under ``<home>/datasets/<NAME>/<VERSION>/``.

    Subclasses keep other kinds of artifact in another namespace with the same guarantees (see
    :class:`vtdata.model_store.ModelStore`, ``<home>/models/``): set ``NAMESPACE`` and ``KIND`` and publish
    through :meth:`_publish_tree`.
    """

    NAMESPACE = "datasets"
    KIND = "dataset"

    def __init__(self, home: str | os.PathLike | None = None):
        self.home = Path(home).expanduser() if home is not None else default_home()
        self.root = self.home / self.NAMESPACE

    def __repr__(self) -> str:
        return f"{type(self).__name__}({str(self.home)!r})"

    # paths
    def version_dir(self, name: str, version: str) -> Path:
        return self.root / name / version

    def manifest_path(self, name: str, version: str) -> Path:
        return self.root / name / f"{version}.json"

    @contextlib.contextmanager
    def _lock(self, name: str) -> Iterator[None]:
        folder = self.root / name
        folder.mkdir(parents=True, exist_ok=True)
        with open(folder / ".lock", "a+") as handle:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(handle.fileno(), fcntl.LOCK_UN)

    # writing
    def publish(self, src_dir: str | os.PathLike, name: str, version: str) -> dict[str, Any]:
        """Copy a finalized LeRobot v3.0 dataset into the store as ``name@version``; return its manifest.

        The copy goes to a temporary folder inside the store, is fsynced, then renamed into place; the
        manifest is written last (atomically). An existing version is never overwritten.
        """
        _check_name_version(name, version)
        src = Path(src_dir).expanduser().resolve()
        info = check_dataset_dir(src)
        return self._publish_tree(src, name, version, describe=lambda _tmp: {
            "codebase_version": info.get("codebase_version"),
            "total_episodes": info.get("total_episodes"),
            "total_frames": info.get("total_frames"),
            "fps": info.get("fps"),
            "robot_type": info.get("robot_type"),
        })

    def _publish_tree(self, src: Path, name: str, version: str, *,
                      describe: Callable[[Path], dict[str, Any]],
                      finish: Callable[[Path], None] | None = None) -> dict[str, Any]:
        """The atomic part of every publish: copy ``src`` (already checked) into the store as name@version.

        ``finish(tmp)``, if given, runs on the temporary copy before it is renamed into place (to check it,
        or to add files, e.g. a model card; files it adds are made read-only here); ``describe(tmp)`` gives
        the kind-specific manifest fields. The content hash is of what is stored.
        """
        if self.manifest_path(name, version).exists():
            raise self._exists_error(name, version)

        from vtdata.files import lock_dir, pause_point, remove_stale_temp_dirs

        folder = self.root / name
        folder.mkdir(parents=True, exist_ok=True)
        remove_stale_temp_dirs(folder, ".tmp-*")  # what killed publishes of this name left
        tmp = folder / f".tmp-{version}-{uuid.uuid4().hex[:8]}"
        final = self.version_dir(name, version)
        manifest_path = self.manifest_path(name, version)
        renamed = False
        tmp.mkdir()
        in_use = lock_dir(tmp)
        try:
            digest = copy_dataset(src, tmp, read_only=True, exist_ok=True)
            if finish is not None:
                finish(tmp)
                for _, path in _dataset_files(tmp):
                    if os.stat(path).st_mode & stat.S_IWUSR:
                        os.chmod(path, stat.S_IRUSR | stat.S_IRGRP | stat.S_IROTH)
                fsync_dir(tmp)
                digest = content_hash(tmp)
            pause_point("store.copied")
            files = _dataset_files(tmp)
            manifest = {
                "name": name,
                "version": version,
                "ref": f"{name}@{version}",
                "kind": self.KIND,
                "content_hash": digest,
                "created": _now(),
                "source": str(src),
                **describe(tmp),
                "files": len(files),
                "bytes": sum(p.stat().st_size for _, p in files),
            }
            with self._lock(name):
                if manifest_path.exists():
                    raise self._exists_error(name, version)
                if final.exists():  # left by a publish that crashed before its manifest: not a version
                    _remove_tree(final)
                os.rename(tmp, final)
                renamed = True
                fsync_dir(folder)
                pause_point("store.before-manifest")
                _write_json_atomic(manifest_path, manifest)
                fsync_dir(folder)
        except BaseException:
            _remove_tree(tmp)
            if renamed and not manifest_path.exists():
                _remove_tree(final)
            raise
        finally:
            in_use.release()
        manifest["path"] = str(final)
        return manifest

    def _exists_error(self, name: str, version: str) -> VersionExistsError:
        return VersionExistsError(
            f"{name}@{version} exists already in the local store ({self.version_dir(name, version)}); "
            "versions are immutable: publish under a new version")

    # reading
    def manifest(self, name: str, version: str) -> dict[str, Any]:
        _check_name_version(name, version)
        path = self.manifest_path(name, version)
        if not path.is_file() or not self.version_dir(name, version).is_dir():
            raise self._missing_error(name, version)
        manifest = json.loads(path.read_text(encoding="utf-8"))
        manifest["path"] = str(self.version_dir(name, version))
        return manifest

    def _missing_error(self, name: str, version: str) -> VersionNotFoundError:
        versions = self.versions(name)
        if versions:
            listing = f"versions of {name}: {', '.join(versions)}"
        else:
            names = self.names()
            listing = (f"no versions of {name!r}; {self.KIND}s in the store: {', '.join(names)}" if names
                       else "the store is empty")
        return VersionNotFoundError(f"{name}@{version} is not in the local store ({self.root}); {listing}")

    def resolve(self, ref: DatasetRef | str) -> tuple[Path, str]:
        """(path of the stored dataset, immutable id = its content hash) for a ``NAME@VERSION`` ref."""
        ref = parse_ref(ref) if isinstance(ref, str) else ref
        if ref.is_hub:
            raise ValueError(f"{ref} is a Hub reference; the local store resolves NAME@VERSION only")
        manifest = self.manifest(ref.name, ref.version)
        return Path(manifest["path"]), manifest["content_hash"]

    def names(self) -> list[str]:
        """Names with a folder in the store (see :meth:`versions` for the ones that hold a version)."""
        if not self.root.is_dir():
            return []
        return sorted(p.name for p in self.root.iterdir() if p.is_dir() and not p.name.startswith("."))

    def versions(self, name: str) -> list[str]:
        folder = self.root / name
        if not folder.is_dir():
            return []
        found = [p.name[: -len(".json")] for p in folder.iterdir()
                 if p.name.endswith(".json") and not p.name.startswith(".") and (folder / p.name[:-5]).is_dir()]
        return sorted(found, key=lambda v: (_dt_key(folder / f"{v}.json"), v))

    def list(self) -> list[dict[str, Any]]:
        """Manifests of every version in the store, by name, then by creation time."""
        manifests = []
        for name in self.names():
            for version in self.versions(name):
                with contextlib.suppress(StoreError, OSError, json.JSONDecodeError):
                    manifests.append(self.manifest(name, version))
        return manifests

    def verify(self, name: str, version: str) -> dict[str, Any]:
        """Recompute the content hash of a stored version; IntegrityError if it differs from the manifest."""
        manifest = self.manifest(name, version)
        actual = content_hash(manifest["path"])
        if actual != manifest["content_hash"]:
            raise IntegrityError(f"{name}@{version} in {manifest['path']} hashes to {actual}, but its "
                                 f"manifest says {manifest['content_hash']}: the stored copy was modified")
        return {"name": name, "version": version, "content_hash": actual, "ok": True}

    def pull(self, ref: DatasetRef | str, to_dir: str | os.PathLike) -> tuple[Path, str]:
        """Copy a stored version out of the store into a new folder (writable); check its hash."""
        path, digest = self.resolve(ref)
        return materialize(path, to_dir, expected_hash=digest), digest


def _dt_key(path: Path) -> str:
    with contextlib.suppress(OSError, ValueError, json.JSONDecodeError):
        return str(json.loads(path.read_text(encoding="utf-8")).get("created", ""))
    return ""


def _write_json_atomic(path: Path, data: dict[str, Any]) -> None:
    """A manifest: temporary file, fsync, read-only like the data it describes (0444), rename."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            json.dump(data, handle, indent=2, sort_keys=False)
            handle.write("\n")
            handle.flush()
            os.fsync(handle.fileno())
            os.fchmod(handle.fileno(), stat.S_IRUSR | stat.S_IRGRP | stat.S_IROTH)  # mkstemp makes 0600
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
