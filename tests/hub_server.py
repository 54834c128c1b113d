"""A loopback stand-in for the Hugging Face Hub, for tests (stdlib only: http.server + threading).

It answers the routes that huggingface_hub 1.33's HfApi.create_repo, create_commit, list_repo_refs,
create_tag, repo_info/dataset_info, list_repo_tree/list_repo_files and snapshot_download/hf_hub_download
use, for dataset (and model) repos:

    POST /api/repos/create                               create a repo (409 + url if it exists)
    POST /api/validate-yaml                              check README.md front matter (create_commit calls it)
    POST /api/{type}s/{owner}/{name}/preupload/{rev}     "lfs" for files .gitattributes sends to LFS, binary
                                                         files and files over 10 MiB, as the Hub; else "regular"
    POST /api/{type}s/{owner}/{name}/commit/{rev}        NDJSON: header, file (base64), lfsFile (a pointer to an
                                                         uploaded object), deletedFile, deletedFolder
    GET  /api/{type}s/{owner}/{name}/refs                branches and tags
    POST /api/{type}s/{owner}/{name}/tag/{rev}           create a tag (409 if it exists)
    GET  /api/{type}s/{owner}/{name}[/revision/{rev}]    repo info: sha of the revision, siblings
    GET  /api/{type}s/{owner}/{name}/tree/{rev}[/{path}] file listing (recursive=...), with lfs / xetHash
    HEAD/GET /[{type}s/]{owner}/{name}/resolve/{rev}/{path}   file metadata / bytes at a revision; for a large
                                                         file X-Linked-Size / X-Linked-Etag (sha256), and the
                                                         Xet hash with its token route (X-Xet-Hash, Link xet-auth)

Large files take the path huggingface_hub picks for them. With hf_xet installed (a dependency of
huggingface_hub 1.x on x86_64 and arm64) that is Xet, whatever the server says: the client asks for a token,
chunks and compresses the files itself into xorbs, uploads them and a shard that says how each file is made
of xorb chunk ranges, then commits lfsFile pointers (sha256, size); a download asks for a read token and the
file's reconstruction, then fetches the xorb byte ranges. Without hf_xet (or with HF_HUB_DISABLE_XET=1) it is
git LFS: the batch API, a PUT of each object, a verify call, the same lfsFile pointers. Both are served:

    GET  /api/{type}s/{owner}/{name}/xet-{read|write}-token/{rev}   casUrl, accessToken, exp (JSON, and as
                                                         X-Xet-Cas-Url, X-Xet-Access-Token, X-Xet-Token-Expiration)
    GET  /cas/v1/chunks/{prefix}/{hash}                  global dedupe: 404, nothing to dedupe against
    POST /cas/v1/xorb-grants/default/{hash}              an upload grant (201 {id, method, url, headers}; 200 if
                                                         the xorb exists), for a length and CRC-64/NVME
    PUT  /cas/grant-uploads/{id}                         the xorb's bytes (length and checksum checked)
    POST /cas/v1/xorb-commits/default/{hash}/grant/{id}  store the granted xorb (404: nothing was uploaded)
    POST /cas/v1/xorbs/default/{hash}                    the older direct upload (clients fall back to it)
    POST /v1/telemetry                                   hf_xet's transfer reports (kept, 204)
    POST /cas/v2/shards, /cas/v1/shards                  register the files a shard describes; each file is
                                                         rebuilt from its xorbs (LZ4 / byte-grouped LZ4 chunks)
                                                         and must match the sha256 the shard records
    GET  /cas/v2/reconstructions/{file}, /cas/v1/...     terms and the xorb byte ranges to fetch (Range: aware)
    GET  /cas/fetch/{xorb}                               those byte ranges (206, multipart/byteranges for several)
    POST /{prefix}{owner}/{name}.git/info/lfs/objects/batch   LFS: upload actions (none for a known object)
    PUT  /lfs/objects/{oid}, POST /lfs/verify/{oid}      the object's bytes (sha256 checked) and its verify

A file committed through either path is kept once, by sha256, and downloads through either: a client with
hf_xet fetches a Xet-backed file through the reconstruction API, one without gets the bytes from resolve.

Repos live in memory as git-like commits: each commit is an immutable snapshot (path -> bytes, or an
LfsFile pointer) with a 40-hex sha and a parent; branches and tags point at commits. Errors carry the
X-Error-Code headers (RepoNotFound, RevisionNotFound, EntryNotFound) that huggingface_hub maps to its
exception classes. Every request is logged (method, path) in ``state.requests``, so that a test can assert
which path a transfer took.

The server binds 127.0.0.1 on a free port, serves from a daemon thread, and stops by itself after
``lifetime_s`` seconds (or when the ``with`` block / the test fixture ends).
"""

from __future__ import annotations

import base64
import fnmatch
import hashlib
import ipaddress
import json
import socket
import struct
import threading
import time
import uuid
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from urllib.parse import parse_qs, unquote, urlsplit

MAX_BODY = 256 * 1024 * 1024
REPO_TYPES = {"datasets": "dataset", "models": "model", "spaces": "space"}
URL_PREFIX = {"dataset": "datasets/", "model": "", "space": "spaces/"}
# The large-file patterns of a new repo (a subset of the Hub's default .gitattributes).
LFS_PATTERNS = ("*.parquet", "*.arrow", "*.mp4", "*.safetensors", "*.pt", "*.pth", "*.bin", "*.ckpt", "*.npy",
                "*.npz", "*.pkl", "*.zip", "*.tar", "*.gz", "*.png", "*.jpg", "*.jpeg", "*.zst")
GITATTRIBUTES = "".join(f"{p} filter=lfs diff=lfs merge=lfs -text\n" for p in LFS_PATTERNS).encode()
LFS_SIZE_LIMIT = 10 * 1024 * 1024  # the Hub refuses regular (non-LFS) files over 10 MiB
XET_TOKEN_LIFETIME_S = 3600


@dataclass(frozen=True)
class LfsFile:
    """A file of a commit stored as a large file: the git LFS pointer (sha256, size) and, when it came
    through Xet, the Xet file hash (API hex) that its reconstruction is found by."""

    sha256: str
    size: int
    xet_hash: str | None = None

    def pointer(self) -> bytes:
        return (f"version https://git-lfs.github.com/spec/v1\noid sha256:{self.sha256}\nsize {self.size}\n"
                ).encode()


def blob_size(blob) -> int:
    return blob.size if isinstance(blob, LfsFile) else len(blob)


def blob_oid(blob) -> str:
    """The git blob sha of a file as git stores it (an LFS file: its pointer)."""
    return git_blob_sha(blob.pointer() if isinstance(blob, LfsFile) else blob)


