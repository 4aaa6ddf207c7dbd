"""A smart-HTTP git remote for tests: ``git http-backend`` (CGI) behind http.server on 127.0.0.1.

Studios push over HTTP(S) or SSH, not ``file://``; this serves every bare repository under
``root`` at ``http://127.0.0.1:<ephemeral port>/<name>.git`` with the real receive-pack and
upload-pack, and (optionally) HTTP Basic authentication, whose user becomes ``REMOTE_USER``
(http-backend then allows pushes).  Each request runs one ``git http-backend`` process.
"""

from __future__ import annotations

import base64
import os
import subprocess
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import quote, unquote

__all__ = ["GitHttpServer"]


class _Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"
    server: _Server

    def log_message(self, fmt, *args):  # quiet: the test prints what matters
        pass

    def do_GET(self):
        self._cgi()

    def do_POST(self):
        self._cgi()

    def _user(self) -> str | None:
        auth = self.headers.get("Authorization", "")
        if not auth.startswith("Basic "):
            return None
        try:
            user, _, password = base64.b64decode(auth[6:]).decode("utf-8").partition(":")
        except (ValueError, UnicodeDecodeError):
            return None
        return user if self.server.users.get(user) == password else None

    def _body(self) -> bytes:
        if self.headers.get("Transfer-Encoding", "").lower() == "chunked":
            out = bytearray()
            while True:
                size = int(self.rfile.readline().split(b";")[0].strip() or b"0", 16)
                if size == 0:
                    while self.rfile.readline() not in (b"\r\n", b"\n", b""):
                        pass
                    return bytes(out)
                out += self.rfile.read(size)
                self.rfile.readline()
        n = int(self.headers.get("Content-Length") or 0)
        return self.rfile.read(n) if n else b""

    def _cgi(self):
        body = self._body()
        user = "anonymous"
        if self.server.users:
            user = self._user()
            if user is None:
                self.server.refused += 1
                self.send_response(401)
                self.send_header("WWW-Authenticate", 'Basic realm="git"')
                self.send_header("Content-Length", "0")
                self.end_headers()
                return
        self.server.requests += 1
        path, _, query = self.path.partition("?")
        env = {
            "PATH": os.environ.get("PATH", "/usr/bin:/bin"),
            "GIT_PROJECT_ROOT": str(self.server.root),
            "GIT_HTTP_EXPORT_ALL": "1",
            "GIT_CONFIG_NOSYSTEM": "1",
            "GIT_CONFIG_GLOBAL": "/dev/null",
            "REQUEST_METHOD": self.command,
            "PATH_INFO": unquote(path),
            "QUERY_STRING": query,
            "CONTENT_TYPE": self.headers.get("Content-Type", ""),
            "CONTENT_LENGTH": str(len(body)),
            "REMOTE_USER": user,
            "REMOTE_ADDR": self.client_address[0],
        }
        if self.headers.get("Content-Encoding"):
            env["HTTP_CONTENT_ENCODING"] = self.headers["Content-Encoding"]
        if self.headers.get("Git-Protocol"):
            env["GIT_PROTOCOL"] = self.headers["Git-Protocol"]
        r = subprocess.run(["git", "http-backend"], input=body, env=env, capture_output=True)
        head, sep, out = r.stdout.partition(b"\r\n\r\n")
        if not sep:
            head, sep, out = r.stdout.partition(b"\n\n")
        status, headers = 200, []
        for line in head.decode("latin-1").splitlines():
            name, _, value = line.partition(":")
            if name.lower() == "status":
                status = int(value.strip().split()[0])
            elif name:
                headers.append((name.strip(), value.strip()))
        if r.returncode != 0 and not sep:
            status, out, headers = 500, r.stderr, [("Content-Type", "text/plain")]
        self.send_response(status)
        for name, value in headers:
            if name.lower() not in ("content-length", "transfer-encoding"):
                self.send_header(name, value)
        self.send_header("Content-Length", str(len(out)))
        self.end_headers()
        self.wfile.write(out)


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    root: Path
    users: dict[str, str]
    requests = 0
    refused = 0
    handler_errors = 0

    def handle_error(self, request, client_address):
        # a git client killed mid-request (the race ends its pushers) lands here; the default
        # prints a trace to sys.stderr from this thread, into whichever test captures it then
        self.handler_errors += 1


class GitHttpServer:
    """``with GitHttpServer(root, users={"ada": "pw"}) as srv: srv.url("assets.git", "ada")``."""

    def __init__(self, root: Path | str, users: dict[str, str] | None = None):
        self.httpd = _Server(("127.0.0.1", 0), _Handler)
        self.httpd.root = Path(root).absolute()
        self.httpd.users = dict(users or {})
        self.port = self.httpd.server_address[1]
        self._thread = threading.Thread(target=self.httpd.serve_forever, name="git-http", daemon=True)

    def url(self, name: str, user: str | None = None) -> str:
        auth = ""
        if user is not None:
            auth = f"{quote(user, safe='')}:{quote(self.httpd.users[user], safe='')}@"
        return f"http://{auth}127.0.0.1:{self.port}/{name}"

    @property
    def requests(self) -> int:
        return self.httpd.requests

    @property
    def refused(self) -> int:
        return self.httpd.refused

    def start(self) -> GitHttpServer:
        self._thread.start()
        return self

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()
