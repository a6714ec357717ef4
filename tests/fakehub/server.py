"""A stand-in Hugging Face Hub on 127.0.0.1, for testing uploads and downloads offline.

    with running_fake_hub(tmp_path / "hub", monkeypatch) as hub:
        LeRobotDataset(...).push_to_hub()  # or PyTorchModelHubMixin.push_to_hub(...)
        hub.files("user/name", "v3.0", repo_type="dataset")  # the folder of that revision

Stdlib only (`http.server`). It implements the part of the Hub HTTP API that `huggingface_hub` 1.x uses to
create repos, commit regular (non-LFS, non-Xet) files, tag, list and download:

    POST   /api/repos/create                          POST /api/validate-yaml
    POST   /api/{type}s/{id}/preupload/{rev}          (every file: uploadMode "regular")
    POST   /api/{type}s/{id}/commit/{rev}             (NDJSON: header, file, deletedFile, deletedFolder)
    POST   /api/{type}s/{id}/tag/{rev}                DELETE /api/{type}s/{id}/tag/{tag}
    GET    /api/{type}s/{id}/refs                     GET /api/{type}s/{id}[/revision/{rev}]
    GET    /api/{type}s/{id}/tree/{rev}[/{path}]      HEAD|GET /[{type}s/]{id}/resolve/{rev}/{path}

Storage is plain folders: `<storage>/<type>s/<namespace>/<name>/commits/<sha>/` holds the full file tree of
each commit, and `repo.json` the branches, tags and visibility. Writes need `Authorization: Bearer <token>`;
`hub.fail["commit"] = 500` makes every request of that route answer 500 (route names: see `_ROUTES`).
`running_fake_hub` also points the `huggingface_hub` client at the server (it reads `HF_ENDPOINT` and
`HF_HUB_OFFLINE` at import time) and refuses name resolution of any host but the loopback one, so a test
that uses it cannot reach the internet.
"""

from __future__ import annotations

import base64
import hashlib
import json
import logging
import re
import shutil
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import unquote, urlsplit

logger = logging.getLogger(__name__)

TOKEN = "hf_fake"
_TYPES = {"models": "model", "datasets": "dataset", "spaces": "space"}
_API = r"/api/(?P<type>models|datasets|spaces)/(?P<repo>[^/]+/[^/]+)"
_ROUTES = [  # (method, path regex, route name)
    ("POST", r"/api/repos/create", "create"),
    ("POST", r"/api/validate-yaml", "validate_yaml"),
    ("POST", _API + r"/preupload/(?P<rev>[^/]+)", "preupload"),
    ("POST", _API + r"/commit/(?P<rev>[^/]+)", "commit"),
    ("POST", _API + r"/tag/(?P<rev>[^/]+)", "create_tag"),
    ("DELETE", _API + r"/tag/(?P<tag>[^/]+)", "delete_tag"),
    ("GET", _API + r"/refs", "refs"),
    ("GET", _API + r"/tree/(?P<rev>[^/]+)(?:/(?P<path>.+))?", "tree"),
    ("GET", _API + r"(?:/revision/(?P<rev>[^/]+))?", "info"),
    (
        "GET",
        r"/(?:(?P<type>datasets|spaces)/)?(?P<repo>[^/]+/[^/]+)/resolve/(?P<rev>[^/]+)/(?P<path>.+)",
        "resolve",
    ),
]


class HubError(Exception):
    """An HTTP error answer: status, message and the Hub's `X-Error-Code` (picks the client's exception)."""

    def __init__(self, status: int, message: str, code: str | None = None):
        super().__init__(message)
        self.status, self.code = status, code


def git_blob_sha(data: bytes) -> str:
    """The git object id of a file (what the Hub reports as `oid` and `ETag` for regular files)."""
    return hashlib.sha1(b"blob %d\0" % len(data) + data).hexdigest()


