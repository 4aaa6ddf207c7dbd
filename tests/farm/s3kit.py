"""A real S3-compatible server for the tests: SeaweedFS (``weed server`` with its filer and S3
gateway), built from the Go module proxy by ``make setup`` into build/tools/weed.

    with SeaweedS3(tmp_path / "s3") as s3:       # on 127.0.0.1, free ports
        store = s3.store_spec("farm-blobs", "prefix")   # s3://farm-blobs/prefix?endpoint_url=...&create=1
        s3.stop(); s3.start()                    # the same data and ports again

``cmd_prefix`` runs it elsewhere, e.g. inside a network namespace (``Host.cmd``).  No identities
are configured, so the gateway accepts any credentials (the tests set dummy ones).  Telemetry is
off.  A missing binary fails the test, naming ``make setup``.
"""

from __future__ import annotations

import os
import socket
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import pytest

__all__ = ["SeaweedS3", "weed_binary", "CREDENTIALS"]

REPO = Path(__file__).resolve().parents[2]
CREDENTIALS = {"AWS_ACCESS_KEY_ID": "bakefarm-test", "AWS_SECRET_ACCESS_KEY": "bakefarm-test-secret",
               "AWS_DEFAULT_REGION": "us-east-1"}


def weed_binary() -> Path:
    exe = Path(os.environ.get("BAKEFARM_WEED", REPO / "build" / "tools" / "weed"))
    if not exe.is_file():
        pytest.fail(f"SeaweedFS (the tests' S3 server) is not built: {exe} is missing: run make setup "
                    "(or set BAKEFARM_WEED)")
    return exe


def _free_ports(n: int, ip: str) -> list[int]:
    socks = []
    try:
        for _ in range(n):
            s = socket.socket()
            s.bind((ip, 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


class SeaweedS3:
    """``weed server`` (master, volume, filer, S3 gateway) on ``ip``; data under ``root``."""

    ROLES = ("master", "volume", "filer", "s3")

    def __init__(self, root: Path, ip: str = "127.0.0.1", *, cmd_prefix: Callable[[list[str]], list[str]] | None = None,
                 ports: dict[str, int] | None = None):
        self.root, self.ip = Path(root), ip
        self.root.mkdir(parents=True, exist_ok=True)
        self.cmd_prefix = cmd_prefix or (lambda argv: argv)
        if ports is None:
            free = _free_ports(2 * len(self.ROLES), "127.0.0.1" if cmd_prefix else ip)
            ports = {}
            for i, role in enumerate(self.ROLES):
                ports[role], ports[role + ".grpc"] = free[2 * i], free[2 * i + 1]
        self.ports = ports
        self.endpoint = f"http://{ip}:{ports['s3']}"
        self.proc: subprocess.Popen | None = None
        self.log = self.root / "weed.log"

    def argv(self) -> list[str]:
        p = self.ports
        return [str(weed_binary()), "server", f"-dir={self.root / 'data'}", f"-ip={self.ip}", f"-ip.bind={self.ip}",
                f"-master.port={p['master']}", f"-master.port.grpc={p['master.grpc']}", "-master.telemetry=false",
                "-master.volumeSizeLimitMB=64", f"-volume.port={p['volume']}", f"-volume.port.grpc={p['volume.grpc']}",
                "-volume.max=100", "-filer", f"-filer.port={p['filer']}", f"-filer.port.grpc={p['filer.grpc']}",
                "-s3", f"-s3.port={p['s3']}", f"-s3.port.grpc={p['s3.grpc']}", "-s3.port.iceberg=0", "-s3.port.lance=0"]

    def client(self):
        import boto3
        from botocore.config import Config

        return boto3.client("s3", endpoint_url=self.endpoint, region_name=CREDENTIALS["AWS_DEFAULT_REGION"],
                            aws_access_key_id=CREDENTIALS["AWS_ACCESS_KEY_ID"],
                            aws_secret_access_key=CREDENTIALS["AWS_SECRET_ACCESS_KEY"],
                            config=Config(connect_timeout=2, read_timeout=30, retries={"max_attempts": 1}))

    def start(self, timeout: float = 120.0) -> SeaweedS3:
        (self.root / "data").mkdir(exist_ok=True)
        self.proc = subprocess.Popen(self.cmd_prefix(self.argv()), stdout=open(self.log, "ab"),
                                     stderr=subprocess.STDOUT)
        # ready when the gateway takes a write: the master, a volume and the filer are all up
        c = self.client()
        deadline = time.monotonic() + timeout
        last = None
        while True:
            if self.proc.poll() is not None:
                raise RuntimeError(f"weed server exited {self.proc.returncode}: {self.log.read_text()[-3000:]}")
            try:
                try:
                    c.head_bucket(Bucket="bakefarm-ready")
                except Exception:
                    c.create_bucket(Bucket="bakefarm-ready")
                c.put_object(Bucket="bakefarm-ready", Key="probe", Body=b"ready")
                return self
            except Exception as e:  # not yet
                last = e
            if time.monotonic() > deadline:
                self.stop()
                raise RuntimeError(f"SeaweedFS's S3 gateway at {self.endpoint} took no write in {timeout:g} s: {last}")
            time.sleep(0.3)

    def store_spec(self, bucket: str, prefix: str = "") -> str:
        return f"s3://{bucket}/{prefix}?endpoint_url={self.endpoint}&create=1"

    def keys(self, bucket: str) -> set[str]:
        c, out, token = self.client(), set(), None
        while True:
            kw = {"Bucket": bucket, **({"ContinuationToken": token} if token else {})}
            page = c.list_objects_v2(**kw)
            out |= {o["Key"] for o in page.get("Contents", [])}
            token = page.get("NextContinuationToken")
            if not token:
                return out

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.proc = None

    def __enter__(self) -> SeaweedS3:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
