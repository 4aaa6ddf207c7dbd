"""Git LFS in the watched repository: geometry stored as LFS pointers is read through the
repository's LFS server, and baked outputs whose paths ``.gitattributes`` marks ``filter=lfs``
are checked in as pointers, their objects uploaded before the branch moves.

A pointer is the three lines of the LFS specification (``version https://git-lfs.github.com/
spec/v1``, ``oid sha256:<hex>``, ``size <bytes>``); its object is the file's bytes, named by
their sha256. Where objects live (what ``git lfs`` would use for the same repository):

* ``VcsConfig.lfs_url`` (``BAKEFARM_VCS_LFS_URL``), else ``lfs.url`` of the ``.lfsconfig`` in the
  head's tree, else the repository URL + ``/info/lfs`` (``.git/info/lfs`` when it has no
  ``.git``) for an ``http(s)://`` repository: an LFS server, spoken to with the batch API and
  the ``basic`` transfer (https://github.com/git-lfs/git-lfs/blob/main/docs/api/batch.md).
  Credentials in the URL, or those of the repository URL for a server on the same host, go in
  an Authorization header, never into a message (:func:`bakefarm.vcs.config.redact`).
* a local repository (a path or ``file://``): its own ``lfs/objects`` folder, where git-lfs's
  standalone file transfer puts the objects a person pushes to it.

Objects fetched or made here are kept in ``<repository or mirror>/lfs/objects/aa/bb/<oid>``
(git-lfs's layout), each written once, after its sha256 and size were checked.
"""

from __future__ import annotations

import hashlib
import os
import re
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlparse

from .config import redact, split_credentials
from .repo import AssetRepo, RepoError

__all__ = ["LfsError", "Pointer", "parse_pointer", "pointer_of", "Lfs", "for_repo"]

SPEC = "https://git-lfs.github.com/spec/v1"
MAX_POINTER_BYTES = 1024  # the specification's bound: anything longer is a file, not a pointer
MEDIA_TYPE = "application/vnd.git-lfs+json"
BATCH_SIZE = 100  # objects per batch request (git-lfs's default lfs.transfer.batchSize)
TIMEOUT_S = 600.0  # one transfer that takes longer fails, never hangs
_POINTER_RE = re.compile(rb"version (\S+)\noid sha256:([0-9a-f]{64})\nsize (0|[1-9][0-9]*)\n\Z")


class LfsError(RepoError):
    """An LFS object could not be read or stored; the message names the file and the server."""


@dataclass(frozen=True, order=True)
class Pointer:
    oid: str  # sha256 of the object, hex
    size: int

    def text(self) -> bytes:
        return f"version {SPEC}\noid sha256:{self.oid}\nsize {self.size}\n".encode()


def parse_pointer(data: bytes) -> Pointer | None:
    """The pointer these bytes are, or None (any other file). Only the canonical form that
    ``git lfs`` writes (the three keys, in order, one LF each) is taken as a pointer."""
    if len(data) > MAX_POINTER_BYTES:
        return None
    m = _POINTER_RE.match(data)
    if m is None or m.group(1).decode() != SPEC:
        return None
    return Pointer(m.group(2).decode(), int(m.group(3)))


def pointer_of(data: bytes) -> Pointer:
    return Pointer(hashlib.sha256(data).hexdigest(), len(data))


