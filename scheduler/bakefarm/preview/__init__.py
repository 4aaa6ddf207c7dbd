"""``bakefarm preview``: an artist's uncommitted edit baked on the farm, back in the working copy.

Run inside a clone of the asset repository (docs/preview.md).  One concept a module:

- :mod:`.workcopy`   -- the artist's clone through the git command line: HEAD, files at HEAD,
  what is edited, keeping preview files out of commits (skip-worktree, info/exclude), restoring
- :mod:`.changes`    -- which products' inputs hash in the working copy differs from the
  check-in at HEAD (``baked/**/manifest.json``), validated as ``bakefarm validate`` does
- :mod:`.upload`     -- the farm: token, blobs the farm lacks, bake requests, cancel
- :mod:`.previews`   -- results written atomically where the check-in puts them, the record of
  what a preview wrote (``.git/bakefarm/preview/state.json``), ``--discard``
- :mod:`.difference` -- before/after pictures and the one-line summary of the largest change
- :mod:`.progress`   -- one terminal line with an ETA (plain lines when not a terminal)
- :mod:`.run`        -- one preview: stages (preview, then final), polling, writing results
- :mod:`.watch`      -- ``--watch``: re-submit on every save of a zone file (debounced)
- :mod:`.pull`       -- ``--pull``: discard, ``git pull``, which previews the check-in supersedes
- :mod:`.command`    -- the command line (registered in ``bakefarm.cli.COMMAND_MODULES``)
"""
