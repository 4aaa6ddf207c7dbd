"""Simulated workers: Python clients of the worker protocol (docs/protocol.md) for tests and
the farm benchmark.  They never bake: a result is a synthetic EXR with the job's tile size
and its product's channels (docs/job-format.md), deterministic per job, so two simulated
workers give byte-identical results for the same job, as real ones do.
"""

from __future__ import annotations

import asyncio
import hashlib
import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

__all__ = ["result_exr", "SimulatedWorker", "Lease", "HttpConn", "AsyncSimulatedWorker", "height_jobs"]

_CHANNELS = {
    "irradiance": (("R", "G", "B"), ("valid",), ("n", "var.R", "var.G", "var.B")),
    "ao": (("Y",), ("valid",), ("n", "var.Y")),
    "height": (("Y",), ("valid",), ()),
}


def result_exr(job: dict, *, width: int | None = None, height: int | None = None,
               channels: tuple[str, ...] | None = None) -> bytes:
    """The bytes of a plausible result EXR for ``job`` (overrides make invalid ones)."""
    product = job["product"]
    w = int(width if width is not None else job["tile"]["width"])
    h = int(height if height is not None else job["tile"]["height"])
    values, valid, stats = _CHANNELS[product]
    names = list(channels) if channels is not None else list(values + valid + stats)
    seed = int(hashlib.sha256(job["job_id"].encode()).hexdigest()[:8], 16)
    rng = np.random.default_rng(seed)
    data = rng.random((h, w, len(names)), dtype=np.float32)
    for i, n in enumerate(names):
        if n == "valid":
            data[:, :, i] = 1.0
        elif n == "n":
            data[:, :, i] = float(job.get("samples", 4))
    spec = oiio.ImageSpec(w, h, len(names), oiio.FLOAT)
    spec.channelnames = tuple(names)
    fmts = [oiio.HALF if n in ("R", "G", "B", "valid") or (n == "Y" and product != "height") else oiio.FLOAT
            for n in names]
    spec.channelformats = tuple(oiio.TypeDesc(f) for f in fmts)
    spec.attribute("compression", "zip")
    spec.attribute("DateTime", "")
    spec.attribute("bakefarm:job_id", job["job_id"])
    spec.attribute("bakefarm:product", product)
    spec.attribute("bakefarm:level", int(job["level"]))
    spec.attribute("bakefarm:samples", int(job.get("samples", 4)))
    spec.attribute("bakefarm:seed", str(job.get("seed", 1)))
    spec.attribute("bakefarm:baker_version", "simulated")
    d = "/dev/shm" if os.access("/dev/shm", os.W_OK) else None
    fd, tmp = tempfile.mkstemp(suffix=".exr", dir=d)
    os.close(fd)
    try:
        out = oiio.ImageOutput.create(tmp)
        if out is None or not out.open(tmp, spec):
            raise RuntimeError(f"cannot write EXR: {oiio.geterror()}")
        out.write_image(np.ascontiguousarray(data))
        out.close()
        return Path(tmp).read_bytes()
    finally:
        os.unlink(tmp)


@dataclass
class Lease:
    lease_id: str
    lease_expiry: str
    job: dict