class FakeHub:
    """The stand-in Hub: repos stored under `storage`, served on 127.0.0.1 (`start()` / `stop()`).

    Attributes:
        url: The endpoint, e.g. `http://127.0.0.1:43121` (set by `start()`).
        token: The only token accepted for writes and private reads.
        fail: Route name -> HTTP status to answer every request of that route with (failure injection).
        requests: `(method, route name, path)` of every request, in order.
        unhandled: `"METHOD path"` of requests no route matched (answered 404); a test can assert it is empty.
    """

    def __init__(self, storage: Path, token: str = TOKEN):
        self.storage = Path(storage)
        self.token = token
        self.url = ""
        self.fail: dict[str, int] = {}
        self.requests: list[tuple[str, str, str]] = []
        self.unhandled: list[str] = []
        self._lock = threading.Lock()
        self._server: ThreadingHTTPServer | None = None
        self._commits = 0

    # ------------------------------------------------------------------------------- life cycle
    def start(self) -> FakeHub:
        """Serves on a free loopback port in a daemon thread."""
        handler = type("Handler", (_Handler,), {"hub": self})
        self._server = ThreadingHTTPServer(("127.0.0.1", 0), handler)
        self._server.daemon_threads = True
        self.url = f"http://127.0.0.1:{self._server.server_address[1]}"
        threading.Thread(target=self._server.serve_forever, args=(0.05,), daemon=True).start()
        logger.info("fake hub serving %s from %s", self.url, self.storage)
        return self

    def stop(self) -> None:
        """Stops serving (idempotent); afterwards the port refuses connections."""
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
            self._server = None

    # ------------------------------------------------------------------------------- inspection
    def repo_dir(self, repo_id: str, repo_type: str = "model") -> Path:
        """The storage folder of a repo."""
        return self.storage / f"{repo_type}s" / repo_id

    def refs(self, repo_id: str, repo_type: str = "model") -> dict:
        """`{"branches": {name: sha}, "tags": {name: sha}}` of a repo."""
        return self._meta(self.repo_dir(repo_id, repo_type))["refs"]

    def files(self, repo_id: str, revision: str = "main", repo_type: str = "model") -> Path:
        """The folder holding the files of `revision` (a branch, tag or commit sha)."""
        d = self.repo_dir(repo_id, repo_type)
        return d / "commits" / self._resolve(d, self._meta(d), revision)

    # ------------------------------------------------------------------------------- storage
    @staticmethod
    def _meta(d: Path) -> dict:
        return json.loads((d / "repo.json").read_text())

    @staticmethod
    def _save(d: Path, meta: dict) -> None:
        (d / "repo.json").write_text(json.dumps(meta, indent=1))

    @staticmethod
    def _resolve(d: Path, meta: dict, rev: str) -> str:
        refs = meta["refs"]
        sha = refs["branches"].get(rev) or refs["tags"].get(rev)
        if sha is None and (d / "commits" / rev).is_dir() and re.fullmatch(r"[0-9a-f]{40}", rev):
            sha = rev
        if sha is None:
            raise HubError(404, f"Invalid rev id: {rev}", "RevisionNotFound")
        return sha

    def _new_commit(self, d: Path, parent: str | None) -> tuple[str, Path]:
        self._commits += 1
        sha = hashlib.sha1(f"{d}:{parent}:{self._commits}:{time.time_ns()}".encode()).hexdigest()
        tree = d / "commits" / sha
        if parent is None:
            tree.mkdir(parents=True)
        else:
            shutil.copytree(d / "commits" / parent, tree)
        return sha, tree


def _safe_path(path: str) -> str:
    parts = Path(path).parts
    if not path or path.startswith("/") or ".." in parts or ".git" in parts:
        raise HubError(400, f"Invalid path in repo: {path!r}")
    return path


