"""Simulated workers: Python clients of the worker protocol (docs/protocol.md) for tests and
the farm benchmark.  They never bake: a result is a synthetic EXR with the job's tile size
and its product's channels (docs/job-format.md), deterministic per job, so two simulated
workers give byte-identical results for the same job, as real ones do.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

__all__ = ["result_exr", "SimulatedWorker", "Lease"]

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
