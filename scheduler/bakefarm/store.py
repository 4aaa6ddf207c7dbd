"""Content-addressed blob store (sha256): zone inputs and bake results.

One interface, two backends:

* :class:`LocalStore` -- a directory, ``<root>/<aa>/<bb>/<sha256>`` (the default);
* :class:`S3Store` -- any S3-compatible object store through boto3,
  key ``<prefix><aa>/<sha256>``.

A blob is named only by its hash, and every entry point checks the name
against ``^[0-9a-f]{64}$`` (:func:`check_sha256`) before a path or key is
made from it, so no name can point outside the store: there is nothing to
traverse.  Writes verify the hash of the bytes they store and are atomic
(temporary file + rename locally; S3 puts are atomic), so a reader never sees
half a blob and a duplicate write is harmless.

``open_store(spec)`` makes a store from a settings string: a directory path,
``file:///dir`` or ``s3://bucket/prefix`` (endpoint, region and credentials
from boto3's usual environment, or ``?endpoint_url=...`` in the spec).

A write the store cannot take now -- the disk is full or read-only, S3 refuses or is
unreachable -- raises :class:`StoreUnavailable` (message ``store full: <path> (...)``):
a temporary condition the caller answers with "retry later", never a bad request.
Streamed writes (:meth:`BlobStore.put_stream`) hash while they write into a temporary
file and move it into place only when the hash matches, so a request body is never held
in memory.
"""

from __future__ import annotations

import errno
import hashlib
import io
import os
import re
import tempfile
import threading
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import BinaryIO
from urllib.parse import parse_qs, urlparse

__all__ = [
    "SHA256_RE",
    "BlobError",
    "BlobNotFound",
    "BlobHashMismatch",
    "BlobTooLarge",
    "StoreUnavailable",
    "BlobWriter",
    "storage_failure",
    "storage_errors",
    "check_sha256",
    "sha256_bytes",
    "BlobStore",
    "LocalStore",
    "S3Store",
    "open_store",
]

SHA256_RE = re.compile(r"^[0-9a-f]{64}$")
_CHUNK = 1 << 20


class BlobError(Exception):
    """A blob operation failed."""


class BlobNotFound(BlobError, KeyError):
    pass


class BlobHashMismatch(BlobError, ValueError):
    pass


class BlobTooLarge(BlobError, ValueError):
    def __init__(self, limit: int):
        super().__init__(f"more than {limit} bytes (the limit)")
        self.limit = limit


#: errno -> what it means for a store: the conditions that pass (space freed, remounted rw)
STORAGE_ERRNOS = {
    errno.ENOSPC: "full",
    errno.EDQUOT: "full (quota exceeded)",
    errno.EFBIG: "full (file too large for the file system)",
    errno.EROFS: "read-only",
    errno.EACCES: "not writable (permission denied)",
    errno.EPERM: "not writable (operation not permitted)",
    errno.EIO: "failing (I/O error)",
}


class StoreUnavailable(BlobError):
    """The store (or the disk under the farm's data) cannot take this write now: full,
    read-only, unreachable.  Temporary: retry later; nothing was stored."""

    def __init__(self, path: str, reason: str, detail: str = "", what: str = "store"):
        super().__init__(f"{what} {reason}: {path}" + (f" ({detail})" if detail else ""))
        self.path = path
        self.reason = reason


def storage_failure(exc: BaseException, path: str | Path | None = None, what: str = "store") -> StoreUnavailable | None:
    """``exc`` as a :class:`StoreUnavailable` when it is a disk condition that may pass
    (ENOSPC, EDQUOT, EROFS, EACCES, EPERM, EIO), else None (a bug or bad input)."""
    if isinstance(exc, StoreUnavailable):
        return exc
    if isinstance(exc, OSError) and exc.errno in STORAGE_ERRNOS:
        where = str(path or exc.filename or "?")
        return StoreUnavailable(where, STORAGE_ERRNOS[exc.errno], exc.strerror or "", what)
    return None


def check_sha256(sha: str) -> str:
    """``sha`` if it is 64 lower-case hex digits, else ValueError.  The only way to a path."""
    if not isinstance(sha, str) or not SHA256_RE.fullmatch(sha):
        raise ValueError(f"not a sha256 (64 lower-case hex digits): {str(sha)[:80]!r}")
    return sha


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