class _Handler(BaseHTTPRequestHandler):
    """Routes one request to the `_do_<route>` method; every answer is JSON or a file."""

    hub: FakeHub
    protocol_version = "HTTP/1.0"  # one request per connection: nothing lingers after stop()

    def log_message(self, fmt, *args):  # the access log goes to logging
        logger.debug("fake hub: " + fmt, *args)

    def do_GET(self):
        self._dispatch("GET")

    def do_HEAD(self):
        self._dispatch("HEAD")

    def do_POST(self):
        self._dispatch("POST")

    def do_DELETE(self):
        self._dispatch("DELETE")

    # ------------------------------------------------------------------------------- plumbing
    def _dispatch(self, method: str) -> None:
        url = urlsplit(self.path)
        self.query = url.query
        route = None
        for m, pattern, name in _ROUTES:
            match = re.fullmatch(pattern, url.path)
            if match and (m == method or (m == "GET" and method == "HEAD" and name == "resolve")):
                route = name
                break
        hub = self.hub
        with hub._lock:
            hub.requests.append((method, route or "?", url.path))
            try:
                if route is None:
                    hub.unhandled.append(f"{method} {url.path}")
                    logger.warning("fake hub: no route for %s %s", method, url.path)
                    raise HubError(404, f"fake hub: no route for {method} {url.path}")
                if route in hub.fail:
                    raise HubError(hub.fail[route], f"fake hub: injected failure of {route!r}")
                args = {k: unquote(v) for k, v in match.groupdict().items() if v is not None}
                if "type" in args or route == "resolve":
                    args["type"] = _TYPES[args.get("type", "models")]
                getattr(self, f"_do_{route}")(**args)
            except HubError as e:
                headers = {"X-Error-Code": e.code} if e.code else {}
                self._json({"error": str(e)}, e.status, headers)

    def _body(self) -> bytes:
        return self.rfile.read(int(self.headers.get("Content-Length") or 0))

    def _send(self, status: int, body: bytes, headers: dict[str, str]) -> None:
        self.send_response(status)
        for k, v in headers.items():
            self.send_header(k, v)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, obj, status: int = 200, headers: dict[str, str] | None = None) -> None:
        self._send(status, json.dumps(obj).encode(), {"Content-Type": "application/json", **(headers or {})})

    def _authorized(self) -> bool:
        return self.headers.get("Authorization") == f"Bearer {self.hub.token}"

    def _repo(self, type: str, repo: str, write: bool = False) -> tuple[Path, dict]:
        if write and not self._authorized():
            raise HubError(401, "Invalid credentials in Authorization header")
        d = self.hub.repo_dir(repo, type)
        if not (d / "repo.json").is_file():
            raise HubError(404, f"Repository not found: {type} {repo}", "RepoNotFound")
        meta = FakeHub._meta(d)
        if meta["private"] and not self._authorized():
            raise HubError(401, f"Repository not found: {type} {repo}", "RepoNotFound")
        return d, meta

    def _repo_url(self, type: str, repo: str) -> str:
        return f"{self.hub.url}/{'' if type == 'model' else type + 's/'}{repo}"

    # ------------------------------------------------------------------------------- routes
    def _do_create(self) -> None:
        if not self._authorized():
            raise HubError(401, "Invalid credentials in Authorization header")
        p = json.loads(self._body())
        type, repo = p.get("type") or "model", f"{p.get('organization') or 'user'}/{p['name']}"
        d = self.hub.repo_dir(repo, type)
        url = self._repo_url(type, repo)
        if (d / "repo.json").is_file():
            self._json({"error": "You already created this repo", "url": url}, 409)
            return
        sha, _ = self.hub._new_commit(d, None)  # an empty initial commit on main
        private = p.get("visibility") == "private" or bool(p.get("private"))
        FakeHub._save(d, {"private": private, "refs": {"branches": {"main": sha}, "tags": {}}})
        self._json({"url": url, "name": repo})

    def _do_validate_yaml(self) -> None:
        content = json.loads(self._body())["content"]
        if content.startswith("---") and "\n---" not in content[3:]:
            self._json({"errors": [{"message": "unterminated YAML front matter"}]}, 400)
            return
        self._json({"errors": [], "warnings": []})

    def _do_preupload(self, type: str, repo: str, rev: str) -> None:
        d, meta = self._repo(type, repo, write=True)
        FakeHub._resolve(d, meta, rev)
        files = json.loads(self._body())["files"]
        # No "oid": the client then never skips a file as unchanged; "regular": no LFS / Xet transfer.
        self._json(
            {"files": [{"path": f["path"], "uploadMode": "regular", "shouldIgnore": False} for f in files]}
        )

    def _do_commit(self, type: str, repo: str, rev: str) -> None:
        d, meta = self._repo(type, repo, write=True)
        if rev not in meta["refs"]["branches"]:
            raise HubError(404, f"Invalid rev id: {rev} is not a branch", "RevisionNotFound")
        lines = [json.loads(line) for line in self._body().splitlines() if line.strip()]
        header = lines[0]["value"] if lines and lines[0]["key"] == "header" else None
        if header is None or not header.get("summary"):
            raise HubError(400, "commit: the first NDJSON line must be a header with a summary")
        parent = meta["refs"]["branches"][rev]
        if header.get("parentCommit") and not parent.startswith(header["parentCommit"]):
            raise HubError(412, f"A commit has happened since {header['parentCommit']}")
        for op in lines[1:]:  # validate every operation before touching storage
            if op["key"] not in ("file", "deletedFile", "deletedFolder"):
                raise HubError(400, f"fake hub stores regular files only; cannot apply {op['key']!r}")
            _safe_path(op["value"]["path"].rstrip("/"))
        sha, tree = self.hub._new_commit(d, parent)
        for op in lines[1:]:
            target = tree / op["value"]["path"].rstrip("/")
            if op["key"] == "file":
                target.parent.mkdir(parents=True, exist_ok=True)
                target.write_bytes(base64.b64decode(op["value"]["content"]))
            elif op["key"] == "deletedFile":
                target.unlink(missing_ok=True)
            else:
                shutil.rmtree(target, ignore_errors=True)
        meta["refs"]["branches"][rev] = sha
        FakeHub._save(d, meta)
        self._json(
            {"success": True, "commitOid": sha, "commitUrl": f"{self._repo_url(type, repo)}/commit/{sha}"}
        )

    def _do_create_tag(self, type: str, repo: str, rev: str) -> None:
        d, meta = self._repo(type, repo, write=True)
        tag = json.loads(self._body())["tag"]
        if tag in meta["refs"]["tags"]:
            raise HubError(409, f"Tag {tag} already exists")
        meta["refs"]["tags"][tag] = FakeHub._resolve(d, meta, rev)
        FakeHub._save(d, meta)
        self._json({})

    def _do_delete_tag(self, type: str, repo: str, tag: str) -> None:
        d, meta = self._repo(type, repo, write=True)
        if meta["refs"]["tags"].pop(tag, None) is None:
            raise HubError(404, f"Invalid rev id: {tag}", "RevisionNotFound")
        FakeHub._save(d, meta)
        self._json({})

    def _do_refs(self, type: str, repo: str) -> None:
        _, meta = self._repo(type, repo)

        def refs(kind: str, prefix: str) -> list[dict]:
            items = sorted(meta["refs"][kind].items())
            return [{"name": n, "ref": f"refs/{prefix}/{n}", "targetCommit": sha} for n, sha in items]

        self._json({"branches": refs("branches", "heads"), "tags": refs("tags", "tags"), "converts": []})

    def _do_info(self, type: str, repo: str, rev: str = "main") -> None:
        d, meta = self._repo(type, repo)
        sha = FakeHub._resolve(d, meta, rev)
        tree = d / "commits" / sha
        files = sorted(p.relative_to(tree).as_posix() for p in tree.rglob("*") if p.is_file())
        self._json(
            {
                "id": repo,
                "author": repo.split("/")[0],
                "sha": sha,
                "private": meta["private"],
                "disabled": False,
                "gated": False,
                "siblings": [{"rfilename": f} for f in files],
            }
        )

    def _do_tree(self, type: str, repo: str, rev: str, path: str = "") -> None:
        d, meta = self._repo(type, repo)
        tree = d / "commits" / FakeHub._resolve(d, meta, rev)
        base = tree / _safe_path(path) if path else tree
        if not base.is_dir():
            raise HubError(404, f"Entry not found: {path}", "EntryNotFound")
        recursive = "recursive=true" in self.query.lower() or "recursive=1" in self.query
        entries = []
        for p in sorted(base.rglob("*") if recursive else base.iterdir()):
            rel = p.relative_to(tree).as_posix()
            if p.is_dir():
                entries.append(
                    {"type": "directory", "path": rel, "oid": hashlib.sha1(rel.encode()).hexdigest()}
                )
            else:
                data = p.read_bytes()
                entries.append({"type": "file", "path": rel, "size": len(data), "oid": git_blob_sha(data)})
        self._json(entries)

    def _do_resolve(self, type: str, repo: str, rev: str, path: str) -> None:
        d, meta = self._repo(type, repo)
        sha = FakeHub._resolve(d, meta, rev)
        file = d / "commits" / sha / _safe_path(path)
        if not file.is_file():
            raise HubError(404, f"Entry not found: {path}", "EntryNotFound")
        data = file.read_bytes()
        headers = {
            "X-Repo-Commit": sha,
            "ETag": f'"{git_blob_sha(data)}"',
            "Content-Type": "application/octet-stream",
        }
        self._send(200, data, headers)