class _Objects:
    """A folder of objects in git-lfs's layout (``aa/bb/<oid>``), written atomically and only
    after the bytes were checked against the pointer."""

    def __init__(self, root: Path):
        self.root = Path(root)

    def path(self, p: Pointer) -> Path:
        return self.root / p.oid[:2] / p.oid[2:4] / p.oid

    def has(self, p: Pointer) -> bool:
        f = self.path(p)
        return f.is_file() and f.stat().st_size == p.size

    def put_bytes(self, p: Pointer, data: bytes) -> None:
        if not self.has(p):
            self.put_chunks(p, [data], "(made by the farm)")

    def put_chunks(self, p: Pointer, chunks: Iterable[bytes], source: str) -> None:
        dest = self.path(p)
        dest.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=dest.parent, prefix=f".{p.oid[:12]}.")
        h, n = hashlib.sha256(), 0
        try:
            with os.fdopen(fd, "wb") as f:
                for chunk in chunks:
                    h.update(chunk)
                    n += len(chunk)
                    f.write(chunk)
            if (h.hexdigest(), n) != (p.oid, p.size):
                raise LfsError(
                    f"LFS object {p.oid[:12]} from {source}: got {n} bytes with sha256 "
                    f"{h.hexdigest()[:12]}, the pointer says {p.size} bytes {p.oid[:12]}"
                )
            os.replace(tmp, dest)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)


class _BatchServer:
    """An LFS server: the batch API and the basic transfer, over httpx."""

    def __init__(self, endpoint: str, auth: tuple[str, str] | None):
        self.endpoint = endpoint.rstrip("/")
        self.auth = auth
        self.shown = redact(self.endpoint)

    def _client(self):
        import httpx

        return httpx.Client(auth=self.auth, timeout=TIMEOUT_S, follow_redirects=True)

    def _batch(self, client, operation: str, pointers: list[Pointer]) -> list[dict]:
        body = {
            "operation": operation,
            "transfers": ["basic"],
            "hash_algo": "sha256",
            "objects": [{"oid": p.oid, "size": p.size} for p in pointers],
        }
        headers = {"Accept": MEDIA_TYPE, "Content-Type": MEDIA_TYPE}
        try:
            r = client.post(f"{self.endpoint}/objects/batch", json=body, headers=headers)
        except Exception as e:  # httpx's transport errors: the server is down or unreachable
            raise LfsError(f"LFS server {self.shown}: {operation} batch failed: {type(e).__name__}: {e}") from None
        if r.status_code != 200:
            raise LfsError(f"LFS server {self.shown}: {operation} batch answered {r.status_code}: {_message(r)}")
        return r.json().get("objects") or []

    def download(self, pointers: list[Pointer], into: _Objects, names: dict[Pointer, str]) -> None:
        with self._client() as client:
            for i in range(0, len(pointers), BATCH_SIZE):
                for obj in self._batch(client, "download", pointers[i : i + BATCH_SIZE]):
                    p = Pointer(obj["oid"], int(obj["size"]))
                    name = names.get(p, p.oid[:12])
                    if "error" in obj:
                        raise LfsError(
                            f"{name}: LFS server {self.shown} has no object {p.oid[:12]} "
                            f"({obj['error'].get('code')}: {obj['error'].get('message')}): push it with "
                            "`git lfs push --all origin`"
                        )
                    action = (obj.get("actions") or {}).get("download")
                    if action is None:
                        raise LfsError(f"{name}: LFS server {self.shown} gave no download action for {p.oid[:12]}")
                    with client.stream("GET", action["href"], headers=action.get("header") or {}) as r:
                        if r.status_code != 200:
                            raise LfsError(
                                f"{name}: downloading LFS object {p.oid[:12]} from {self.shown} "
                                f"answered {r.status_code}"
                            )
                        into.put_chunks(p, r.iter_bytes(1 << 20), f"{self.shown} for {name}")

    def upload(self, pointers: list[Pointer], source: _Objects, names: dict[Pointer, str]) -> int:
        """Uploads what the server lacks (it says so by giving an upload action); returns that count."""
        sent = 0
        with self._client() as client:
            for i in range(0, len(pointers), BATCH_SIZE):
                for obj in self._batch(client, "upload", pointers[i : i + BATCH_SIZE]):
                    p = Pointer(obj["oid"], int(obj["size"]))
                    name = names.get(p, p.oid[:12])
                    if "error" in obj:
                        raise LfsError(
                            f"{name}: LFS server {self.shown} refused object {p.oid[:12]} "
                            f"({obj['error'].get('code')}: {obj['error'].get('message')})"
                        )
                    actions = obj.get("actions") or {}
                    if "upload" not in actions:
                        continue  # the server has it already
                    up = actions["upload"]
                    with open(source.path(p), "rb") as f:
                        r = client.put(
                            up["href"],
                            content=f,
                            headers={"Content-Type": "application/octet-stream", **(up.get("header") or {})},
                        )
                    if r.status_code not in (200, 201):
                        raise LfsError(
                            f"{name}: uploading LFS object {p.oid[:12]} to {self.shown} answered "
                            f"{r.status_code}: {_message(r)}"
                        )
                    verify = actions.get("verify")
                    if verify is not None:
                        r = client.post(
                            verify["href"],
                            json={"oid": p.oid, "size": p.size},
                            headers={"Accept": MEDIA_TYPE, "Content-Type": MEDIA_TYPE, **(verify.get("header") or {})},
                        )
                        if r.status_code != 200:
                            raise LfsError(
                                f"{name}: LFS server {self.shown} did not verify {p.oid[:12]}: "
                                f"{r.status_code} {_message(r)}"
                            )
                    sent += 1
        return sent


