"""The farm side of a preview: the token, the blobs the farm lacks, bake requests, cancelling.

Built on :mod:`bakefarm.farm_cli`'s client (``_client``: base URL, bearer token, refused
credentials named), ``upload_missing`` (``POST /blobs/missing`` then a ``PUT`` a blob),
``bake_request`` and ``download_outputs``: a preview speaks to the farm as ``bakefarm submit``
does, with ``source = "artist"`` and, for a region, ``region`` and ``base_commit``.

Token: ``--token``, else ``$BAKEFARM_ARTIST_TOKEN`` (a named artist token), else
``$BAKEFARM_SUBMIT_TOKEN`` (the farm's shared submit token).
"""

from __future__ import annotations

from collections.abc import Sequence
from contextlib import contextmanager
from dataclasses import dataclass

from ..cli_errors import ApiError, CliError, UsageError
from ..farm_cli import Uploaded, _check, _client, bake_request, token_and_source, upload_missing, zone_files
from .changes import ZoneChanges

__all__ = ["TOKEN_ENVS", "resolve_token", "farm_client", "refused_token", "upload_zones", "submit_bake", "cancel_bakes",
           "bake_status", "Uploaded"]

TOKEN_ENVS = ("BAKEFARM_ARTIST_TOKEN", "BAKEFARM_SUBMIT_TOKEN")


def resolve_token(args) -> tuple[str, str]:
    """(token, where it came from: ``--token`` or the variable)."""
    found = token_and_source(args, TOKEN_ENVS)
    if found is not None:
        return found
    raise UsageError("preview: no token: pass --token or set BAKEFARM_ARTIST_TOKEN (your artist token; "
                     "BAKEFARM_SUBMIT_TOKEN, the farm's submit token, is used when it is not set)")


def farm_client(args):
    """An httpx client for the farm's API with the preview's token.  The header is set here, not
    by ``_client``'s token lookup (which knows one variable): a refused token is reworded by
    :func:`refused_token` to name where this one came from."""
    token, where = resolve_token(args)
    args.token_source = where
    client = _client(args, None)
    client.headers["Authorization"] = f"Bearer {token}"
    return client


@contextmanager
def refused_token(args):
    """A 401 from the farm as one line naming the token's source and what to do."""
    try:
        yield
    except ApiError as e:
        if e.status != 401:
            raise
        where = getattr(args, "token_source", "--token")
        fix = ("ask the farm's admin for a new one (`bakefarm artist add NAME` on the scheduler host)"
               if where == "BAKEFARM_ARTIST_TOKEN" else
               "pass --token or set BAKEFARM_ARTIST_TOKEN (your artist token) or BAKEFARM_SUBMIT_TOKEN (the one "
               "`bakefarm serve` was given with --submit-token)")
        raise CliError(f"preview: the scheduler at {e.server} refused the token from {where} "
                       f"(HTTP 401: {e.detail}): {fix}") from None


def upload_zones(client, zones: Sequence[ZoneChanges]) -> Uploaded:
    """Every input file of the selected products of ``zones``, sent once if the farm lacks it."""
    files: list[dict] = []
    seen: set[tuple[str, str]] = set()
    for z in zones:
        used = {z.lighting(k) for k in z.selected}
        for lighting in used or {None}:
            for f in zone_files(z.zone, lighting):
                if (z.name, f["path"]) not in seen:
                    seen.add((z.name, f["path"]))
                    files.append(f)
    return upload_missing(client, files)


@dataclass(frozen=True)
class Region:
    x0: float
    z0: float
    x1: float
    z1: float

    def to_list(self) -> list[float]:
        return [self.x0, self.z0, self.x1, self.z1]


def parse_region(text: str) -> Region:
    """``x0,z0,x1,z1`` in metres (x0 < x1, z0 < z1)."""
    parts = [p.strip() for p in text.split(",")]
    try:
        if len(parts) != 4:
            raise ValueError
        x0, z0, x1, z1 = (float(p) for p in parts)
    except ValueError:
        raise UsageError(f"preview: --region {text!r}: expected x0,z0,x1,z1 in metres, e.g. --region -32,-32,32,32") \
            from None
    if not all(abs(v) < float("inf") for v in (x0, z0, x1, z1)) or not (x0 < x1 and z0 < z1):
        raise UsageError(f"preview: --region {text}: needs finite x0 < x1 and z0 < z1")
    return Region(x0, z0, x1, z1)


def submit_bake(client, z: ZoneChanges, key, quality: str, *, region: Region | None, base_commit: str,
                ref: str) -> dict:
    """``POST /bakes`` of one product of the working copy (201 new, 200 the same inputs' bake)."""
    lighting = z.lighting(key)
    extra = {}
    if region is not None:  # a region composites onto the check-in of the base commit
        extra = {"region": region.to_list(), "base_commit": base_commit}
    body = bake_request(z.name, key.tod, key.product, zone_files(z.zone, lighting), quality=quality,
                        source="artist", ref=ref, **extra)
    return _check(client.post("/bakes", json=body), f"preview {key}").json()


def bake_status(client, bake_id: str) -> dict:
    return _check(client.get(f"/bakes/{bake_id}"), "preview status").json()


def cancel_bakes(client, bake_ids: Sequence[str]) -> list[str]:
    """Cancel bakes of an earlier run; returns the ids that end cancelled.  One that already
    ended (409) is left as it is: done, or cancelled already -- the farm supersedes an artist's
    older bake of other inputs when the same artist submits a newer one."""
    done = []
    for b in bake_ids:
        try:
            _check(client.post(f"/bakes/{b}/cancel"), "cancel")
            done.append(b)
        except ApiError as e:
            if e.status not in (404, 409):
                raise
            if e.status == 409 and bake_status(client, b)["state"] == "cancelled":
                done.append(b)
    return done
