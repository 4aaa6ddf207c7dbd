"""``bakefarm preview --pull``: take the farm's later check-in with previews in place.

A preview rewrites files the farm's check-ins also write (``baked/...``), so a plain ``git pull``
that brings a check-in of the same zone stops with git's "Your local changes to the following
files would be overwritten" (nothing is lost, but nothing is pulled either).  ``--pull`` is the
flow that always works:

1. note the previews in place and the check-in each was compared with (the manifests at HEAD);
2. discard them (:func:`bakefarm.preview.previews.discard`: only files a preview wrote);
3. run ``git pull`` exactly as the artist would (their configuration decides fast-forward, merge or
   rebase; never a force): git's own rules keep the artist's edits under ``zones/`` -- an edit that
   the pulled commits would overwrite stops the pull with git's message, as without previews;
4. name the previews the pulled check-in supersedes (the product's inputs hash at the new HEAD
   differs from the one the preview was compared with), and whether the working copy still
   differs from it (run ``bakefarm preview`` again to see the edit on top of the new check-in).

If ``git pull`` fails and leaves HEAD where it was (no merge in progress), the previews are put
back as they were; otherwise they stay discarded and the message says so.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field

from ..cli_errors import CliError, one_line
from ..vcs.changes import ProductKey
from .previews import PreviewState, _atomic_write, discard
from .workcopy import WorkCopy

__all__ = ["PullReport", "pull"]


@dataclass
class PullReport:
    before: str | None
    after: str | None
    discarded: list[str] = field(default_factory=list)  # product keys
    superseded: list[str] = field(default_factory=list)  # lines: product, by which check-in
    git_output: str = ""


def _entries(wc: WorkCopy, rev: str | None, keys: list[ProductKey]) -> dict[ProductKey, dict]:
    if rev is None:
        return {}
    paths = {k: k.manifest_path(wc.baked_dir) for k in keys}
    data = wc.read(rev, paths.values())
    out = {}
    for k, p in paths.items():
        try:
            doc = json.loads((data.get(p) or b"{}").decode("utf-8"))
        except (UnicodeDecodeError, ValueError):
            doc = {}
        entry = (doc.get("products") or {}).get(k.product) if isinstance(doc, dict) else None
        out[k] = entry if isinstance(entry, dict) else {}
    return out


def pull(wc: WorkCopy, git_args: list[str] | tuple[str, ...] = ()) -> PullReport:
    state = PreviewState(wc)
    keys = [ProductKey.parse(k) for k in sorted(state.products)]
    before = wc.head()
    old = _entries(wc, before, keys)
    # the previews' bytes, to put back if git refuses the pull before it changed anything
    kept = {}
    for rel in state.files:
        p = wc.root / rel
        if p.is_file():
            kept[rel] = p.read_bytes()
    saved_files = json.loads(json.dumps(state.files))
    saved_products = json.loads(json.dumps(state.products))
    rep = PullReport(before, before)
    rep.discarded = discard(wc, state).products
    # the artist's own pull: their configuration, and their terminal for a password prompt
    r = wc.git("pull", *git_args, check=False, env={"GIT_TERMINAL_PROMPT": os.environ.get("GIT_TERMINAL_PROMPT", "1")})
    rep.git_output = (r.stdout + r.stderr).strip()
    after = wc.head()
    rep.after = after
    if r.returncode != 0:
        merging = wc.git("rev-parse", "-q", "--verify", "MERGE_HEAD", check=False).returncode == 0
        why = one_line(r.stderr or r.stdout) or f"exit code {r.returncode}"
        if after == before and not merging and kept:
            for rel, data in kept.items():
                _atomic_write(wc.root / rel, data)
            state.files, state.products = saved_files, saved_products
            state.save()
            state.hide()
            raise CliError(f"preview --pull: git pull failed ({why}); your previews are back in place "
                           "and nothing else changed")
        raise CliError(f"preview --pull: git pull failed ({why}); the previews were discarded "
                       "(run `bakefarm preview` again once the pull is done)")
    new = _entries(wc, after, keys)
    for k in keys:
        o, n = old.get(k, {}), new.get(k, {})
        if n.get("inputs_hash") and n.get("inputs_hash") != o.get("inputs_hash"):
            src = n.get("source_commit")
            rep.superseded.append(f"{k}: the pulled check-in" + (f" (baked from {src[:12]})" if src else "")
                                  + " supersedes your preview")
    return rep
