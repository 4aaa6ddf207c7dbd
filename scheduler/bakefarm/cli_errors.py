"""What the ``bakefarm`` command tells a person when something goes wrong: one line, an exit code.

Every command raises a :class:`CliError` (or lets a known library error through); ``cli.main``
turns it into ONE line on stderr, ``bakefarm: error: <what went wrong>: <what to do>``, and its
exit code.  No command catches errors for itself and no traceback reaches the terminal
(``BAKEFARM_DEBUG=1`` shows it for a bug report).

Exit codes (docs/farm.md, "Errors and exit codes"):

* 2 -- the command line or a local input is wrong: a bad flag, a missing token, an invalid zone,
  a malformed URL.  Nothing was contacted; the same command fails the same way.
* 1 -- something the command needed failed or refused at run time: the scheduler is unreachable
  or answered with an error (a refused token, an unknown bake id, a conflict), the database or
  the repository cannot be opened or fetched, a bake failed.
* 130 -- interrupted (Ctrl-C).
"""

from __future__ import annotations

import errno
import re

__all__ = ["CliError", "UsageError", "ServerUnreachable", "ApiError", "describe", "one_line",
           "SERVER_HINT"]

SERVER_HINT = "start it with `bakefarm serve`, or point --server / BAKEFARM_SERVER at it"


class CliError(Exception):
    """A failure at run time that the person can act on: exit code 1."""

    exit_code = 1


class UsageError(CliError):
    """Bad usage or bad local input: exit code 2."""

    exit_code = 2


class ServerUnreachable(CliError):
    """No HTTP answer from the scheduler (refused, timed out, unknown host, cut off)."""

    def __init__(self, server: str, reason: str):
        self.server, self.reason = server, reason
        super().__init__(f"cannot reach the scheduler at {server} ({reason}): {SERVER_HINT}")


class ApiError(CliError):
    """The scheduler answered with an HTTP error.  ``what`` is the action (``cancel``, ``status``...);
    ``token_env``/``token_flag`` name where the credential of this call comes from."""

    def __init__(self, what: str, status: int, detail: str, server: str, *, field: str | None = None,
                 token_env: str | None = None, token_flag: str = "--token", scheduler: bool = True):
        self.what, self.status, self.detail, self.server, self.field = what, status, detail, server, field
        self.scheduler = scheduler  # False: the answer was not the scheduler's (not JSON)
        super().__init__(f"{what}: {self._explain(token_env, token_flag)}")

    def _explain(self, token_env: str | None, token_flag: str) -> str:
        said = f"{self.detail} (field {self.field})" if self.field else self.detail
        at = f"the scheduler at {self.server}"
        if not self.scheduler and self.status < 500:
            return (f"the server at {self.server} answered HTTP {self.status} ({said[:120]}), not as the scheduler "
                    "does: is --server / BAKEFARM_SERVER the scheduler's URL?")
        if self.status in (401, 403):
            if token_env is None:
                return f"{at} refused the call (HTTP {self.status}: {said})"
            return (f"{at} refused the token (HTTP {self.status}: {said}): pass {token_flag} or set {token_env} "
                    f"to the token `bakefarm serve` was given ({_serve_flag(token_env)})")
        if self.status == 404:
            return f"{said} (HTTP 404 from {at}): `bakefarm status` lists the bakes it knows"
        if self.status >= 500:
            return f"{at} failed (HTTP {self.status}: {said}): see the scheduler's log"
        return f"{said} (HTTP {self.status})"


def _serve_flag(token_env: str) -> str:
    name = token_env.removeprefix("BAKEFARM_").lower().replace("_", "-")
    return f"--{name} or {token_env}"


def one_line(text: str) -> str:
    """Join a multi-line message (SQL driver errors, libgit2...) into one line."""
    return " | ".join(part.strip() for part in str(text).splitlines() if part.strip())


def problem_detail(response) -> tuple[str, str | None]:
    """(detail, field) of an error body: ``{"detail": str, "field": ...}``, an RFC 9457 problem
    (``title``/``detail``), FastAPI's ``detail`` list, or plain text."""
    try:
        body = response.json()
    except ValueError:
        text = "" if "html" in response.headers.get("content-type", "") else one_line(response.text[:300])
        return (text or response.reason_phrase or "no detail"), None
    if not isinstance(body, dict):
        return one_line(str(body)[:300]), None
    detail = body.get("detail") or body.get("title") or "no detail"
    if isinstance(detail, list):  # pydantic errors: the first one names the field
        first = detail[0] if detail and isinstance(detail[0], dict) else {}
        loc = ".".join(str(p) for p in first.get("loc", ()) if p != "body")
        detail = f"{loc}: {first.get('msg')}" if loc else str(first.get("msg", detail))
    field = body.get("field")
    return one_line(str(detail)), (str(field) if field else None)


def _server_of(exc) -> str:
    try:
        u = exc.request.url
    except (AttributeError, RuntimeError):  # httpx raises RuntimeError when no request is attached
        return "the configured server"
    port = f":{u.port}" if u.port else ""
    return f"{u.scheme}://{u.host}{port}"


_DNS = re.compile(r"name or service not known|nodename nor servname|temporary failure in name resolution|"
                  r"no address associated|errno -[235]\b", re.I)


def _transport_reason(exc) -> str:
    import httpx

    if isinstance(exc, httpx.TimeoutException):
        return "no answer: timed out"
    text = str(exc)
    cause = exc.__cause__ or exc.__context__
    errnos = {getattr(e, "errno", None) for e in (exc, cause, getattr(cause, "__context__", None)) if e is not None}
    if errno.ECONNREFUSED in errnos or "connection refused" in text.lower():
        return "connection refused"
    if _DNS.search(text):
        try:
            host = exc.request.url.host
        except (AttributeError, RuntimeError):
            host = "the host"
        return f"unknown host {host}"
    if isinstance(exc, httpx.RemoteProtocolError):
        return f"the connection broke: {one_line(text) or 'the server closed it'}"
    return one_line(text) or type(exc).__name__


def describe(exc: BaseException) -> CliError | None:
    """The :class:`CliError` for a library error a command let through, or None if unknown."""
    if isinstance(exc, CliError):
        return exc
    try:
        import httpx
    except ImportError:  # pragma: no cover - httpx is a dependency
        httpx = None
    if httpx is not None:
        if isinstance(exc, (httpx.UnsupportedProtocol, httpx.InvalidURL)):
            return UsageError(f"bad scheduler URL ({one_line(str(exc))}): set --server / BAKEFARM_SERVER to "
                              "http://HOST:PORT")
        if isinstance(exc, httpx.TransportError):
            return ServerUnreachable(_server_of(exc), _transport_reason(exc))
        if isinstance(exc, httpx.DecodingError):
            return CliError(f"the server at {_server_of(exc)} sent an answer that is not the scheduler's: "
                            "check --server / BAKEFARM_SERVER")
    return None
