"""The scheduler serves the dashboard's build at / (services/bakefarm_service/web.py), and
says how to build it when there is none."""

from __future__ import annotations

import asyncio

import httpx
from fastapi import FastAPI

from bakefarm_service.web import install_web


def get(app, *paths):
    async def main():
        async with httpx.AsyncClient(transport=httpx.ASGITransport(app), base_url="http://dash") as c:
            return [await c.get(p) for p in paths]

    return asyncio.run(main())


def test_without_a_build_the_root_says_how_to_make_one(tmp_path):
    app = FastAPI()
    install_web(app, tmp_path / "dist")
    (r,) = get(app, "/")
    assert r.status_code == 503 and "make setup" in r.text and "npm run build" in r.text
    assert r.headers["content-type"].startswith("text/html")


def test_the_build_is_served_with_a_same_origin_policy(tmp_path):
    dist = tmp_path / "dist"
    (dist / "assets").mkdir(parents=True)
    (dist / "index.html").write_text("<!doctype html><title>bakefarm</title>")
    (dist / "assets" / "app.js").write_text("console.log(1)")
    app = FastAPI()
    install_web(app, dist)
    r, js, up = get(app, "/", "/assets/app.js", "/assets/../index.html")
    assert r.status_code == 200 and "<title>bakefarm</title>" in r.text
    assert "default-src 'self'" in r.headers["content-security-policy"]
    assert r.headers["referrer-policy"] == "no-referrer"
    assert js.text == "console.log(1)"
    assert up.status_code == 404 or "<title>" not in up.text