class BlobStore:
    """The interface.  Subclasses implement ``_has``, ``_size``, ``_put_file``, ``_open``, ``_delete``."""

    def has(self, sha: str) -> bool:
        return self._has(check_sha256(sha))

    def size(self, sha: str) -> int | None:
        """Size in bytes, None when absent."""
        return self._size(check_sha256(sha))

    def missing(self, shas: Iterable[str]) -> list[str]:
        """The hashes of ``shas`` not in the store (order kept, duplicates dropped)."""
        out, seen = [], set()
        for s in shas:
            check_sha256(s)
            if s not in seen:
                seen.add(s)
                if not self._has(s):
                    out.append(s)
        return out

    def put_bytes(self, data: bytes, sha: str | None = None) -> str:
        """Store ``data``; if ``sha`` is given the bytes must hash to it.  Returns the hash."""
        actual = sha256_bytes(data)
        if sha is not None and check_sha256(sha) != actual:
            raise BlobHashMismatch(f"bytes hash to {actual}, not {sha}")
        if not self._has(actual):
            self._put_bytes(actual, data)
        return actual

    def put_file(self, path: Path | str, sha: str | None = None) -> str:
        """Store a file's bytes (streamed); returns the hash."""
        h = hashlib.sha256()
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(_CHUNK), b""):
                h.update(block)
        actual = h.hexdigest()
        if sha is not None and check_sha256(sha) != actual:
            raise BlobHashMismatch(f"{path}: hashes to {actual}, not {sha}")
        if not self._has(actual):
            self._put_file(actual, Path(path))
        return actual

    def put_stream(self, chunks: Iterable[bytes], sha: str, limit: int | None = None) -> int:
        """Store the bytes of ``chunks`` (blocks, never joined in memory), which must hash to
        ``sha``; at most ``limit`` bytes (BlobTooLarge at once past it).  Returns the size."""
        with self.writer(sha, limit) as w:
            for block in chunks:
                w.write(block)
            w.commit()
        return w.size

    def writer(self, sha: str, limit: int | None = None) -> BlobWriter:
        """A :class:`BlobWriter` for a blob that must hash to ``sha`` (a context manager:
        leaving it without ``commit()`` stores nothing)."""
        return BlobWriter(self, check_sha256(sha), limit)

    def probe(self) -> None:
        """Write and delete a small object: StoreUnavailable when the store takes no writes."""
        self._probe(b"bakefarm store probe %d\n" % os.getpid())

    def get_bytes(self, sha: str) -> bytes:
        with self.open(sha) as f:
            return f.read()

    def open(self, sha: str) -> BinaryIO:
        """A readable binary file object; BlobNotFound when absent."""
        return self._open(check_sha256(sha))

    def iter_chunks(self, sha: str, chunk: int = _CHUNK) -> Iterator[bytes]:
        with self.open(sha) as f:
            yield from iter(lambda: f.read(chunk), b"")

    def get_file(self, sha: str, dest: Path | str) -> Path:
        """Copy a blob to ``dest`` atomically, verifying its hash on the way."""
        dest = Path(dest)
        with storage_errors(dest.parent, "disk"):  # the copy's destination, outside the store
            dest.parent.mkdir(parents=True, exist_ok=True)
            h = hashlib.sha256()
            fd, tmp = tempfile.mkstemp(dir=dest.parent, prefix=f".{dest.name}.")
            try:
                with os.fdopen(fd, "wb") as out:
                    for block in self.iter_chunks(sha):
                        h.update(block)
                        out.write(block)
                if h.hexdigest() != sha:
                    raise BlobHashMismatch(f"blob {sha} is corrupt in the store (hashes to {h.hexdigest()})")
                os.replace(tmp, dest)
            except BaseException:
                Path(tmp).unlink(missing_ok=True)
                raise
        return dest

    def delete(self, sha: str) -> None:
        self._delete(check_sha256(sha))

    # backends -------------------------------------------------------------------------
    def _has(self, sha: str) -> bool:  # pragma: no cover - interface
        raise NotImplementedError

    def _size(self, sha: str) -> int | None:  # pragma: no cover
        raise NotImplementedError

    def _put_bytes(self, sha: str, data: bytes) -> None:
        fd, tmp = tempfile.mkstemp(prefix="bakefarm-blob-")
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
            self._put_file(sha, Path(tmp))
        finally:
            Path(tmp).unlink(missing_ok=True)

    def _put_file(self, sha: str, path: Path) -> None:  # pragma: no cover
        raise NotImplementedError

    def _spool(self) -> _Spool:
        """A temporary file that :meth:`_Spool.commit` moves into the store (the default:
        in the system's temporary folder, then ``_put_file``)."""
        return _Spool(self, None)

    def _commit_spool(self, sha: str, path: Path) -> None:
        if not self._has(sha):
            self._put_file(sha, path)

    def _probe(self, data: bytes) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def _open(self, sha: str) -> BinaryIO:  # pragma: no cover
        raise NotImplementedError

    def _delete(self, sha: str) -> None:  # pragma: no cover
        raise NotImplementedError