# --- Xet objects (https://huggingface.co/docs/xet): hashes, LZ4 frames, xorbs, shards ----------------------
def xet_hex(raw: bytes) -> str:
    """A 32-byte Xet hash as the API writes it: each 8-byte word as a little-endian u64 in hex."""
    return "".join(f"{int.from_bytes(raw[i:i + 8], 'little'):016x}" for i in range(0, 32, 8))


def _crc64_nvme_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x9A6C9329AC4BC9B5 if crc & 1 else crc >> 1  # 0xAD93D23594C93659 reflected
        table.append(crc)
    return table


_CRC64_NVME = _crc64_nvme_table()


def crc64_nvme(data: bytes) -> int:
    """CRC-64/NVME (the checksum an Xet upload grant is asked for): reflected, init and xorout all ones."""
    crc, table = 0xFFFFFFFFFFFFFFFF, _CRC64_NVME
    for byte in data:
        crc = table[(crc ^ byte) & 0xFF] ^ (crc >> 8)
    return crc ^ 0xFFFFFFFFFFFFFFFF


def lz4_frame_decompress(data: bytes) -> bytes:
    """Decode one LZ4 frame (the format lz4_flex's FrameEncoder writes): header, blocks, end mark."""
    if len(data) < 7 or int.from_bytes(data[:4], "little") != 0x184D2204:
        raise ValueError("not an LZ4 frame")
    flg = data[4]
    block_checksums, has_size, content_checksum, has_dict = flg & 0x10, flg & 0x08, flg & 0x04, flg & 0x01
    pos = 6 + (8 if has_size else 0) + (4 if has_dict else 0) + 1  # FLG, BD, [size], [dict id], header checksum
    out = bytearray()
    while True:
        size = int.from_bytes(data[pos:pos + 4], "little")
        pos += 4
        if size == 0:
            break
        block = data[pos:pos + (size & 0x7FFFFFFF)]
        pos += size & 0x7FFFFFFF
        if size & 0x80000000:
            out += block  # stored uncompressed
        else:
            _lz4_block(block, out)  # matches may reach into earlier blocks (linked mode): one output buffer
        if block_checksums:
            pos += 4
    if content_checksum:
        pos += 4
    return bytes(out)