def _message(r) -> str:
    try:
        return str(r.json().get("message") or r.text[:200])
    except ValueError:
        return r.text[:200]


class Lfs:
    """LFS for one :class:`AssetRepo`: smudge pointers when files are read, clean tracked paths
    when baked files are checked in, upload the objects of a check-in before the branch moves."""

    def __init__(self, repo: AssetRepo):
        self.repo = repo
        self.config = repo.config
        self.cache = _Objects(repo.path / "lfs" / "objects")

    # ------------------------------------------------------------------ where objects live
    def _lfsconfig_url(self) -> str | None:
        data = self.repo.read(self.repo.tree_of(self.repo.head()), ".lfsconfig")
        if not data:
            return None
        section = None
        for line in data.decode("utf-8", "replace").splitlines():
            line = line.split("#", 1)[0].split(";", 1)[0].strip()
            if line.startswith("["):
                section = line.strip("[]").strip().lower()
            elif section == "lfs" and "=" in line:
                key, _, value = line.partition("=")
                if key.strip().lower() == "url":
                    return value.strip().strip('"')
        return None

    def server(self) -> _BatchServer | _Objects:
        c = self.config
        url = getattr(c, "lfs_url", "") or self._lfsconfig_url()
        repo_url, repo_user, repo_password = split_credentials(c.repo) if c.is_url else (c.repo, None, None)
        if not url and urlparse(repo_url).scheme in ("http", "https"):
            url = repo_url.rstrip("/") + ("/info/lfs" if repo_url.rstrip("/").endswith(".git") else ".git/info/lfs")
        if url and urlparse(url).scheme in ("http", "https"):
            bare, user, password = split_credentials(url)
            if user is None and repo_user is not None and urlparse(bare).netloc == urlparse(repo_url).netloc:
                user, password = repo_user, repo_password  # the repository's own server: its credentials
            return _BatchServer(bare, (user, password or "") if user is not None else None)
        if url:
            raise LfsError(
                f"LFS server {redact(url)}: only http(s) LFS servers are supported (set lfs.url in "
                ".lfsconfig or BAKEFARM_VCS_LFS_URL)"
            )
        if not c.is_url:
            return self.cache  # a local repository: its own lfs/objects
        path = urlparse(repo_url).path if repo_url.startswith("file://") else None
        if path:
            return _Objects(Path(path) / "lfs" / "objects")
        raise LfsError(f"no LFS server for {c.display_repo}: set lfs.url in .lfsconfig or BAKEFARM_VCS_LFS_URL")

    # ------------------------------------------------------------------ reading
    def smudge_folder(self, folder: Path, label: str) -> int:
        """Replace every LFS pointer file below ``folder`` by its object (one batch request for
        all that are not cached yet); ``label`` is the folder's repository path, for messages.
        Returns how many pointers were replaced."""
        found: dict[Path, Pointer] = {}
        for path in sorted(folder.rglob("*")):
            if path.is_file() and path.stat().st_size <= MAX_POINTER_BYTES:
                p = parse_pointer(path.read_bytes())
                if p is not None:
                    found[path] = p
        if not found:
            return 0
        self._fetch({p: f"{label}/{path.relative_to(folder).as_posix()}" for path, p in found.items()})
        for path, p in found.items():
            tmp = path.with_name(f".{path.name}.lfs")
            with open(self.cache.path(p), "rb") as src, open(tmp, "wb") as dst:
                while chunk := src.read(1 << 20):
                    dst.write(chunk)
            os.replace(tmp, path)
        return len(found)

    def smudge(self, data: bytes | None, label: str) -> bytes | None:
        """A file's bytes read from the repository (``label``: its path there): its object if it is a pointer."""
        p = parse_pointer(data) if data is not None else None
        if p is None:
            return data
        self._fetch({p: label})
        return self.cache.path(p).read_bytes()

    def _fetch(self, names: dict[Pointer, str]) -> None:
        """Every object of ``names`` (pointer -> the repository path it was found at) in the cache."""
        missing = sorted(p for p in names if not self.cache.has(p))
        if not missing:
            return
        server = self.server()
        if not isinstance(server, _Objects):
            server.download(missing, self.cache, names)
            return
        for p in missing:
            if not server.has(p):
                raise LfsError(
                    f"{names[p]}: LFS object {p.oid[:12]} is not in {server.root}: push it with "
                    "`git lfs push --all origin`"
                )
            with open(server.path(p), "rb") as f:
                self.cache.put_chunks(p, iter(lambda f=f: f.read(1 << 20), b""), str(server.root))

    # ------------------------------------------------------------------ check-in
    def tracked(self, commit: str, path: str) -> bool:
        """``.gitattributes`` of ``commit`` gives ``path`` ``filter=lfs`` (git's own rules, nested files too)."""
        from pygit2 import Oid
        from pygit2.enums import AttrCheck

        with self.repo.lock:
            value = self.repo.repo.get_attr(
                path, "filter", AttrCheck.NO_SYSTEM | AttrCheck.INCLUDE_COMMIT, commit=Oid(hex=commit)
            )
        return value == "lfs"

    def clean_files(self, head: str, folder: str, files: dict[str, bytes]) -> dict[str, bytes]:
        """The bytes to commit for each file of ``folder``: a pointer (its object kept in the
        cache for :meth:`upload_for`) where ``.gitattributes`` at ``head`` says LFS, else the file."""
        out = {}
        for name, data in files.items():
            if self.tracked(head, f"{folder}/{name}"):
                p = pointer_of(data)
                self.cache.put_bytes(p, data)
                out[name] = p.text()
            else:
                out[name] = data
        return out

    def upload_for(self, head: str, changes: dict[str, bytes | None]) -> int:
        """Before the branch moves: every pointer a check-in writes at an LFS path has its object
        on the LFS server. Returns the number of objects the server did not have yet."""
        wanted: dict[Pointer, str] = {}
        for path, data in sorted(changes.items()):
            p = parse_pointer(data) if data is not None else None
            if p is not None and self.tracked(head, path):
                if not self.cache.has(p):
                    raise LfsError(f"{path}: LFS object {p.oid[:12]} is not in the farm's cache {self.cache.root}")
                wanted.setdefault(p, path)
        if not wanted:
            return 0
        server = self.server()
        pointers = sorted(wanted)
        if isinstance(server, _Objects):
            sent = 0
            for p in pointers:
                if server is not self.cache and not server.has(p):
                    with open(self.cache.path(p), "rb") as f:
                        server.put_chunks(p, iter(lambda: f.read(1 << 20), b""), wanted[p])
                    sent += 1
            return sent
        return server.upload(pointers, self.cache, wanted)


def for_repo(repo: AssetRepo) -> Lfs:
    """The repository's one :class:`Lfs` (made on first use)."""
    lfs = getattr(repo, "_lfs", None)
    if lfs is None:
        lfs = Lfs(repo)
        repo._lfs = lfs
    return lfs
