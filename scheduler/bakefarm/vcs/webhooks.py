"""Push webhooks from GitHub, Gitea and GitLab: verification and payload matching.

Each provider is verified its own way, with constant-time compares (:func:`hmac.compare_digest`):

* **GitHub** -- ``X-Hub-Signature-256: sha256=<hex HMAC-SHA256 of the raw body with the secret>``.
* **Gitea** (and Forgejo) -- ``X-Gitea-Signature: <hex HMAC-SHA256 of the raw body>``.
* **GitLab** -- ``X-Gitlab-Token: <the secret token>`` (GitLab signs nothing; the token is compared).

The provider is told by its event header (``X-GitHub-Event``, ``X-Gitea-Event``,
``X-Gitlab-Event``).  A provider without a configured secret refuses every hook; anything
unsigned, wrongly signed or with an unknown provider is refused (the router answers 401) and
triggers nothing.  A verified push for another repository or branch is ignored with a log
line saying which; a verified ping is answered and ignored.

:func:`precheck` decides from the headers alone whatever can be decided before the body is read
(unknown provider, provider not configured, no signature header, a wrong GitLab token), so the
router refuses those without reading a byte of the body.  :func:`delivery_id` is the
provider's id of one delivery (``X-GitHub-Delivery``, ``X-Gitea-Delivery``,
``X-Gitlab-Event-UUID``): a replay of a signed delivery carries the same id and is answered
without a second fetch (:meth:`bakefarm.vcs.watcher.Watcher.first_delivery`).
"""

from __future__ import annotations

import hashlib
import hmac
import json
import re
from collections.abc import Mapping
from dataclasses import dataclass, field

from .config import VcsConfig

__all__ = ["WebhookRefused", "PushEvent", "verify", "precheck", "delivery_id", "parse_push", "matches",
           "sign_github", "sign_gitea", "PROVIDERS"]

PROVIDERS = ("github", "gitea", "gitlab")


class WebhookRefused(Exception):
    """Not verified: the router answers 401 and nothing is triggered."""


@dataclass
class PushEvent:
    provider: str
    event: str  # "push", "ping", or whatever the provider called it
    ref: str | None = None  # refs/heads/<branch>
    after: str | None = None  # the new head
    repo_names: list[str] = field(default_factory=list)  # "owner/name"
    repo_urls: list[str] = field(default_factory=list)  # clone URLs

    @property
    def branch(self) -> str | None:
        if self.ref and self.ref.startswith("refs/heads/"):
            return self.ref[len("refs/heads/"):]
        return None


def _headers(h: Mapping[str, str]) -> dict[str, str]:
    return {k.lower(): v for k, v in h.items()}


def sign_github(secret: str, body: bytes) -> str:
    return "sha256=" + hmac.new(secret.encode(), body, hashlib.sha256).hexdigest()


def sign_gitea(secret: str, body: bytes) -> str:
    return hmac.new(secret.encode(), body, hashlib.sha256).hexdigest()


def provider_of(headers: Mapping[str, str]) -> str | None:
    h = _headers(headers)
    # Gitea also sends X-GitHub-Event for compatibility: look at its own header first
    if "x-gitea-event" in h or "x-gitea-signature" in h:
        return "gitea"
    if "x-gitlab-event" in h or "x-gitlab-token" in h:
        return "gitlab"
    if "x-github-event" in h or "x-hub-signature-256" in h:
        return "github"
    return None


_DELIVERY_HEADERS = {"github": ("x-github-delivery",), "gitea": ("x-gitea-delivery", "x-github-delivery"),
                     "gitlab": ("x-gitlab-event-uuid", "x-gitlab-webhook-uuid", "idempotency-key")}


def delivery_id(provider: str, headers: Mapping[str, str]) -> str | None:
    """The provider's id of this delivery (the same on a redelivery or a replay), or None."""
    h = _headers(headers)
    for name in _DELIVERY_HEADERS.get(provider, ()):
        v = (h.get(name) or "").strip()
        if v:
            return v[:200]
    return None


def precheck(headers: Mapping[str, str], config: VcsConfig) -> str:
    """Everything :func:`verify` can refuse without the body: the provider, else WebhookRefused."""
    h = _headers(headers)
    provider = provider_of(h)
    if provider is None:
        raise WebhookRefused("not a GitHub, Gitea or GitLab webhook (no X-GitHub-Event, X-Gitea-Event "
                             "or X-Gitlab-Event header)")
    if provider == "github":
        if not config.github_secret:
            raise WebhookRefused("GitHub webhooks are not configured (no github secret)")
        if not h.get("x-hub-signature-256", ""):
            raise WebhookRefused("GitHub webhook without X-Hub-Signature-256")
    elif provider == "gitea":
        if not config.gitea_secret:
            raise WebhookRefused("Gitea webhooks are not configured (no gitea secret)")
        if not h.get("x-gitea-signature", ""):
            raise WebhookRefused("Gitea webhook without X-Gitea-Signature")
    else:
        token = config.gitlab_token
        got = h.get("x-gitlab-token", "")
        if not token:
            raise WebhookRefused("GitLab webhooks are not configured (no gitlab token)")
        if not got:
            raise WebhookRefused("GitLab webhook without X-Gitlab-Token")
        if not hmac.compare_digest(got.encode(), token.encode()):
            raise WebhookRefused("GitLab webhook: X-Gitlab-Token is wrong")
    return provider


