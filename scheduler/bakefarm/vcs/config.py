"""Configuration of the asset-repository watcher and check-in (docs/vcs.md).

Everything a deployment may want to change is here: which repository and branch, where the
mirror lives, the farm's commit identity, where baked files go, the quality commit bakes use,
how often to poll and how hard to push.  ``VcsConfig.from_env()`` reads ``BAKEFARM_VCS_*``.
"""

from __future__ import annotations

import logging
import os
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

__all__ = ["VcsConfig", "ConfigError", "TRAILER_SOURCE", "TRAILER_INPUTS", "TRAILER_REMOVED", "redact",
           "split_credentials"]

#: the trailer naming the commit whose inputs were baked (exactly one per check-in)
TRAILER_SOURCE = "Bakefarm-Source-Commit"
#: one per product checked in: ``<inputs hash> <product key>``
TRAILER_INPUTS = "Bakefarm-Inputs-Hash"
#: one per baked folder removed because its zone or time of day was deleted
TRAILER_REMOVED = "Bakefarm-Removed"

_BRANCH_RE = re.compile(r"^(?!/)(?!.*//)(?!.*\.\.)(?!.*@\{)[A-Za-z0-9._/-]{1,200}(?<!/)(?<!\.lock)$")
_PREFIX_RE = re.compile(r"^[A-Za-z0-9._-]+(/[A-Za-z0-9._-]+)*$")


_URL_USERINFO_RE = re.compile(r"(?P<scheme>[A-Za-z][A-Za-z0-9+.-]*://)(?P<userinfo>[^/@\s]+)@")


def redact(text: str) -> str:
    """``text`` with the secrets of every URL in it hidden: ``https://u:p@h`` -> ``https://u:***@h``.

    An http(s) user name without a password is usually a token (``https://<token>@host``) and
    is hidden too; an ssh user name (``ssh://git@host``) is not a secret and is kept.
    """

    def hide(m: re.Match) -> str:
        scheme, userinfo = m["scheme"], m["userinfo"]
        user, sep, _ = userinfo.partition(":")
        if sep:
            return f"{scheme}{user}:***@"
        if scheme.lower().startswith("http"):
            return f"{scheme}***@"
        return m[0]

    return _URL_USERINFO_RE.sub(hide, str(text))


def split_credentials(url: str) -> tuple[str, str | None, str | None]:
    """(the URL without user:password, user, password) of an http(s) URL; others unchanged.

    The git CLI gets the URL without them (its command line is world-readable) and the
    credentials through the environment (see :meth:`bakefarm.vcs.repo.AssetRepo._git`).
    """
    from urllib.parse import unquote, urlsplit, urlunsplit

    parts = urlsplit(url)
    if parts.scheme.lower() not in ("http", "https") or "@" not in parts.netloc:
        return url, None, None
    userinfo, _, hostport = parts.netloc.rpartition("@")
    user, _, password = userinfo.partition(":")
    return urlunsplit(parts._replace(netloc=hostport)), unquote(user), unquote(password)


class _RedactUrls(logging.Filter):
    """Every line of the ``bakefarm.vcs`` logger goes out with URL credentials hidden."""

    def filter(self, record: logging.LogRecord) -> bool:
        msg = record.getMessage()
        safe = redact(msg)
        if safe != msg:
            record.msg, record.args = safe, None
        for k in ("url", "detail", "error"):
            v = record.__dict__.get(k)
            if isinstance(v, str):
                record.__dict__[k] = redact(v)
        return True


logging.getLogger("bakefarm.vcs").addFilter(_RedactUrls())


class ConfigError(ValueError):
    """A bad setting; the message names it."""