class LocalStore(BlobStore):
    """Blobs in a directory: ``<root>/<sha[0:2]>/<sha[2:4]>/<sha>``."""

    def __init__(self, root: Path | str):
        self.root = Path(root).absolute()
        self.root.mkdir(parents=True, exist_ok=True)
        self._tmp = self.root / "tmp"
        self._tmp.mkdir(exist_ok=True)
        self._dirs: set[Path] = set()  # blob folders known to exist

    def __repr__(self) -> str:
        return f"LocalStore({str(self.root)!r})"

    def path(self, sha: str) -> Path:
        sha = check_sha256(sha)
        return self.root / sha[:2] / sha[2:4] / sha

    def _has(self, sha: str) -> bool:
        return self.path(sha).is_file()

    def _size(self, sha: str) -> int | None:
        try:
            return self.path(sha).stat().st_size
        except FileNotFoundError:
            return None

    def _write_atomic(self, sha: str, write) -> None:
        dest = self.path(sha)
        with storage_errors(self.root):
            if dest.parent not in self._dirs:  # a mkdir per blob was a third of a small put
                dest.parent.mkdir(parents=True, exist_ok=True)
                self._dirs.add(dest.parent)
            # one name per process and thread, created exclusively (mkstemp's random name was 43 %
            # of a small put); a name a dead process of the same pid left: mkstemp after all
            tmp = str(self._tmp / f"put-{os.getpid()}-{threading.get_ident()}")
            try:
                fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)  # as mkstemp
            except FileExistsError:
                fd, tmp = tempfile.mkstemp(dir=self._tmp, prefix=sha[:16] + ".")
            try:
                with os.fdopen(fd, "wb") as f:
                    write(f)
                try:
                    os.replace(tmp, dest)
                except FileNotFoundError:  # the folder went away since (removed by hand)
                    dest.parent.mkdir(parents=True, exist_ok=True)
                    os.replace(tmp, dest)
            except BaseException:
                Path(tmp).unlink(missing_ok=True)
                raise

    def _spool(self) -> _Spool:
        return _Spool(self, self._tmp, self.root)  # same file system: commit is a rename

    def _commit_spool(self, sha: str, path: Path) -> None:
        dest = self.path(sha)
        with storage_errors(self.root):
            dest.parent.mkdir(parents=True, exist_ok=True)
            os.replace(path, dest)

    def _probe(self, data: bytes) -> None:
        with storage_errors(self.root):
            fd, tmp = tempfile.mkstemp(dir=self._tmp, prefix="probe.")
            try:
                with os.fdopen(fd, "wb") as f:
                    f.write(data)
                    f.flush()
                    os.fsync(f.fileno())
            finally:
                Path(tmp).unlink(missing_ok=True)

    def _put_bytes(self, sha: str, data: bytes) -> None:
        self._write_atomic(sha, lambda f: f.write(data))

    def _put_file(self, sha: str, path: Path) -> None:
        def copy(f):
            with open(path, "rb") as src:
                for block in iter(lambda: src.read(_CHUNK), b""):
                    f.write(block)

        self._write_atomic(sha, copy)

    def _open(self, sha: str) -> BinaryIO:
        try:
            return open(self.path(sha), "rb")
        except FileNotFoundError:
            raise BlobNotFound(sha) from None

    def _delete(self, sha: str) -> None:
        self.path(sha).unlink(missing_ok=True)