def verify(headers: Mapping[str, str], body: bytes, config: VcsConfig) -> str:
    """The provider if the hook is authentic, else :class:`WebhookRefused` (say why)."""
    h = _headers(headers)
    provider = precheck(h, config)
    if provider == "github":
        got = h["x-hub-signature-256"]
        if not hmac.compare_digest(got.strip().encode(), sign_github(config.github_secret, body).encode()):
            raise WebhookRefused("GitHub webhook: X-Hub-Signature-256 does not match the body")
    elif provider == "gitea":
        got = h["x-gitea-signature"]
        if not hmac.compare_digest(got.strip().lower().encode(), sign_gitea(config.gitea_secret, body).encode()):
            raise WebhookRefused("Gitea webhook: X-Gitea-Signature does not match the body")
    return provider


def parse_push(provider: str, headers: Mapping[str, str], body: bytes) -> PushEvent:
    """What a verified hook says (ValueError when the body is not the provider's JSON)."""
    h = _headers(headers)
    event = {"github": h.get("x-github-event"), "gitea": h.get("x-gitea-event"),
             "gitlab": h.get("x-gitlab-event")}[provider] or ""
    try:
        doc = json.loads(body.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"body is not JSON: {e}") from None
    if not isinstance(doc, dict):
        raise ValueError("body is not a JSON object")
    ev = PushEvent(provider, event.lower())
    if provider == "gitlab":
        ev.event = "push" if (doc.get("object_kind") == "push" or event.lower() == "push hook") else \
            (doc.get("object_kind") or event.lower())
        proj = _object(doc, "project")
        repo = _object(doc, "repository")
        ev.repo_names = [n for n in (proj.get("path_with_namespace"),) if isinstance(n, str)]
        ev.repo_urls = [u for u in (proj.get("git_http_url"), proj.get("git_ssh_url"), proj.get("web_url"),
                                    repo.get("git_http_url"), repo.get("git_ssh_url"), repo.get("url"),
                                    repo.get("homepage")) if isinstance(u, str)]
    else:
        repo = _object(doc, "repository")
        ev.repo_names = [n for n in (repo.get("full_name"),) if isinstance(n, str)]
        ev.repo_urls = [u for u in (repo.get("clone_url"), repo.get("ssh_url"), repo.get("git_url"),
                                    repo.get("html_url"), repo.get("url")) if isinstance(u, str)]
    ref = doc.get("ref")
    ev.ref = ref if isinstance(ref, str) else None
    after = doc.get("after")
    ev.after = after if isinstance(after, str) and re.fullmatch(r"[0-9a-f]{40}|[0-9a-f]{64}", after) else None
    return ev


def _object(doc: dict, key: str) -> dict:
    """doc[key] as a JSON object ({} when absent or null); anything else is not the provider's JSON."""
    value = doc.get(key) or {}
    if not isinstance(value, dict):
        raise ValueError(f"body: {key!r} is not a JSON object")
    return value


def _norm_url(u: str) -> str:
    u = u.strip().rstrip("/")
    if u.endswith(".git"):
        u = u[:-4]
    u = re.sub(r"^[a-z+]+://", "", u.lower())
    u = re.sub(r"^[^@/]+@", "", u)  # user@
    return u.replace(":", "/")


def _name_from_url(u: str) -> str | None:
    parts = _norm_url(u).split("/")
    if len(parts) >= 3:
        return "/".join(parts[-2:])
    return None


def matches(ev: PushEvent, config: VcsConfig) -> tuple[bool, str]:
    """(True, "") if the push is for the watched repository and branch, else (False, why)."""
    if ev.event not in ("push",):
        return False, f"{ev.provider} {ev.event or 'unknown'} event, not a push"
    if ev.branch != config.branch:
        return False, (f"push to {ev.ref or '(no ref)'} of {', '.join(ev.repo_names) or '(unnamed repo)'}, "
                       f"the farm watches branch {config.branch}")
    wanted_names = {n.lower() for n in config.webhook_repos}
    name_of_repo = _name_from_url(config.repo) if config.is_url else None
    if name_of_repo:
        wanted_names.add(name_of_repo.lower())
    wanted_urls = {_norm_url(config.repo)}
    got_names = {n.lower() for n in ev.repo_names}
    got_urls = {_norm_url(u) for u in ev.repo_urls}
    if got_names & wanted_names or got_urls & wanted_urls:
        return True, ""
    return False, (f"push for repository {', '.join(ev.repo_names) or ', '.join(ev.repo_urls) or '(unnamed)'}, "
                   f"the farm watches {config.repo}"
                   + (f" (accepted names: {', '.join(sorted(wanted_names))})" if wanted_names else ""))