def _lz4_block(src: bytes, out: bytearray) -> None:
    i, n = 0, len(src)
    while i < n:
        token = src[i]
        i += 1
        length = token >> 4
        if length == 15:
            while True:
                b = src[i]
                i += 1
                length += b
                if b != 255:
                    break
        out += src[i:i + length]
        i += length
        if i >= n:  # the last sequence holds literals only
            break
        offset = src[i] | (src[i + 1] << 8)
        i += 2
        match = token & 15
        if match == 15:
            while True:
                b = src[i]
                i += 1
                match += b
                if b != 255:
                    break
        match += 4
        start = len(out) - offset
        if offset <= 0 or start < 0:
            raise ValueError("LZ4 match before the start of the output")
        if match <= offset:
            out += out[start:start + match]
        else:  # overlapping: the last `offset` bytes repeat
            pattern = bytes(out[start:])
            out += (pattern * (match // offset + 1))[:match]


def xorb_chunks(xorb: bytes) -> list[tuple[int, int, int, int]]:
    """(byte start, byte end, compression, uncompressed size) of each chunk of a serialized xorb: 8-byte chunk
    headers (version 0, compressed size u24, scheme u8, uncompressed size u24), then the data; the footer
    (XETBLOB ident ... its length as the last u32) is left out."""
    end = len(xorb)
    if end >= 4:
        info_length = int.from_bytes(xorb[-4:], "little")
        footer = end - 4 - info_length
        if 0 <= footer and xorb[footer:footer + 7] == b"XETBLOB":
            end = footer
    chunks, pos = [], 0
    while pos < end:
        if end - pos < 8 or xorb[pos] != 0:
            raise ValueError(f"bad xorb chunk header at byte {pos}")
        compressed = int.from_bytes(xorb[pos + 1:pos + 4], "little")
        scheme = xorb[pos + 4]
        uncompressed = int.from_bytes(xorb[pos + 5:pos + 8], "little")
        chunks.append((pos, pos + 8 + compressed, scheme, uncompressed))
        pos += 8 + compressed
    return chunks


def xorb_chunk_data(xorb: bytes, chunk: tuple[int, int, int, int]) -> bytes:
    """The uncompressed bytes of one chunk (schemes: 0 none, 1 LZ4, 2 byte-grouped-by-4 then LZ4)."""
    start, end, scheme, size = chunk
    body = xorb[start + 8:end]
    if scheme == 0:
        data = body
    elif scheme == 1:
        data = lz4_frame_decompress(body)
    elif scheme == 2:
        grouped = lz4_frame_decompress(body)
        out, pos = bytearray(len(grouped)), 0
        for g in range(4):  # group g holds bytes g, g + 4, g + 8, ...
            count = len(range(g, len(grouped), 4))
            out[g::4] = grouped[pos:pos + count]
            pos += count
        data = bytes(out)
    else:
        raise ValueError(f"unknown chunk compression scheme {scheme}")
    if len(data) != size:
        raise ValueError(f"chunk unpacks to {len(data)} bytes, its header says {size}")
    return data


SHARD_FILE_VERIFICATION = 1 << 31
SHARD_FILE_METADATA_EXT = 1 << 30


def shard_files(shard: bytes) -> list[dict]:
    """The files a shard's File Info section describes: {hash (API hex), sha256 (hex or None), terms: [(xorb
    hash, chunk start, chunk end, unpacked bytes)]}, read up to the bookend."""
    if len(shard) < 48 or struct.unpack_from("<Q", shard, 32)[0] != 2:
        raise ValueError("not a version-2 MDB shard")
    files, pos = [], 48
    while True:
        if pos + 48 > len(shard):
            raise ValueError("shard ends inside its File Info section")
        file_hash = shard[pos:pos + 32]
        flags, count = struct.unpack_from("<II", shard, pos + 32)
        pos += 48
        if file_hash == b"\xff" * 32:
            break
        terms = []
        for _ in range(count):
            xorb = shard[pos:pos + 32]
            _, unpacked, first, last = struct.unpack_from("<IIII", shard, pos + 32)
            terms.append((xet_hex(xorb), first, last, unpacked))
            pos += 48
        if flags & SHARD_FILE_VERIFICATION:
            pos += 48 * count
        sha256 = None
        if flags & SHARD_FILE_METADATA_EXT:
            sha256 = xet_hex(shard[pos:pos + 32])  # stored as a Xet hash: the same word order
            pos += 48
        files.append({"hash": xet_hex(file_hash), "sha256": sha256, "terms": terms})
    return files




def git_blob_sha(data: bytes) -> str:
    return hashlib.sha1(b"blob %d\0" % len(data) + data).hexdigest()


@dataclass(frozen=True)
class Commit:
    sha: str
    parent: str | None
    message: str
    files: dict  # path -> bytes, or an LfsFile (never mutated once the commit exists)
    created: float


@dataclass
class Repo:
    repo_type: str
    repo_id: str
    private: bool
    commits: dict = field(default_factory=dict)  # sha -> Commit
    branches: dict = field(default_factory=dict)  # name -> sha
    tags: dict = field(default_factory=dict)  # name -> sha

    def resolve(self, revision: str) -> Commit | None:
        if revision in self.branches:
            return self.commits[self.branches[revision]]
        if revision in self.tags:
            return self.commits[self.tags[revision]]
        for prefix in ("refs/heads/", "refs/tags/"):
            if revision.startswith(prefix):
                return self.resolve(revision[len(prefix):])
        if len(revision) >= 7 and all(c in "0123456789abcdef" for c in revision):
            matches = [c for sha, c in self.commits.items() if sha.startswith(revision)]
            if len(matches) == 1:
                return matches[0]
        return None


class HubError(Exception):
    def __init__(self, status: int, message: str, code: str | None = None, extra: dict | None = None):
        super().__init__(message)
        self.status, self.message, self.code, self.extra = status, message, code, extra or {}


class HubState:
    """The repos, guarded by one lock; every request is also logged as (method, path)."""

    def __init__(self):
        self.lock = threading.RLock()
        self.repos: dict[tuple[str, str], Repo] = {}
        self.requests: list[tuple[str, str]] = []
        self.unhandled: list[tuple[str, str]] = []
        self._counter = 0
        self.fail_next: dict[str, int] = {}  # route name -> status code to answer once (fault injection)
        # large-file storage, shared by all repos as the Hub's is: objects by sha256 (LFS uploads and files
        # rebuilt from Xet), xorbs by hash, Xet files by file hash (their terms), and sha256 -> Xet file hash
        self.objects: dict[str, bytes] = {}
        self.xorbs: dict[str, bytes] = {}
        self.xet_files: dict[str, dict] = {}
        self.xet_by_sha256: dict[str, str] = {}
        self.tokens: dict[str, str] = {}  # Xet access token -> "read" | "write"
        self.grants: dict[str, dict] = {}  # Xet upload grant id -> {xorb, length, checksum, data}
        self.telemetry: list[bytes] = []  # what hf_xet reports about its transfers
        self.errors: list[tuple[str, str, int, str]] = []  # (method, path, status, message) of each error answer

    def new_sha(self, *parts: str) -> str:
        self._counter += 1
        text = "\0".join([str(self._counter), str(time.time_ns()), *parts])
        return hashlib.sha1(text.encode()).hexdigest()

    def repo(self, repo_type: str, repo_id: str) -> Repo:
        repo = self.repos.get((repo_type, repo_id))
        if repo is None:
            raise HubError(404, f"Repository Not Found for {repo_type} {repo_id}", "RepoNotFound")
        return repo

    def create_repo(self, repo_type: str, repo_id: str, private: bool) -> tuple[Repo, bool]:
        with self.lock:
            if (repo_type, repo_id) in self.repos:
                return self.repos[(repo_type, repo_id)], False
            repo = Repo(repo_type=repo_type, repo_id=repo_id, private=private)
            sha = self.new_sha(repo_type, repo_id, "initial commit")
            repo.commits[sha] = Commit(sha, None, "initial commit", {".gitattributes": GITATTRIBUTES}, time.time())
            repo.branches["main"] = sha
            self.repos[(repo_type, repo_id)] = repo
            return repo, True

    def commit(self, repo: Repo, branch: str, message: str, parent_commit: str | None,
               additions: dict, deletions: list[tuple[str, bool]]) -> Commit:
        with self.lock:
            if branch not in repo.branches:
                raise HubError(404, f"Invalid rev id: {branch}", "RevisionNotFound")
            head = repo.commits[repo.branches[branch]]
            if parent_commit is not None and parent_commit != head.sha:
                raise HubError(412, f"A commit has happened since {parent_commit}: {branch} is at {head.sha}")
            files = dict(head.files)
            for path, is_folder in deletions:
                if is_folder:
                    prefix = path.rstrip("/") + "/"
                    doomed = [p for p in files if p.startswith(prefix)]
                    if not doomed:
                        raise HubError(404, f"A folder with this name doesn't exist: {path}", "EntryNotFound")
                    for p in doomed:
                        del files[p]
                else:
                    if path not in files:
                        raise HubError(404, f"A file with this name doesn't exist: {path}", "EntryNotFound")
                    del files[path]
            files.update(additions)
            sha = self.new_sha(repo.repo_id, head.sha, message, *sorted(files))
            commit = Commit(sha, head.sha, message, files, time.time())
            repo.commits[sha] = commit
            repo.branches[branch] = sha
            return commit


def _repo_info(repo: Repo, commit: Commit) -> dict:
    return {
        "_id": hashlib.sha1(repo.repo_id.encode()).hexdigest()[:24],
        "id": repo.repo_id,
        "author": repo.repo_id.split("/")[0],
        "sha": commit.sha,
        "private": repo.private,
        "gated": False,
        "disabled": False,
        "downloads": 0,
        "likes": 0,
        "tags": [],
        "lastModified": time.strftime("%Y-%m-%dT%H:%M:%S.000Z", time.gmtime(commit.created)),
        "createdAt": time.strftime("%Y-%m-%dT%H:%M:%S.000Z", time.gmtime(min(c.created for c in repo.commits.values()))),
        "siblings": [{"rfilename": p} for p in sorted(commit.files)],
    }


def _tree(commit: Commit, path: str, recursive: bool) -> list[dict]:
    prefix = path.strip("/")
    prefix = prefix + "/" if prefix else ""
    if prefix and not any(p.startswith(prefix) for p in commit.files):
        raise HubError(404, f"Entry not found: {path}", "EntryNotFound")
    entries: dict[str, dict] = {}
    for file_path in sorted(commit.files):
        if not file_path.startswith(prefix):
            continue
        rest = file_path[len(prefix):]
        parts = rest.split("/")
        # every folder between prefix and the file
        for depth in range(1, len(parts)):
            if not recursive and depth > 1:
                break
            folder = prefix + "/".join(parts[:depth])
            entries.setdefault(folder, {"type": "directory", "path": folder,
                                        "oid": hashlib.sha1(folder.encode()).hexdigest(), "size": 0})
        if recursive or len(parts) == 1:
            blob = commit.files[file_path]
            entry = {"type": "file", "path": file_path, "size": blob_size(blob), "oid": blob_oid(blob)}
            if isinstance(blob, LfsFile):
                entry["lfs"] = {"oid": blob.sha256, "size": blob.size, "pointerSize": len(blob.pointer())}
                if blob.xet_hash:
                    entry["xetHash"] = blob.xet_hash
            entries[file_path] = entry
    return [entries[k] for k in sorted(entries)]


class _Handler(BaseHTTPRequestHandler):
    server_version = "vt-loopback-hub/1.0"
    protocol_version = "HTTP/1.1"
    timeout = 30  # seconds a connection may stay idle: keeps a stuck client from pinning a thread

    # --- plumbing ---
    def setup(self):
        super().setup()
        # headers and body go out in separate writes: without TCP_NODELAY, Nagle + delayed ACK stall each
        # keep-alive response by ~40 ms on loopback
        self.connection.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    @property
    def state(self) -> HubState:
        return self.server.state  # type: ignore[attr-defined]

    @property
    def base_url(self) -> str:
        return self.server.base_url  # type: ignore[attr-defined]

    def log_message(self, format, *args):  # noqa: A002  (quiet)
        pass

    def _body(self) -> bytes:
        self._body_read = True
        length = int(self.headers.get("Content-Length") or 0)
        if length > MAX_BODY:
            raise HubError(413, f"request body of {length} bytes is over the {MAX_BODY} byte limit")
        if self.headers.get("Transfer-Encoding", "").lower() == "chunked":
            chunks = []
            total = 0
            while True:
                size = int(self.rfile.readline().strip() or b"0", 16)
                if size == 0:
                    self.rfile.readline()
                    break
                total += size
                if total > MAX_BODY:
                    raise HubError(413, "request body too large")
                chunks.append(self.rfile.read(size))
                self.rfile.readline()
            return b"".join(chunks)
        return self.rfile.read(length) if length else b""

    def _json_body(self) -> dict:
        body = self._body()
        try:
            return json.loads(body or b"{}")
        except json.JSONDecodeError as exc:
            raise HubError(400, f"invalid JSON body: {exc}") from None

    def _send(self, status: int, payload=None, *, headers: dict | None = None, raw: bytes | None = None,
              head_only: bool = False, content_type: str = "application/json") -> None:
        data = raw if raw is not None else (b"" if payload is None else json.dumps(payload).encode())
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(data)))
        for key, value in (headers or {}).items():
            self.send_header(key, value)
        self.end_headers()
        if not head_only:
            self.wfile.write(data)

    def _error(self, exc: HubError, head_only: bool = False) -> None:
        with self.state.lock:
            self.state.errors.append((self.command, urlsplit(self.path).path, exc.status, exc.message))
        headers = {"X-Error-Message": exc.message.encode("ascii", "replace").decode()}
        if exc.code:
            headers["X-Error-Code"] = exc.code
        self._send(exc.status, {"error": exc.message, **exc.extra}, headers=headers, head_only=head_only)

    def _dispatch(self, method: str) -> None:
        split = urlsplit(self.path)
        query = parse_qs(split.query)
        raw_parts = split.path.split("/")[1:]
        with self.state.lock:
            self.state.requests.append((method, split.path))
        head_only = method == "HEAD"
        self._body_read = False
        try:
            if method in ("GET", "HEAD") and raw_parts and raw_parts[0] != "api" and "resolve" in raw_parts[2:4]:
                self._resolve(raw_parts, head_only, method)
                return
            if method == "POST" and split.path == "/v1/telemetry":
                body = self._body()
                with self.state.lock:
                    self.state.telemetry.append(body)
                return self._send(204)
            if raw_parts and raw_parts[0] == "cas":
                return self._cas(method, [unquote(p) for p in raw_parts[1:]])
            if raw_parts and raw_parts[0] == "lfs":
                return self._lfs_object(method, [unquote(p) for p in raw_parts[1:]])
            if method == "POST" and split.path.endswith(".git/info/lfs/objects/batch"):
                return self._lfs_batch(split.path)
            if not raw_parts or raw_parts[0] != "api":
                raise HubError(404, f"no route for {method} {split.path}")
            parts = [unquote(p) for p in raw_parts[1:]]
            if method == "POST" and parts == ["repos", "create"]:
                return self._create_repo()
            if method == "POST" and parts == ["validate-yaml"]:
                return self._validate_yaml()
            if len(parts) >= 3 and parts[0] in REPO_TYPES:
                repo_type = REPO_TYPES[parts[0]]
                repo_id = f"{parts[1]}/{parts[2]}"
                rest = parts[3:]
                # revisions and paths arrive URL-quoted (a '/' in a revision as %2F): use the raw parts
                raw_rest = raw_parts[4:]
                if method == "GET" and not rest:
                    return self._info(repo_type, repo_id, "main")
                if method == "GET" and rest[0] == "revision" and len(rest) >= 2:
                    return self._info(repo_type, repo_id, unquote("/".join(raw_rest[1:])))
                if method == "GET" and rest == ["refs"]:
                    return self._refs(repo_type, repo_id)
                if method == "GET" and rest[0] == "tree" and len(rest) >= 2:
                    recursive = query.get("recursive", ["false"])[0].lower() in ("1", "true")
                    return self._tree(repo_type, repo_id, unquote(raw_rest[1]),
                                      unquote("/".join(raw_rest[2:])), recursive)
                if method == "POST" and rest[0] == "preupload" and len(rest) == 2:
                    return self._preupload(repo_type, repo_id, rest[1])
                if method == "POST" and rest[0] == "commit" and len(rest) == 2:
                    return self._commit(repo_type, repo_id, rest[1])
                if method == "POST" and rest[0] == "tag" and len(rest) == 2:
                    return self._create_tag(repo_type, repo_id, rest[1])
                if method == "GET" and rest[0] in ("xet-read-token", "xet-write-token") and len(rest) >= 2:
                    return self._xet_token(repo_type, repo_id, rest[0].split("-")[1], unquote("/".join(raw_rest[1:])))
            raise HubError(404, f"no route for {method} {split.path}")
        except HubError as exc:
            if exc.message.startswith("no route"):
                with self.state.lock:
                    self.state.unhandled.append((method, split.path))
            self._drain()
            self._error(exc, head_only=head_only)
        except Exception as exc:  # a bug here must show up as a 500, not a hung client
            self._drain()
            self._error(HubError(500, f"loopback hub error: {type(exc).__name__}: {exc}"), head_only=head_only)

    def _drain(self) -> None:
        """Read a request body an error left unread: on a kept-alive connection it would be taken for the
        next request."""
        if not self._body_read:
            try:
                self._body()
            except HubError:
                self.close_connection = True

    def do_GET(self):  # noqa: N802
        self._dispatch("GET")

    def do_HEAD(self):  # noqa: N802
        self._dispatch("HEAD")

    def do_POST(self):  # noqa: N802
        self._dispatch("POST")

    def do_PUT(self):  # noqa: N802
        self._dispatch("PUT")

    def do_DELETE(self):  # noqa: N802
        self._dispatch("DELETE")

    def _maybe_fail(self, route: str) -> None:
        with self.state.lock:
            status = self.state.fail_next.pop(route, None)
        if status is not None:
            raise HubError(status, f"injected failure of {route}")

    # --- routes ---
    def _create_repo(self) -> None:
        body = self._json_body()
        self._maybe_fail("create_repo")
        name, org = body.get("name"), body.get("organization")
        repo_type = body.get("type") or "model"
        if not name or repo_type not in URL_PREFIX:
            raise HubError(400, f"bad create request {body!r}")
        repo_id = f"{org}/{name}" if org else f"user/{name}"
        private = body.get("private") or body.get("visibility") == "private"
        _, created = self.state.create_repo(repo_type, repo_id, bool(private))
        url = f"{self.base_url}/{URL_PREFIX[repo_type]}{repo_id}"
        if not created:
            raise HubError(409, "You already created this repo", extra={"url": url})
        self._send(200, {"url": url, "name": repo_id, "id": hashlib.sha1(repo_id.encode()).hexdigest()[:24]})

    def _validate_yaml(self) -> None:
        import yaml

        body = self._json_body()
        content = body.get("content", "")
        errors = []
        if content.startswith("---"):
            end = content.find("\n---", 3)
            if end < 0:
                errors.append({"message": "front matter is not closed by '---'"})
            else:
                try:
                    data = yaml.safe_load(content[3:end])
                    if data is not None and not isinstance(data, dict):
                        errors.append({"message": "front matter is not a mapping"})
                except yaml.YAMLError as exc:
                    errors.append({"message": f"invalid YAML: {exc}"})
        if errors:
            self._send(400, {"errors": errors, "warnings": []})
        else:
            self._send(200, {"errors": [], "warnings": []})

    def _info(self, repo_type: str, repo_id: str, revision: str) -> None:
        with self.state.lock:
            repo = self.state.repo(repo_type, repo_id)
            commit = repo.resolve(revision)
            if commit is None:
                raise HubError(404, f"Invalid rev id: {revision}", "RevisionNotFound")
            info = _repo_info(repo, commit)
        self._send(200, info)

    def _refs(self, repo_type: str, repo_id: str) -> None:
        with self.state.lock:
            repo = self.state.repo(repo_type, repo_id)
            payload = {
                "branches": [{"name": n, "ref": f"refs/heads/{n}", "targetCommit": s} for n, s in sorted(repo.branches.items())],
                "tags": [{"name": n, "ref": f"refs/tags/{n}", "targetCommit": s} for n, s in sorted(repo.tags.items())],
                "converts": [],
                "pullRequests": [],
            }
        self._send(200, payload)

    def _tree(self, repo_type: str, repo_id: str, revision: str, path: str, recursive: bool) -> None:
        with self.state.lock:
            repo = self.state.repo(repo_type, repo_id)
            commit = repo.resolve(revision)
            if commit is None:
                raise HubError(404, f"Invalid rev id: {revision}", "RevisionNotFound")
            entries = _tree(commit, path, recursive)
        self._send(200, entries)

    def _preupload(self, repo_type: str, repo_id: str, revision: str) -> None:
        body = self._json_body()
        self._maybe_fail("preupload")
        with self.state.lock:
            repo = self.state.repo(repo_type, repo_id)
            if revision not in repo.branches:
                raise HubError(404, f"Invalid rev id: {revision}", "RevisionNotFound")
            patterns = _lfs_patterns(repo.commits[repo.branches[revision]].files.get(".gitattributes", b""))
        files = []
        for f in body.get("files", []):
            sample = base64.b64decode(f.get("sample") or "")
            large = (any(fnmatch.fnmatch(f["path"], pat) or fnmatch.fnmatch(f["path"].rsplit("/", 1)[-1], pat)
                         for pat in patterns)
                     or int(f.get("size") or 0) > LFS_SIZE_LIMIT or b"\0" in sample)
            files.append({"path": f["path"], "uploadMode": "lfs" if large else "regular", "shouldIgnore": False})
        self._send(200, {"files": files, "commitOid": repo.branches[revision]})

    def _commit(self, repo_type: str, repo_id: str, revision: str) -> None:
        body = self._body()
        self._maybe_fail("commit")
        header = None
        additions: dict[str, bytes] = {}
        deletions: list[tuple[str, bool]] = []
        for line in body.splitlines():
            if not line.strip():
                continue
            try:
                item = json.loads(line)
            except json.JSONDecodeError as exc:
                raise HubError(400, f"invalid NDJSON line: {exc}") from None
            key, value = item.get("key"), item.get("value") or {}
            if key == "header":
                header = value
            elif key == "file":
                if value.get("encoding") != "base64":
                    raise HubError(400, f"unsupported file encoding {value.get('encoding')!r}")
                additions[value["path"]] = base64.b64decode(value["content"])
            elif key in ("deletedFile", "deletedFolder"):
                deletions.append((value["path"], key == "deletedFolder"))
            elif key == "lfsFile":
                if value.get("algo", "sha256") != "sha256":
                    raise HubError(400, f"unsupported LFS hash {value.get('algo')!r}")
                oid = value.get("oid", "")
                with self.state.lock:
                    data = self.state.objects.get(oid)
                    xet_hash = self.state.xet_by_sha256.get(oid)
                if data is None:  # as the Hub: a pointer to an object nobody uploaded is refused
                    raise HubError(422, f"LFS object {oid} of {value.get('path')!r} was never uploaded")
                if value.get("size") is not None and int(value["size"]) != len(data):
                    raise HubError(422, f"LFS object {oid} has {len(data)} bytes, the commit says {value['size']}")
                additions[value["path"]] = LfsFile(oid, len(data), xet_hash)
            else:
                raise HubError(400, f"unknown commit operation {key!r}")
        if header is None:
            raise HubError(400, "commit has no header line")
        for path in additions:
            if path.startswith("/") or ".." in path.split("/"):
                raise HubError(400, f"bad path {path!r}")
        with self.state.lock:
            repo = self.state.repo(repo_type, repo_id)
            message = header.get("summary") or "commit"
            if header.get("description"):
                message += "\n\n" + header["description"]
            commit = self.state.commit(repo, revision, message, header.get("parentCommit"), additions, deletions)
        url = f"{self.base_url}/{URL_PREFIX[repo_type]}{repo_id}/commit/{commit.sha}"
        self._send(200, {"success": True, "commitOid": commit.sha, "commitUrl": url, "pullRequestUrl": None})

    def _create_tag(self, repo_type: str, repo_id: str, revision: str) -> None:
        body = self._json_body()
        self._maybe_fail("create_tag")
        tag = body.get("tag")
        if not tag:
            raise HubError(400, "no tag name")
        with self.state.lock:
            repo = self.state.repo(repo_type, repo_id)
            commit = repo.resolve(revision)
            if commit is None:
                raise HubError(404, f"Invalid rev id: {revision}", "RevisionNotFound")
            if tag in repo.tags or tag in repo.branches:
                raise HubError(409, f"Tag reference refs/tags/{tag} already exists")
            repo.tags[tag] = commit.sha
        self._send(200, {"name": tag, "ref": f"refs/tags/{tag}", "targetCommit": commit.sha})

    def _resolve(self, raw_parts: list[str], head_only: bool, method: str) -> None:
        if raw_parts[0] in ("datasets", "spaces"):
            repo_type = REPO_TYPES[raw_parts[0]]
            raw_parts = raw_parts[1:]
        else:
            repo_type = "model"
        if len(raw_parts) < 5 or raw_parts[2] != "resolve":
            raise HubError(404, f"no route for {method} {self.path}")
        repo_id = f"{unquote(raw_parts[0])}/{unquote(raw_parts[1])}"
        revision = unquote(raw_parts[3])
        filename = unquote("/".join(raw_parts[4:]))
        with self.state.lock:
            repo = self.state.repo(repo_type, repo_id)
            commit = repo.resolve(revision)
            if commit is None:
                raise HubError(404, f"Invalid rev id: {revision}", "RevisionNotFound")
            data = commit.files.get(filename)
            lfs = data if isinstance(data, LfsFile) else None
            if lfs is not None:
                data = self.state.objects[lfs.sha256]
        if data is None:
            exc = HubError(404, f"Entry not found: {filename}", "EntryNotFound")
            headers = {"X-Error-Code": "EntryNotFound", "X-Error-Message": exc.message, "X-Repo-Commit": commit.sha}
            self._send(404, {"error": exc.message}, headers=headers, head_only=head_only)
            return
        headers = {"X-Repo-Commit": commit.sha, "ETag": f'"{git_blob_sha(data)}"', "Accept-Ranges": "bytes"}
        if lfs is not None:  # what the Hub sends for a large file: its sha256 and size, and where Xet finds it
            headers.update({"ETag": f'"{lfs.sha256}"', "X-Linked-Etag": f'"{lfs.sha256}"',
                            "X-Linked-Size": str(lfs.size)})
            if lfs.xet_hash:
                token_url = f"{self.base_url}/api/{repo_type}s/{repo_id}/xet-read-token/{commit.sha}"
                headers.update({"X-Xet-Hash": lfs.xet_hash, "Link": f'<{token_url}>; rel="xet-auth"'})
        status = 200
        range_header = self.headers.get("Range")
        if range_header and range_header.startswith("bytes=") and not head_only:
            start_text, _, end_text = range_header[len("bytes="):].partition("-")
            start = int(start_text or 0)
            end = int(end_text) if end_text else len(data) - 1
            headers["Content-Range"] = f"bytes {start}-{end}/{len(data)}"
            data = data[start:end + 1]
            status = 206
        self._send(status, headers=headers, raw=data, head_only=head_only, content_type="application/octet-stream")

    # --- large files: Xet (token, CAS) and git LFS ---
    def _xet_token(self, repo_type: str, repo_id: str, scope: str, revision: str) -> None:
        self._maybe_fail("xet_token")
        with self.state.lock:
            repo = self.state.repo(repo_type, repo_id)
            if repo.resolve(revision) is None and revision not in repo.branches:
                raise HubError(404, f"Invalid rev id: {revision}", "RevisionNotFound")
            token = f"xet_{scope}_{uuid.uuid4().hex}"
            self.state.tokens[token] = scope
        expires = int(time.time()) + XET_TOKEN_LIFETIME_S
        cas = f"{self.base_url}/cas"
        # huggingface_hub reads the headers, hf_xet the JSON body: the Hub sends both
        self._send(200, {"accessToken": token, "exp": expires, "casUrl": cas},
                   headers={"X-Xet-Cas-Url": cas, "X-Xet-Access-Token": token,
                            "X-Xet-Token-Expiration": str(expires)})

    def _cas_scope(self, needed: str) -> None:
        auth = self.headers.get("Authorization", "")
        token = auth[len("Bearer "):] if auth.startswith("Bearer ") else ""
        with self.state.lock:
            scope = self.state.tokens.get(token)
        if scope is None:
            raise HubError(401, "no valid Xet access token")
        if needed == "write" and scope != "write":
            raise HubError(403, "this Xet token is read-only")

    def _cas(self, method: str, parts: list[str]) -> None:
        if method == "GET" and len(parts) == 2 and parts[0] == "fetch":
            return self._cas_fetch(parts[1])  # a signed URL in the real service: no bearer token here either
        if method == "GET" and len(parts) == 4 and parts[:2] == ["v1", "chunks"]:
            self._cas_scope("read")  # global deduplication: this CAS offers nothing to deduplicate against
            raise HubError(404, f"chunk {parts[3]} is not known to global deduplication")
        if method == "POST" and len(parts) == 4 and parts[:3] == ["v1", "xorb-grants", "default"]:
            self._cas_scope("write")
            body = self._json_body()
            checksum = body.get("checksum") or {}
            if checksum.get("algo") != "crc64nvme" or not isinstance(body.get("length"), int):
                raise HubError(400, f"a grant needs a length and a crc64nvme checksum, got {body!r}")
            with self.state.lock:
                if parts[3] in self.state.xorbs:
                    return self._send(200, {})  # nothing to upload
                grant = uuid.uuid4().hex
                self.state.grants[grant] = {"xorb": parts[3], "length": body["length"],
                                            "checksum": int(checksum["value"]), "data": None}
            return self._send(201, {"id": grant, "method": "PUT", "url": f"{self.base_url}/cas/grant-uploads/{grant}",
                                    "headers": {"Content-Type": "application/octet-stream"}})
        if method == "PUT" and len(parts) == 2 and parts[0] == "grant-uploads":  # the grant authorizes it
            self._maybe_fail("xorb")
            body = self._body()
            with self.state.lock:
                grant = self.state.grants.get(parts[1])
            if grant is None:
                raise HubError(403, "no such upload grant")
            if len(body) != grant["length"] or crc64_nvme(body) != grant["checksum"]:
                raise HubError(400, "the upload does not have the granted length and checksum")
            grant["data"] = body
            return self._send(200, {})
        if method == "POST" and len(parts) == 6 and parts[:3] == ["v1", "xorb-commits", "default"] \
                and parts[4] == "grant":
            self._cas_scope("write")
            with self.state.lock:
                grant = self.state.grants.get(parts[5])
            if grant is None or grant["data"] is None or grant["xorb"] != parts[3]:
                raise HubError(404, "nothing was uploaded under this grant")
            return self._store_xorb(parts[3], grant["data"])
        if method == "POST" and len(parts) == 4 and parts[:3] == ["v1", "xorbs", "default"]:
            self._cas_scope("write")
            self._maybe_fail("xorb")
            return self._store_xorb(parts[3], self._body())
        if method == "POST" and parts in (["v1", "shards"], ["v2", "shards"]):
            self._cas_scope("write")
            self._maybe_fail("shard")
            self._register_shard(self._body())
            if parts[0] == "v1":
                return self._send(200, {"result": 1})
            events = [{"type": "validating", "verified": 1, "total": 1}, {"type": "committing", "stage": "syncing"},
                      {"type": "result"}]
            return self._send(200, raw="".join(json.dumps(e) + "\n" for e in events).encode(),
                              content_type="application/x-ndjson")
        if method == "GET" and len(parts) == 3 and parts[0] in ("v1", "v2") and parts[1] == "reconstructions":
            self._cas_scope("read")
            return self._reconstruction(parts[0], parts[2])
        raise HubError(404, f"no route for {method} /cas/{'/'.join(parts)}")

    def _store_xorb(self, xorb_hash: str, body: bytes) -> None:
        try:
            xorb_chunks(body)
        except ValueError as exc:
            raise HubError(400, f"malformed xorb {xorb_hash}: {exc}") from None
        with self.state.lock:
            inserted = xorb_hash not in self.state.xorbs
            self.state.xorbs.setdefault(xorb_hash, body)
        self._send(200, {"was_inserted": inserted})

    def _register_shard(self, shard: bytes) -> None:
        """Rebuild every file the shard describes from the uploaded xorbs and keep it by its sha256."""
        try:
            files = shard_files(shard)
        except (ValueError, struct.error) as exc:
            raise HubError(400, f"malformed shard: {exc}") from None
        for f in files:
            if f["sha256"] is None:
                raise HubError(400, "a shard for a git repo must give each file's sha256 (metadata extension)")
            data = bytearray()
            with self.state.lock:
                for xorb_hash, first, last, unpacked in f["terms"]:
                    xorb = self.state.xorbs.get(xorb_hash)
                    if xorb is None:
                        raise HubError(400, f"the shard references xorb {xorb_hash}, which was not uploaded")
                    chunks = xorb_chunks(xorb)
                    if not 0 <= first < last <= len(chunks):
                        raise HubError(400, f"chunks {first}..{last} of xorb {xorb_hash}: it has {len(chunks)}")
                    term = b"".join(xorb_chunk_data(xorb, c) for c in chunks[first:last])
                    if len(term) != unpacked:
                        raise HubError(400, f"a term of xorb {xorb_hash} unpacks to {len(term)} bytes, not {unpacked}")
                    data += term
            if hashlib.sha256(data).hexdigest() != f["sha256"]:
                raise HubError(400, f"file {f['hash']} does not rebuild to its sha256 {f['sha256']}")
            with self.state.lock:
                self.state.objects.setdefault(f["sha256"], bytes(data))
                self.state.xet_files[f["hash"]] = {"terms": f["terms"], "size": len(data)}
                self.state.xet_by_sha256[f["sha256"]] = f["hash"]

    def _reconstruction(self, version: str, file_hash: str) -> None:
        with self.state.lock:
            entry = self.state.xet_files.get(file_hash)
            if entry is None:
                raise HubError(404, f"file {file_hash} is not known")
            pieces = []  # (xorb hash, its chunks, first, last) of each term
            for xorb_hash, first, last, _ in entry["terms"]:
                pieces.append((xorb_hash, xorb_chunks(self.state.xorbs[xorb_hash]), first, last))
        size = entry["size"]
        start, end = 0, size - 1
        range_header = self.headers.get("Range")
        if range_header and range_header.startswith("bytes="):
            first_text, _, last_text = range_header[len("bytes="):].partition("-")
            start = int(first_text or 0)
            end = min(int(last_text), size - 1) if last_text else size - 1
            if start >= size:
                raise HubError(416, f"range start {start} is past the end of the file ({size} bytes)")
        terms, spans, offset, position = [], {}, None, 0
        for xorb_hash, chunks, first, last in pieces:  # keep the chunks that overlap [start, end]
            lo = hi = None
            for index in range(first, last):
                length = chunks[index][3]
                if position + length > start and position <= end:
                    if lo is None:
                        lo = index
                        if offset is None:
                            offset = start - position
                    hi = index + 1
                position += length
            if lo is None:
                continue
            terms.append({"hash": xorb_hash, "unpacked_length": sum(chunks[i][3] for i in range(lo, hi)),
                          "range": {"start": lo, "end": hi}})
            spans.setdefault(xorb_hash, []).append((lo, hi, chunks[lo][0], chunks[hi - 1][1] - 1))
        fetch_url = f"{self.base_url}/cas/fetch"
        if version == "v2":
            xorbs = {h: [{"url": f"{fetch_url}/{h}", "ranges": [
                {"chunks": {"start": lo, "end": hi}, "bytes": {"start": b0, "end": b1}} for lo, hi, b0, b1 in sorted(v)]}]
                for h, v in spans.items()}
            payload = {"offset_into_first_range": offset or 0, "terms": terms, "xorbs": xorbs}
        else:
            payload = {"offset_into_first_range": offset or 0, "terms": terms, "fetch_info": {
                h: [{"range": {"start": lo, "end": hi}, "url": f"{fetch_url}/{h}", "url_range": {"start": b0, "end": b1}}
                    for lo, hi, b0, b1 in sorted(v)] for h, v in spans.items()}}
        self._send(200, payload)

    def _cas_fetch(self, xorb_hash: str) -> None:
        with self.state.lock:
            xorb = self.state.xorbs.get(xorb_hash)
        if xorb is None:
            raise HubError(404, f"xorb {xorb_hash} is not known")
        header = self.headers.get("Range", "")
        if not header.startswith("bytes="):
            return self._send(200, raw=xorb, content_type="application/octet-stream")
        ranges = []
        for part in header[len("bytes="):].split(","):
            a, _, b = part.strip().partition("-")
            ranges.append((int(a), min(int(b), len(xorb) - 1)))
        if len(ranges) == 1:
            a, b = ranges[0]
            return self._send(206, raw=xorb[a:b + 1], content_type="application/octet-stream",
                              headers={"Content-Range": f"bytes {a}-{b}/{len(xorb)}"})
        boundary = uuid.uuid4().hex
        body = bytearray()
        for a, b in ranges:
            body += (f"--{boundary}\r\nContent-Type: application/octet-stream\r\n"
                     f"Content-Range: bytes {a}-{b}/{len(xorb)}\r\n\r\n").encode()
            body += xorb[a:b + 1] + b"\r\n"
        body += f"--{boundary}--\r\n".encode()
        self._send(206, raw=bytes(body), content_type=f"multipart/byteranges; boundary={boundary}")

    def _lfs_batch(self, path: str) -> None:
        body = self._json_body()
        self._maybe_fail("lfs_batch")
        if body.get("operation") != "upload":
            raise HubError(400, f"this hub serves LFS downloads through resolve, not {body.get('operation')!r}")
        if "basic" not in (body.get("transfers") or ["basic"]):
            raise HubError(400, f"no common transfer adapter in {body.get('transfers')}")
        objects = []
        for obj in body.get("objects", []):
            oid, size = obj.get("oid"), obj.get("size")
            entry = {"oid": oid, "size": size, "authenticated": True}
            with self.state.lock:
                known = oid in self.state.objects
            if not known:
                entry["actions"] = {"upload": {"href": f"{self.base_url}/lfs/objects/{oid}"},
                                    "verify": {"href": f"{self.base_url}/lfs/verify/{oid}"}}
            objects.append(entry)
        self._send(200, {"transfer": "basic", "objects": objects, "hash_algo": "sha256"})

    def _lfs_object(self, method: str, parts: list[str]) -> None:
        if method == "PUT" and len(parts) == 2 and parts[0] == "objects":
            self._maybe_fail("lfs_upload")
            data = self._body()
            if hashlib.sha256(data).hexdigest() != parts[1]:
                raise HubError(400, f"the uploaded bytes do not hash to {parts[1]}")
            with self.state.lock:
                self.state.objects.setdefault(parts[1], data)
            return self._send(200, {})
        if method == "POST" and len(parts) == 2 and parts[0] == "verify":
            body = self._json_body()
            with self.state.lock:
                data = self.state.objects.get(parts[1])
            if data is None or len(data) != int(body.get("size", -1)):
                raise HubError(404, f"LFS object {parts[1]} is not stored (or not with that size)")
            return self._send(200, {})
        raise HubError(404, f"no route for {method} /lfs/{'/'.join(parts)}")


