"""bakefarm.store: content-addressed blobs, local directory and S3-compatible backends."""

from __future__ import annotations

import hashlib

import pytest

from bakefarm.store import BlobHashMismatch, BlobNotFound, LocalStore, check_sha256, open_store

DATA = b"zone geometry bytes"
SHA = hashlib.sha256(DATA).hexdigest()


def _exercise(store, tmp_path):
    assert not store.has(SHA) and store.size(SHA) is None
    assert store.missing([SHA, SHA]) == [SHA]
    assert store.put_bytes(DATA) == SHA
    assert store.put_bytes(DATA, SHA) == SHA  # duplicate writes are harmless
    assert store.has(SHA) and store.size(SHA) == len(DATA)
    assert store.get_bytes(SHA) == DATA
    assert store.missing([SHA]) == []
    with pytest.raises(BlobHashMismatch):
        store.put_bytes(b"other", SHA)
    f = tmp_path / "f.bin"
    f.write_bytes(b"x" * 3_000_000)
    big = store.put_file(f)
    assert store.get_file(big, tmp_path / "out" / "copy.bin").read_bytes() == f.read_bytes()
    with pytest.raises(BlobNotFound):
        store.open("0" * 64)
    for bad in ("../../etc/passwd", "..", "/etc/passwd", SHA.upper(), SHA[:-1], SHA + "0", "0" * 63 + "/",
                "0" * 62 + "..", ""):
        for op in (store.has, store.size, store.open, store.delete, lambda s: store.put_bytes(DATA, s)):
            with pytest.raises(ValueError):
                op(bad)
    store.delete(big)
    assert not store.has(big)


def test_local_store(tmp_path):
    store = LocalStore(tmp_path / "blobs")
    _exercise(store, tmp_path)
    assert store.path(SHA) == tmp_path / "blobs" / SHA[:2] / SHA[2:4] / SHA
    assert all(p.resolve().is_relative_to((tmp_path / "blobs").resolve()) for p in (tmp_path / "blobs").rglob("*"))
    assert not list((tmp_path / "blobs" / "tmp").iterdir())  # no temporary files left behind


def test_check_sha256_is_the_only_way_to_a_name():
    assert check_sha256(SHA) == SHA
    for bad in ("../x", SHA + "\n", " " + SHA, None, 5):
        with pytest.raises(ValueError):
            check_sha256(bad)


def test_open_store_specs(tmp_path):
    assert isinstance(open_store(tmp_path / "a"), LocalStore)
    assert isinstance(open_store(f"file://{tmp_path / 'b'}"), LocalStore)
    with pytest.raises(ValueError):
        open_store("ftp://somewhere/x")


# The S3 backend is tested against a real S3-compatible server (SeaweedFS):
# tests/farm/test_s3_store.py runs _exercise above on it.