# ----------------------------------------------------------------------------------------- client side
_LOOPBACK = {"127.0.0.1", "localhost", "::1"}


@contextmanager
def running_fake_hub(storage: Path, monkeypatch, token: str = TOKEN) -> Iterator[FakeHub]:
    """Starts a FakeHub and points `huggingface_hub` (and so lerobot) at it until the block ends.

    Args:
        storage: Folder for the hub's repos (created).
        monkeypatch: pytest's monkeypatch; every patch below is undone by it at teardown.
        token: The token the hub accepts; also set as `HF_TOKEN` for the client.

    Yields:
        The running hub; it is stopped when the block exits.
    """
    from huggingface_hub import RepoCard, constants, hf_api
    from huggingface_hub.utils import get_session, hf_raise_for_status

    hub = FakeHub(storage, token).start()
    try:
        # huggingface_hub reads these env vars at import time, before any fixture runs: patch its copies too.
        for k, v in {
            "HF_ENDPOINT": hub.url,
            "HF_TOKEN": token,
            "HF_HUB_OFFLINE": "0",
            "HF_HUB_DISABLE_TELEMETRY": "1",
            "NO_PROXY": "127.0.0.1,localhost",
        }.items():
            monkeypatch.setenv(k, v)
        monkeypatch.setattr(constants, "ENDPOINT", hub.url)
        monkeypatch.setattr(
            constants, "HUGGINGFACE_CO_URL_TEMPLATE", hub.url + "/{repo_id}/resolve/{revision}/{filename}"
        )
        monkeypatch.setattr(constants, "HF_HUB_OFFLINE", False)
        monkeypatch.setattr(constants, "HF_HUB_DISABLE_TELEMETRY", True)
        monkeypatch.setattr(
            constants, "HF_HUB_CACHE", str(Path(storage).parent / f"{Path(storage).name}-client-cache")
        )
        monkeypatch.setattr(
            hf_api.api, "endpoint", hub.url
        )  # the module-level HfApi behind upload_file & co.

        def validate(self, repo_type: str | None = None) -> None:
            # RepoCard.validate posts to a hard-coded https://huggingface.co/api/validate-yaml: ask ours.
            body = {"repoType": repo_type or self.repo_type, "content": str(self)}
            response = get_session().post(f"{constants.ENDPOINT}/api/validate-yaml", json=body)
            if response.status_code == 400:
                raise ValueError(response.text)
            hf_raise_for_status(response)

        monkeypatch.setattr(RepoCard, "validate", validate)

        real_getaddrinfo = socket.getaddrinfo

        def loopback_only(host, *args, **kwargs):
            name = host.decode() if isinstance(host, bytes) else str(host)
            if name not in _LOOPBACK:
                raise OSError(f"fake hub test: no network access outside 127.0.0.1 (asked for {name!r})")
            return real_getaddrinfo(host, *args, **kwargs)

        monkeypatch.setattr(socket, "getaddrinfo", loopback_only)
        yield hub
    finally:
        hub.stop()