def _lfs_patterns(gitattributes: bytes) -> list[str]:
    patterns = []
    for line in (gitattributes.decode("utf-8", "replace") if isinstance(gitattributes, bytes) else "").splitlines():
        fields = line.split()
        if len(fields) >= 2 and "filter=lfs" in fields[1:]:
            patterns.append(fields[0])
    return patterns


class HubServer:
    """``with HubServer() as hub: ...``: a loopback Hub at ``hub.url`` (http://127.0.0.1:PORT)."""

    def __init__(self, lifetime_s: float = 300.0):
        self.state = HubState()
        self.lifetime_s = lifetime_s
        self._httpd: ThreadingHTTPServer | None = None
        self._thread: threading.Thread | None = None
        self._timer: threading.Timer | None = None

    @property
    def url(self) -> str:
        assert self._httpd is not None, "server not started"
        return self._httpd.base_url  # type: ignore[attr-defined]

    def start(self) -> "HubServer":
        httpd = ThreadingHTTPServer(("127.0.0.1", 0), _Handler)
        httpd.daemon_threads = True
        httpd.state = self.state  # type: ignore[attr-defined]
        httpd.base_url = f"http://127.0.0.1:{httpd.server_address[1]}"  # type: ignore[attr-defined]
        self._httpd = httpd
        self._thread = threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.05},
                                        name="loopback-hub", daemon=True)
        self._thread.start()
        self._timer = threading.Timer(self.lifetime_s, self.stop)
        self._timer.daemon = True
        self._timer.start()
        return self

    def stop(self) -> None:
        httpd, self._httpd = self._httpd, None
        if self._timer is not None and self._timer is not threading.current_thread():
            self._timer.cancel()
        if httpd is not None:
            httpd.shutdown()
            httpd.server_close()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5)

    def __enter__(self) -> "HubServer":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # helpers for tests
    def repo(self, repo_id: str, repo_type: str = "dataset") -> Repo:
        return self.state.repo(repo_type, repo_id)

    def fail_next(self, route: str, status: int = 500) -> None:
        """Answer the next request of ``route`` (create_repo, preupload, commit, create_tag) with ``status``."""
        with self.state.lock:
            self.state.fail_next[route] = status


