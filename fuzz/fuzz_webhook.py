"""atheris harness: push webhooks through ``bakefarm.vcs.webhooks`` (verify, parse_push, matches).

The input is an HTTP-like message: header lines ``Name: value``, an empty line, the raw body (the
seeds are the push and ping payloads GitHub, Gitea and GitLab send). Each input is checked three
ways: as sent (its signature is not the secret's, so verify must refuse it), and signed correctly
for each provider (verify passes, parse_push and matches run on the fuzzed body).

Property: verify returns the provider or raises WebhookRefused; parse_push returns a PushEvent or
raises ValueError (the router answers 401 and 400); matches returns (bool, reason). Nothing else.

    .venv/bin/python fuzz/fuzz_webhook.py fuzz/corpus/webhook -dict=fuzz/dict/webhook.dict
"""

from __future__ import annotations

import sys

sys.path.insert(0, __import__("os").path.dirname(__file__))
import fixture  # noqa: E402

_config = None


def split_message(data: bytes) -> tuple[dict[str, str], bytes]:
    head, sep, body = data.partition(b"\n\n")
    if not sep:
        return {}, data
    headers: dict[str, str] = {}
    for line in head.decode("latin-1").split("\n"):
        name, colon, value = line.partition(":")
        if colon and name.strip():
            headers[name.strip()] = value.strip()
    return headers, body


def check(data: bytes) -> None:
    global _config
    from bakefarm.vcs import webhooks
    from bakefarm.vcs.config import VcsConfig

    if _config is None:
        _config = VcsConfig(repo="https://github.com/studio/assets.git", webhook_repos=("studio/assets",),
                            github_secret="gh-secret", gitea_secret="gitea-secret", gitlab_token="gl-token")
    headers, body = split_message(data)
    try:
        provider = webhooks.verify(headers, body, _config)
    except webhooks.WebhookRefused:
        pass
    else:
        # only a correct signature passes, and the seeds carry none
        assert webhooks.provider_of(headers) == provider
        _push(webhooks, provider, headers, body)
    signed = {
        "github": {**headers, "X-GitHub-Event": headers.get("X-GitHub-Event", "push"),
                   "X-Hub-Signature-256": webhooks.sign_github("gh-secret", body)},
        "gitea": {**headers, "X-Gitea-Event": headers.get("X-Gitea-Event", "push"),
                  "X-Gitea-Signature": webhooks.sign_gitea("gitea-secret", body)},
        "gitlab": {**headers, "X-Gitlab-Event": headers.get("X-Gitlab-Event", "Push Hook"),
                   "X-Gitlab-Token": "gl-token"},
    }
    for provider, h in signed.items():
        if webhooks.provider_of(h) != provider:  # e.g. a fuzzed Gitea header beside GitHub's
            continue
        assert webhooks.verify(h, body, _config) == provider
        _push(webhooks, provider, h, body)


def _push(webhooks, provider: str, headers: dict[str, str], body: bytes) -> None:
    try:
        ev = webhooks.parse_push(provider, headers, body)
    except ValueError:
        return
    ok, why = webhooks.matches(ev, _config)
    assert isinstance(ok, bool) and isinstance(why, str)
    assert ok or why, "a refused push says why"


if __name__ == "__main__":
    fixture.main(check, ["bakefarm.vcs.webhooks", "bakefarm.vcs.config"])
