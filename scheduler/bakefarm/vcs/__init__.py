"""Commit-triggered rebakes: watch the asset repository, bake what changed, check it in.

- :mod:`.config`   -- :class:`VcsConfig` (repository, branch, identity, paths, secrets)
- :mod:`.repo`     -- :class:`AssetRepo`: fetch into a mirror, first-parent walks, tree reads,
  commits without a working copy, push / compare-and-swap (pygit2)
- :mod:`.changes`  -- :class:`Planner`: changed paths -> affected products, inputs hashes
- :mod:`.checkin`  -- :class:`Checkin`: one commit per source commit, stale checks, push retries
- :mod:`.staging`  -- :class:`Staging`: a ready product's objects pushed ahead to a staging ref
- :mod:`.backend`  -- where bakes run: :class:`FarmBackend` (the queue) or :class:`LocalBackend`
- :mod:`.watcher`  -- :class:`Watcher`: the loop that ties them together
- :mod:`.webhooks` -- GitHub / Gitea / GitLab push hooks: verification and matching

docs/vcs.md describes the rules.
"""

from .config import TRAILER_INPUTS, TRAILER_REMOVED, TRAILER_SOURCE, ConfigError, VcsConfig
from .repo import AssetRepo, PushRejected, RepoError

__all__ = ["VcsConfig", "ConfigError", "AssetRepo", "RepoError", "PushRejected", "TRAILER_SOURCE",
           "TRAILER_INPUTS", "TRAILER_REMOVED"]