# --- keep tests off the network --------------------------------------------------------------
def _is_loopback(address) -> bool:
    if isinstance(address, (str, bytes)):  # AF_UNIX path
        return True
    host = address[0]
    if host in ("localhost",):
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _guarded_socket_functions(record):
    """(connect, connect_ex, getaddrinfo) that refuse any non-loopback address, calling record(what) first."""
    real_connect = socket.socket.connect
    real_connect_ex = socket.socket.connect_ex
    real_getaddrinfo = socket.getaddrinfo

    def refuse(what):
        record(what)
        return ConnectionRefusedError(f"test network guard: {what!r} blocked (loopback only)")

    def connect(self, address):
        if not _is_loopback(address):
            raise refuse(("connect", address))
        return real_connect(self, address)

    def connect_ex(self, address):
        if not _is_loopback(address):
            raise refuse(("connect", address))
        return real_connect_ex(self, address)

    def getaddrinfo(host, *args, **kwargs):
        name = host.decode() if isinstance(host, bytes) else host
        if name not in (None, "localhost") and not _is_loopback((name, 0)):
            record(("getaddrinfo", name))
            raise socket.gaierror(f"test network guard: lookup of {name!r} blocked (loopback only)")
        return real_getaddrinfo(host, *args, **kwargs)

    return connect, connect_ex, getaddrinfo


