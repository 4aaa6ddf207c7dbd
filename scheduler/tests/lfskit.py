"""A real Git LFS server for tests: giftless (PyPI) on 127.0.0.1, local storage, HTTP Basic
users of the test's choosing; and git-lfs (Debian) set up in a clone.

giftless 0.6.2 needs two settings to take uploads: no pre-authorised action tokens (its JWT
provider refuses the tokens it issues itself with PyJWT 2.10+, whose ``sub`` must be a
string) and an authenticator whose users may write (``allow_anon:read_write`` checks
per-object writes against an empty permission set). ``authenticate`` below is that
authenticator: Basic credentials listed in ``LFSKIT_USERS`` (``user:password,...``).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import vcskit

HERE = Path(__file__).resolve().parent


def authenticate(request):
    """giftless AUTH_PROVIDERS entry: an identity that may read and write everything, for a
    user of LFSKIT_USERS with the right password; None (401) otherwise."""
    from giftless.auth.identity import DefaultIdentity, Permission

    users = dict(u.split(":", 1) for u in os.environ.get("LFSKIT_USERS", "").split(",") if ":" in u)
    auth = request.authorization
    if auth is None or users.get(auth.username) != auth.password:
        return None

    class User(DefaultIdentity):
        def is_authorized(self, organization, repo, permission, oid=None):
            return permission in Permission.all()

    return User(name=auth.username)


SERVE = """
import sys
from werkzeug.serving import make_server
from giftless.app import init_app
server = make_server("127.0.0.1", int(sys.argv[2]), init_app(), threaded=True)
with open(sys.argv[1] + ".tmp", "w") as f:
    f.write(str(server.server_port))
import os
os.replace(sys.argv[1] + ".tmp", sys.argv[1])
server.serve_forever()
"""

CONFIG = """
AUTH_PROVIDERS:
  - lfskit:authenticate
PRE_AUTHORIZED_ACTION_PROVIDER: null
LEGACY_ENDPOINTS: false
TRANSFER_ADAPTERS:
  basic:
    factory: giftless.transfer.basic_streaming:factory
    options:
      storage_class: giftless.storage.local_storage:LocalStorage
      storage_options:
        path: {storage}
"""


@dataclass
class LfsServer:
    proc: subprocess.Popen
    port: int
    storage: Path
    log: Path

    def url(self, org: str = "studio", repo: str = "assets") -> str:
        return f"http://127.0.0.1:{self.port}/{org}/{repo}.git/info/lfs"

    def objects(self) -> dict[str, int]:
        """oid -> size of every object the server stores."""
        return {p.name: p.stat().st_size for p in self.storage.rglob("*") if p.is_file()}

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)


def start_server(tmp: Path, users: dict[str, str], port: int = 0) -> LfsServer:
    """giftless on 127.0.0.1 (``port`` 0: a free one), its objects under ``tmp/lfs-storage``."""
    tmp.mkdir(parents=True, exist_ok=True)
    storage = tmp / "lfs-storage"
    config = tmp / "giftless.yaml"
    config.write_text(CONFIG.format(storage=storage))
    port_file, log = tmp / "port", tmp / "giftless.log"
    port_file.unlink(missing_ok=True)
    env = {
        **os.environ,
        "GIFTLESS_CONFIG_FILE": str(config),
        "PYTHONPATH": str(HERE),
        "LFSKIT_USERS": ",".join(f"{u}:{p}" for u, p in users.items()),
    }
    with open(log, "ab") as out:
        proc = subprocess.Popen(
            [sys.executable, "-c", SERVE, str(port_file), str(port)],
            cwd=tmp,
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
        )
    deadline = time.monotonic() + 30
    while not port_file.exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise RuntimeError(f"giftless did not start: {log.read_text()[-2000:]}")
        time.sleep(0.05)
    return LfsServer(proc, int(port_file.read_text()), storage, log)


def credential_env(user: str, password: str) -> dict[str, str]:
    """git (and git-lfs, which reads git's configuration) answer an LFS server's 401 with these."""
    helper = f"!f() {{ test \"$1\" = get && printf 'username={user}\\npassword={password}\\n'; }}; f"
    return {"GIT_CONFIG_COUNT": "1", "GIT_CONFIG_KEY_0": "credential.helper", "GIT_CONFIG_VALUE_0": helper}


def lfs_clone(work: Path, lfs_url: str | None, patterns: list[str]) -> None:
    """git-lfs in a clone: hooks installed, the server in .lfsconfig, ``patterns`` tracked."""
    vcskit.git(work, "lfs", "install", "--local")
    if lfs_url is not None:
        (work / ".lfsconfig").write_text(f"[lfs]\n\turl = {lfs_url}\n")
    for pattern in patterns:
        vcskit.git(work, "lfs", "track", pattern)