class SimulatedWorker:
    """One worker session over httpx.  Methods return the httpx response (or a Lease)."""

    def __init__(self, server: str, worker_token: str, name: str = "sim", *, timeout: float = 30.0):
        import httpx

        self.http = httpx.Client(base_url=server.rstrip("/") + "/api/v1", timeout=timeout)
        self.worker_token = worker_token
        self.name = name
        self.worker_id: str | None = None
        self.session_token: str | None = None

    def close(self) -> None:
        self.http.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    @property
    def auth(self) -> dict:
        return {"Authorization": f"Bearer {self.session_token}"}

    def register(self, threads: int = 1) -> dict:
        r = self.http.post("/workers/register", json={"name": self.name, "hostname": "localhost",
                                                      "version": "simulated", "threads": threads},
                           headers={"Authorization": f"Bearer {self.worker_token}"})
        r.raise_for_status()
        d = r.json()
        self.worker_id, self.session_token = d["worker_id"], d["session_token"]
        return d

    def lease_raw(self, wait: float = 0.0):
        return self.http.post(f"/workers/{self.worker_id}/lease", params={"wait": wait}, headers=self.auth,
                              timeout=wait * 1.3 + 10)

    def lease(self, wait: float = 0.0) -> Lease | None:
        r = self.lease_raw(wait)
        if r.status_code == 204:
            return None
        r.raise_for_status()
        d = r.json()
        return Lease(d["lease_id"], d["lease_expiry"], d["job"])

    def lease_batch(self, max_jobs: int, wait: float = 0.0) -> list[Lease]:
        """Up to ``max_jobs`` jobs in one call, each its own lease ([] on 204)."""
        r = self.http.post(f"/workers/{self.worker_id}/lease", params={"wait": wait, "max_jobs": max_jobs},
                           headers=self.auth, timeout=wait * 1.3 + 10)
        if r.status_code == 204:
            return []
        r.raise_for_status()
        d = r.json()
        return [Lease(x["lease_id"], x["lease_expiry"], x["job"]) for x in [d, *d["more"]]]

    def heartbeat_batch(self, leases: list[Lease | str], done: int = 0, total: int = 0):
        body = {"leases": [{"lease_id": x.lease_id if isinstance(x, Lease) else x, "done": done, "total": total}
                           for x in leases]}
        return self.http.post("/leases/heartbeat", json=body, headers=self.auth)

    def heartbeat(self, lease: Lease | str, done: int = 0, total: int = 0):
        lid = lease.lease_id if isinstance(lease, Lease) else lease
        return self.http.post(f"/leases/{lid}/heartbeat", json={"done": done, "total": total}, headers=self.auth)

    def upload(self, lease: Lease | str, data: bytes, sha256: str | None = None):
        lid = lease.lease_id if isinstance(lease, Lease) else lease
        sha = sha256 or hashlib.sha256(data).hexdigest()
        return self.http.put(f"/leases/{lid}/result", content=data,
                             headers={**self.auth, "X-Content-SHA256": sha,
                                      "Content-Type": "application/octet-stream"})

    def complete(self, lease: Lease):
        return self.upload(lease, result_exr(lease.job))

    def fail(self, lease: Lease | str, message: str, bad_input: bool = False):
        lid = lease.lease_id if isinstance(lease, Lease) else lease
        return self.http.post(f"/leases/{lid}/failure", json={"message": message, "bad_input": bad_input},
                              headers=self.auth)

    def sign_off(self):
        return self.http.post(f"/workers/{self.worker_id}/sign-off", headers=self.auth)

    def get_blob(self, sha: str):
        return self.http.get(f"/blobs/{sha}", headers=self.auth)

    def run_until_idle(self, *, wait: float = 0.5, max_jobs: int = 10000) -> int:
        """Lease, heartbeat and complete until a lease poll comes back empty."""
        n = 0
        while n < max_jobs:
            lease = self.lease(wait)
            if lease is None:
                return n
            self.heartbeat(lease, 1, 2).raise_for_status()
            r = self.complete(lease)
            if r.status_code not in (200, 201):
                raise RuntimeError(f"upload answered {r.status_code}: {r.text}")
            n += 1
        return n


def height_jobs(template: dict, first: int, count: int, prefix: str = "sim") -> list[dict]:
    """``count`` tiny (1x1) height jobs made from a protocol job document (the spec's fixture)."""
    return [{**template, "job_id": f"{prefix}-{i}", "samples": 1, "tile": {"x": 0, "y": 0, "width": 1, "height": 1}}
            for i in range(first, first + count)]


