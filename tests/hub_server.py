"""A loopback stand-in for the Hugging Face Hub, for tests (stdlib only: http.server + threading).

It answers the routes that huggingface_hub 1.33's HfApi.create_repo, create_commit, list_repo_refs,
create_tag, repo_info/dataset_info, list_repo_tree/list_repo_files and snapshot_download/hf_hub_download
use, for dataset (and model) repos:

    POST /api/repos/create                               create a repo (409 + url if it exists)
    POST /api/validate-yaml                              check README.md front matter (create_commit calls it)
    POST /api/{type}s/{owner}/{name}/preupload/{rev}     answers uploadMode "regular" for every file
    POST /api/{type}s/{owner}/{name}/commit/{rev}        NDJSON: header, file (base64), deletedFile, deletedFolder
    GET  /api/{type}s/{owner}/{name}/refs                branches and tags
    POST /api/{type}s/{owner}/{name}/tag/{rev}           create a tag (409 if it exists)
    GET  /api/{type}s/{owner}/{name}[/revision/{rev}]    repo info: sha of the revision, siblings
    GET  /api/{type}s/{owner}/{name}/tree/{rev}[/{path}] file listing (recursive=...)
    HEAD/GET /[{type}s/]{owner}/{name}/resolve/{rev}/{path}   file metadata / bytes at a revision

Repos live in memory as git-like commits: each commit is an immutable snapshot (path -> bytes) with a
40-hex sha and a parent; branches and tags point at commits. Errors carry the X-Error-Code headers
(RepoNotFound, RevisionNotFound, EntryNotFound) that huggingface_hub maps to its exception classes.

The server binds 127.0.0.1 on a free port, serves from a daemon thread, and stops by itself after
``lifetime_s`` seconds (or when the ``with`` block / the test fixture ends).
"""

from __future__ import annotations

import base64
import hashlib
import ipaddress
import json
import socket
import threading
import time
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from urllib.parse import parse_qs, unquote, urlsplit

MAX_BODY = 256 * 1024 * 1024
REPO_TYPES = {"datasets": "dataset", "models": "model", "spaces": "space"}
URL_PREFIX = {"dataset": "datasets/", "model": "", "space": "spaces/"}
GITATTRIBUTES = b"*.parquet filter=lfs diff=lfs merge=lfs -text\n*.mp4 filter=lfs diff=lfs merge=lfs -text\n"


def git_blob_sha(data: bytes) -> str:
    return hashlib.sha1(b"blob %d\0" % len(data) + data).hexdigest()


@dataclass(frozen=True)
class Commit:
    sha: str
    parent: str | None
    message: str
    files: dict  # path -> bytes (never mutated once the commit exists)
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
            data = commit.files[file_path]
            entries[file_path] = {"type": "file", "path": file_path, "size": len(data), "oid": git_blob_sha(data)}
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
        try:
            if method in ("GET", "HEAD") and raw_parts and raw_parts[0] != "api" and "resolve" in raw_parts[2:4]:
                self._resolve(raw_parts, head_only, method)
                return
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
            raise HubError(404, f"no route for {method} {split.path}")
        except HubError as exc:
            if exc.message.startswith("no route"):
                with self.state.lock:
                    self.state.unhandled.append((method, split.path))
            self._error(exc, head_only=head_only)
        except Exception as exc:  # a bug here must show up as a 500, not a hung client
            self._error(HubError(500, f"loopback hub error: {type(exc).__name__}: {exc}"), head_only=head_only)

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
        files = [{"path": f["path"], "uploadMode": "regular", "shouldIgnore": False} for f in body.get("files", [])]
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
                raise HubError(400, "this loopback hub takes regular files only (preupload said 'regular')")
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
        if data is None:
            exc = HubError(404, f"Entry not found: {filename}", "EntryNotFound")
            headers = {"X-Error-Code": "EntryNotFound", "X-Error-Message": exc.message, "X-Repo-Commit": commit.sha}
            self._send(404, {"error": exc.message}, headers=headers, head_only=head_only)
            return
        headers = {"X-Repo-Commit": commit.sha, "ETag": f'"{git_blob_sha(data)}"', "Accept-Ranges": "bytes"}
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


def guard_network(monkeypatch) -> list:
    """Make every socket connection to a non-loopback address (and every non-local DNS lookup) fail.

    ``monkeypatch`` is a pytest MonkeyPatch (undone when it is). Returns the list into which every
    blocked attempt is recorded, so that a test can also assert that nothing even tried.
    """
    blocked: list = []
    real_connect = socket.socket.connect
    real_connect_ex = socket.socket.connect_ex
    real_getaddrinfo = socket.getaddrinfo

    def refuse(what):
        blocked.append(what)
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
            blocked.append(("getaddrinfo", name))
            raise socket.gaierror(f"test network guard: lookup of {name!r} blocked (loopback only)")
        return real_getaddrinfo(host, *args, **kwargs)

    monkeypatch.setattr(socket.socket, "connect", connect)
    monkeypatch.setattr(socket.socket, "connect_ex", connect_ex)
    monkeypatch.setattr(socket, "getaddrinfo", getaddrinfo)
    return blocked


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