class S3Store(BlobStore):
    """Blobs in an S3-compatible bucket, key ``<prefix><sha[0:2]>/<sha>``."""

    def __init__(self, bucket: str, prefix: str = "", *, endpoint_url: str | None = None,
                 region_name: str | None = None, client=None, create_bucket: bool = False, **client_kw):
        if client is None:
            import boto3
            from botocore.config import Config

            # bounded waits: an unreachable store is a 507 / 503 in seconds, not a request hung
            # on boto's default retries (the workers retry 5xx with back-off anyway)
            client_kw.setdefault("config", Config(connect_timeout=5, read_timeout=60,
                                                  retries={"max_attempts": 3, "mode": "standard"}))
            client = boto3.client("s3", endpoint_url=endpoint_url, region_name=region_name, **client_kw)
        self.client = client
        self.bucket = bucket
        self.prefix = prefix.strip("/") + "/" if prefix.strip("/") else ""
        if create_bucket:
            try:
                self.client.head_bucket(Bucket=bucket)
            except Exception:
                self.client.create_bucket(Bucket=bucket)

    def __repr__(self) -> str:
        return f"S3Store(s3://{self.bucket}/{self.prefix})"

    def key(self, sha: str) -> str:
        sha = check_sha256(sha)
        return f"{self.prefix}{sha[:2]}/{sha}"

    def _unreachable(self, key: str, e: Exception) -> StoreUnavailable:
        return StoreUnavailable(f"s3://{self.bucket}/{key}", "unreachable", str(e))

    def _head(self, sha: str):
        from botocore.exceptions import BotoCoreError, ClientError

        try:
            return self.client.head_object(Bucket=self.bucket, Key=self.key(sha))
        except ClientError as e:
            code = str(e.response.get("Error", {}).get("Code", ""))
            if code in ("404", "NoSuchKey", "NotFound"):
                return None
            if code.startswith("5") or code in ("ServiceUnavailable", "SlowDown", "InternalError"):
                raise self._unreachable(self.key(sha), e) from None
            raise BlobError(f"S3 head {self.key(sha)}: {e}") from None
        except BotoCoreError as e:  # no answer (connection refused, timed out)
            raise self._unreachable(self.key(sha), e) from None

    def _has(self, sha: str) -> bool:
        return self._head(sha) is not None

    def _size(self, sha: str) -> int | None:
        h = self._head(sha)
        return None if h is None else int(h["ContentLength"])

    def _s3_write(self, key: str, call) -> None:
        from boto3.exceptions import S3UploadFailedError
        from botocore.exceptions import BotoCoreError, ClientError

        try:
            call()
        except (ClientError, BotoCoreError, S3UploadFailedError) as e:
            raise StoreUnavailable(f"s3://{self.bucket}/{key}", "refused the write", str(e)) from None

    def _put_bytes(self, sha: str, data: bytes) -> None:
        key = self.key(sha)
        self._s3_write(key, lambda: self.client.put_object(Bucket=self.bucket, Key=key, Body=data))

    def _put_file(self, sha: str, path: Path) -> None:
        key = self.key(sha)
        self._s3_write(key, lambda: self.client.upload_file(str(path), self.bucket, key))

    def _probe(self, data: bytes) -> None:
        key = f"{self.prefix}probe/{os.getpid()}"
        self._s3_write(key, lambda: self.client.put_object(Bucket=self.bucket, Key=key, Body=data))
        self._s3_write(key, lambda: self.client.delete_object(Bucket=self.bucket, Key=key))

    def _open(self, sha: str) -> BinaryIO:
        from botocore.exceptions import BotoCoreError, ClientError

        try:
            obj = self.client.get_object(Bucket=self.bucket, Key=self.key(sha))
        except ClientError as e:
            code = str(e.response.get("Error", {}).get("Code", ""))
            if code in ("404", "NoSuchKey", "NotFound"):
                raise BlobNotFound(sha) from None
            raise BlobError(f"S3 get {self.key(sha)}: {e}") from None
        except BotoCoreError as e:
            raise self._unreachable(self.key(sha), e) from None
        body = obj["Body"]
        return _Closing(body)

    def _delete(self, sha: str) -> None:
        key = self.key(sha)
        self._s3_write(key, lambda: self.client.delete_object(Bucket=self.bucket, Key=key))