@dataclass(frozen=True)
class VcsConfig:
    """Where to watch and how to check in.

    ``repo`` is a local path or a URL.  A URL (``https://``, ``ssh://``, ``git@host:path``,
    ``file://``) is fetched into a bare mirror at ``mirror_dir``; a local path to a repository
    is used in place (read, and check-in commits go straight onto its branch, with a
    compare-and-swap on the reference).  ``push`` decides whether check-ins are pushed
    (mirror mode only; a local repository needs no push).
    """

    repo: str
    branch: str = "main"
    mirror_dir: Path = Path("farm/vcs/mirror.git")
    state_path: Path = Path("farm/vcs/state.json")
    work_dir: Path = Path("farm/vcs/work")
    poll_interval_s: float = 30.0
    author_name: str = "bakefarm"
    author_email: str = "bakefarm@localhost"
    zones_dir: str = "zones"
    baked_dir: str = "baked"
    quality: str = "final"
    samples: int | None = None  # override of the quality's samples (tests, demos)
    baker_version: str | None = None  # default: the scheduler's version (see changes.baker_version)
    push_attempts: int = 5
    push_backoff_s: float = 0.5
    # a ready product's objects go to the remote (a staging ref) while the rest of its commit bakes
    push_ahead: bool = True
    group_wait_s: float = 600.0  # how long done products wait for the rest of their source commit
    previews: bool = True
    remote_name: str = "origin"
    # webhook secrets (any may be empty: that provider is then refused)
    github_secret: str = field(default="", repr=False)
    gitea_secret: str = field(default="", repr=False)
    gitlab_token: str = field(default="", repr=False)
    # repository names the webhook accepts (besides any URL equal to ``repo``): "owner/name"
    webhook_repos: tuple[str, ...] = ()
    # the Git LFS server (bakefarm.vcs.lfs); empty: .lfsconfig's lfs.url, else derived from ``repo``
    lfs_url: str = field(default="", repr=False)

    def __post_init__(self):
        if not self.repo or not str(self.repo).strip():
            raise ConfigError("vcs repo: is empty (a local path or a URL)")
        if not _BRANCH_RE.match(self.branch):
            raise ConfigError(f"vcs branch: {self.branch!r} is not a valid branch name")
        for name in ("zones_dir", "baked_dir"):
            v = getattr(self, name)
            if not _PREFIX_RE.match(v) or any(part in (".", "..") for part in v.split("/")):
                raise ConfigError(f"vcs {name}: {v!r} is not a relative folder path")
        if self.zones_dir == self.baked_dir or self.baked_dir.startswith(self.zones_dir + "/") \
                or self.zones_dir.startswith(self.baked_dir + "/"):
            raise ConfigError("vcs baked_dir and zones_dir must not contain each other")
        if "@" not in self.author_email or "\n" in self.author_email + self.author_name:
            raise ConfigError(f"vcs author_email: {self.author_email!r} is not an e-mail address")
        if not self.author_name.strip():
            raise ConfigError("vcs author_name: is empty")
        if self.poll_interval_s <= 0:
            raise ConfigError("vcs poll_interval_s: must be positive")
        if self.push_attempts < 1:
            raise ConfigError("vcs push_attempts: must be at least 1")
        if self.samples is not None and self.samples < 1:
            raise ConfigError("vcs samples: must be at least 1")

    # ------------------------------------------------------------------ derived
    @property
    def is_url(self) -> bool:
        return is_url(self.repo)

    @property
    def display_repo(self) -> str:
        """``repo`` as logs, errors and the API show it: URL credentials hidden."""
        return redact(self.repo)

    @property
    def branch_ref(self) -> str:
        return f"refs/heads/{self.branch}"

    def tracking_ref(self) -> str:
        """Where the mirror keeps the watched branch."""
        return f"refs/remotes/{self.remote_name}/{self.branch}" if self.is_url else self.branch_ref

    def with_(self, **kw) -> VcsConfig:
        return replace(self, **kw)

    @classmethod
    def for_data_dir(cls, data_dir: Path | str, repo: str, **kw) -> VcsConfig:
        """Mirror, state and scratch space under ``<data_dir>/vcs``."""
        d = Path(data_dir).absolute() / "vcs"
        kw.setdefault("mirror_dir", d / "mirror.git")
        kw.setdefault("state_path", d / "state.json")
        kw.setdefault("work_dir", d / "work")
        return cls(repo=repo, **kw)

    @classmethod
    def from_env(cls, data_dir: Path | str, env: dict | None = None, **overrides) -> VcsConfig | None:
        """``BAKEFARM_VCS_REPO`` (required, else None) and friends; ``overrides`` win."""
        env = os.environ if env is None else env
        repo = overrides.pop("repo", None) or env.get("BAKEFARM_VCS_REPO")
        if not repo:
            return None
        kw: dict = {}
        conv = {
            "branch": str, "poll_interval_s": float, "author_name": str, "author_email": str,
            "zones_dir": str, "baked_dir": str, "quality": str, "samples": int, "baker_version": str,
            "push_attempts": int, "group_wait_s": float, "github_secret": str, "gitea_secret": str,
            "gitlab_token": str, "lfs_url": str, "push_ahead": boolean,
        }
        for name, fn in conv.items():
            v = env.get(f"BAKEFARM_VCS_{name.upper()}")
            if v not in (None, ""):
                try:
                    kw[name] = fn(v)
                except ValueError:
                    raise ConfigError(f"BAKEFARM_VCS_{name.upper()}: {v!r} is not a valid {fn.__name__}") from None
        repos = env.get("BAKEFARM_VCS_WEBHOOK_REPOS")
        if repos:
            kw["webhook_repos"] = tuple(r.strip() for r in repos.split(",") if r.strip())
        kw.update({k: v for k, v in overrides.items() if v is not None})
        return cls.for_data_dir(data_dir, repo, **kw)


def boolean(v: str) -> bool:
    """An environment flag: 1/true/yes/on or 0/false/no/off (any case)."""
    low = v.strip().lower()
    if low in ("1", "true", "yes", "on"):
        return True
    if low in ("0", "false", "no", "off"):
        return False
    raise ValueError(v)


def is_url(repo: str) -> bool:
    """A URL (or scp-like ``user@host:path``) rather than a local path."""
    if re.match(r"^[A-Za-z][A-Za-z0-9+.-]*://", repo):
        return True
    return bool(re.match(r"^[^/\\:]+@[^/\\:]+:", repo))