class HttpConn:
    """One keep-alive HTTP/1.1 connection over asyncio streams: the lightest client there is,
    so that many simulated workers in one process cost the machine little beside the server."""

    def __init__(self, host: str, port: int):
        self.host, self.port = host, port
        self.reader: asyncio.StreamReader | None = None
        self.writer: asyncio.StreamWriter | None = None

    async def open(self) -> None:
        self.reader, self.writer = await asyncio.open_connection(self.host, self.port)

    async def request(self, method: str, path: str, body: bytes = b"",
                      headers: dict | None = None) -> tuple[int, bytes]:
        h = {"Host": f"{self.host}:{self.port}", "Content-Length": str(len(body)), **(headers or {})}
        head = f"{method} {path} HTTP/1.1\r\n" + "".join(f"{k}: {v}\r\n" for k, v in h.items()) + "\r\n"
        self.writer.write(head.encode() + body)
        status = int((await self.reader.readline()).split()[1])
        length, chunked = 0, False
        while True:
            line = await self.reader.readline()
            if line in (b"\r\n", b""):
                break
            k, _, v = line.decode().partition(":")
            k = k.strip().lower()
            if k == "content-length":
                length = int(v)
            elif k == "transfer-encoding" and "chunked" in v.lower():
                chunked = True
        if not chunked:
            return status, (await self.reader.readexactly(length) if length else b"")
        parts = []
        while True:
            n = int((await self.reader.readline()).strip() or b"0", 16)
            parts.append(await self.reader.readexactly(n + 2))
            if n == 0:
                return status, b"".join(p[:-2] for p in parts)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


class AsyncSimulatedWorker:
    """A simulated worker over :class:`HttpConn` (asyncio): register, lease, heartbeat, upload,
    sign off.  Each call returns (status, decoded JSON body or raw bytes)."""

    def __init__(self, server: str, worker_token: str, name: str = "sim"):
        host, port = server.split("//", 1)[1].rstrip("/").rsplit(":", 1)
        self.conn = HttpConn(host, int(port))
        self.worker_token, self.name = worker_token, name
        self.worker_id: str | None = None
        self.auth: dict = {}

    @staticmethod
    def _decode(status: int, data: bytes):
        return status, (json.loads(data) if data[:1] in (b"{", b"[") else data)

    async def register(self, threads: int = 1) -> dict:
        if self.conn.writer is None:
            await self.conn.open()
        body = json.dumps({"name": self.name, "hostname": "localhost", "version": "simulated",
                           "threads": threads}).encode()
        st, d = self._decode(*await self.conn.request("POST", "/api/v1/workers/register", body, {
            "Authorization": f"Bearer {self.worker_token}", "Content-Type": "application/json"}))
        if st != 201:
            raise RuntimeError(f"register answered {st}: {d!r}")
        self.worker_id = d["worker_id"]
        self.auth = {"Authorization": f"Bearer {d['session_token']}"}
        return d

    async def lease(self, wait: float = 0.0, max_jobs: int = 1):
        """One job (``max_jobs`` 1), or up to ``max_jobs`` each with its own lease (the answer's
        first job and its ``more``)."""
        q = f"wait={wait}" + (f"&max_jobs={max_jobs}" if max_jobs != 1 else "")
        return self._decode(*await self.conn.request("POST", f"/api/v1/workers/{self.worker_id}/lease?{q}",
                                                     b"", self.auth))

    async def heartbeat_batch(self, lease_ids: list[str], done: int = 1, total: int = 1):
        body = json.dumps({"leases": [{"lease_id": lid, "done": done, "total": total} for lid in lease_ids]}).encode()
        return self._decode(*await self.conn.request("POST", "/api/v1/leases/heartbeat", body,
                                                     {**self.auth, "Content-Type": "application/json"}))

    async def heartbeat(self, lease_id: str, done: int = 1, total: int = 1):
        body = json.dumps({"done": done, "total": total}).encode()
        return self._decode(*await self.conn.request("POST", f"/api/v1/leases/{lease_id}/heartbeat", body,
                                                     {**self.auth, "Content-Type": "application/json"}))

    async def upload(self, lease_id: str, data: bytes, sha256: str | None = None):
        sha = sha256 or hashlib.sha256(data).hexdigest()
        return self._decode(*await self.conn.request("PUT", f"/api/v1/leases/{lease_id}/result", data, {
            **self.auth, "X-Content-SHA256": sha, "Content-Type": "application/octet-stream"}))

    async def sign_off(self):
        return self._decode(*await self.conn.request("POST", f"/api/v1/workers/{self.worker_id}/sign-off", b"",
                                                     self.auth))

    def close(self) -> None:
        self.conn.close()