class storage_errors:
    """Turn the OSErrors of a full / read-only disk under ``path`` into StoreUnavailable."""

    def __init__(self, path: str | Path | None, what: str = "store"):
        self.path, self.what = path, what

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        if exc is not None and not isinstance(exc, StoreUnavailable):
            failure = storage_failure(exc, self.path, self.what)
            if failure is not None:
                raise failure from exc
        return False


class BlobWriter:
    """A blob being streamed in: each ``write`` hashes the block, checks the size limit and
    appends it to a temporary file (in the store's folder for a LocalStore); ``commit()``
    checks the hash and moves the file into place (atomic), else nothing is stored."""

    def __init__(self, store: BlobStore, sha: str, limit: int | None):
        self.store, self.sha, self.limit = store, sha, limit
        self.size = 0
        self._hash = hashlib.sha256()
        self._spool = store._spool()

    def write(self, block: bytes) -> None:
        self.size += len(block)
        if self.limit is not None and self.size > self.limit:
            raise BlobTooLarge(self.limit)
        self._hash.update(block)
        self._spool.write(block)

    def hexdigest(self) -> str:
        return self._hash.hexdigest()

    def commit(self) -> None:
        if self._hash.hexdigest() != self.sha:
            raise BlobHashMismatch(f"the body hashes to {self._hash.hexdigest()}, not {self.sha}")
        self._spool.commit(self.sha)

    def close(self) -> None:
        self._spool.close()

    def __enter__(self) -> BlobWriter:
        return self

    def __exit__(self, kind, exc, tb) -> bool:
        self.close()
        return False


class _Spool:
    """A temporary file; ``commit(sha)`` moves it into the store, ``close()`` removes it
    (if still there)."""

    def __init__(self, store: BlobStore, directory: Path | None, shown: Path | None = None):
        self.store = store
        self.shown = shown or directory or Path(tempfile.gettempdir())
        with storage_errors(self.shown):
            fd, tmp = tempfile.mkstemp(dir=directory, prefix="upload.")
        self.path = Path(tmp)
        self.file = os.fdopen(fd, "wb")

    def write(self, block: bytes) -> None:
        with storage_errors(self.shown):
            self.file.write(block)

    def commit(self, sha: str) -> None:
        with storage_errors(self.shown):
            self.file.close()  # flushes: a full disk shows here at the latest
        self.store._commit_spool(sha, self.path)

    def close(self) -> None:
        try:
            self.file.close()
        except OSError:
            pass
        self.path.unlink(missing_ok=True)


class _Closing(io.RawIOBase):
    """A botocore StreamingBody as a context-managed binary file."""

    def __init__(self, body):
        self._body = body

    def readable(self) -> bool:
        return True

    def read(self, n: int = -1) -> bytes:
        return self._body.read() if n is None or n < 0 else self._body.read(n)

    def readinto(self, b) -> int:
        data = self._body.read(len(b))
        b[: len(data)] = data
        return len(data)

    def close(self) -> None:
        try:
            self._body.close()
        finally:
            super().close()


def open_store(spec: str | Path) -> BlobStore:
    """A store from a settings string: ``DIR``, ``file:///DIR`` or ``s3://bucket/prefix[?endpoint_url=URL&region=R]``."""
    text = str(spec)
    if text.startswith("s3://"):
        u = urlparse(text)
        if not u.netloc:
            raise ValueError(f"{text}: no bucket")
        q = {k: v[-1] for k, v in parse_qs(u.query).items()}
        return S3Store(u.netloc, u.path.lstrip("/"), endpoint_url=q.get("endpoint_url"),
                       region_name=q.get("region"), create_bucket=q.get("create") in ("1", "true"))
    if text.startswith("file://"):
        return LocalStore(urlparse(text).path)
    if "://" in text:
        raise ValueError(f"{text}: unknown store (expected a folder, file:///folder or s3://bucket/prefix)")
    return LocalStore(text)