def guard_network(monkeypatch) -> list:
    """Make every socket connection to a non-loopback address (and every non-local DNS lookup) fail.

    ``monkeypatch`` is a pytest MonkeyPatch (undone when it is). Returns the list into which every
    blocked attempt is recorded, so that a test can also assert that nothing even tried.
    """
    blocked: list = []
    connect, connect_ex, getaddrinfo = _guarded_socket_functions(blocked.append)
    monkeypatch.setattr(socket.socket, "connect", connect)
    monkeypatch.setattr(socket.socket, "connect_ex", connect_ex)
    monkeypatch.setattr(socket, "getaddrinfo", getaddrinfo)
    return blocked


def guard_this_process(log_path: str | None = None) -> None:
    """The same guard for a whole process (a command a test runs: see tests/network_guard/sitecustomize.py);
    each blocked attempt is appended as a line to ``log_path``, so that the test can assert there was none."""
    def record(what):
        if log_path:
            with open(log_path, "a", encoding="utf-8") as log:
                log.write(f"{what!r}\n")

    connect, connect_ex, getaddrinfo = _guarded_socket_functions(record)
    socket.socket.connect = connect
    socket.socket.connect_ex = connect_ex
    socket.getaddrinfo = getaddrinfo


def isolate_hf_caches(mp, hf_home) -> None:
    """Point huggingface_hub's and HF datasets' caches (read at import time) into `hf_home`."""
    from huggingface_hub import constants

    mp.setattr(constants, "HF_HUB_CACHE", str(hf_home / "hub"))
    mp.setattr(constants, "AGENT_HARNESSES_PATH", str(hf_home / ".agent_harnesses.json"))
    try:
        import datasets.config

        mp.setattr(datasets.config, "HF_DATASETS_CACHE", hf_home / "datasets")
    except ImportError:
        pass
