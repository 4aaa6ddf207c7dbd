# syntax=docker/dockerfile:1
# The scheduler image: `bakefarm serve` (the API, the queue, the assembler and, with
# BAKEFARM_VCS_REPO set, the repository watcher). Built from the repository root:
#   docker build -f deploy/scheduler/Dockerfile -t bakefarm/scheduler:0.1.0 .
# Three stages: the dashboard (Node, thrown away), the Python packages into a virtualenv
# (compilers and pip caches thrown away), and a slim runtime that copies only the two results.
# tests/deploy/test_images.py lints this file (hadolint) and checks the rules of docs/deploy.md.

FROM node:20.18.1-bookworm-slim AS web
WORKDIR /src
# the dashboard's API client is generated from the protocol spec
COPY services/openapi.yaml services/openapi.yaml
COPY web/package.json web/package-lock.json web/
RUN npm ci --prefix web --no-audit --no-fund --loglevel=error
COPY web/ web/
RUN npm run --prefix web build --silent

FROM python:3.11.11-slim-bookworm AS build
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
RUN python -m venv /opt/bakefarm
COPY scheduler/ /src/scheduler/
COPY services/ /src/services/
# not editable: the image holds the installed packages, not a checkout
RUN /opt/bakefarm/bin/pip install /src/scheduler /src/services

FROM python:3.11.11-slim-bookworm AS runtime
# git: check-ins are pushed with the git command line (a compare-and-swap, docs/vcs.md)
RUN apt-get update \
 && apt-get install -y --no-install-recommends git ca-certificates \
 && rm -rf /var/lib/apt/lists/* \
 && groupadd --system --gid 10001 bakefarm \
 && useradd --system --uid 10001 --gid bakefarm --home-dir /var/lib/bakefarm --create-home bakefarm \
 && install -d -o bakefarm -g bakefarm /srv/git
COPY --from=build /opt/bakefarm /opt/bakefarm
COPY --from=web /src/web/dist /opt/bakefarm/web
ENV PATH=/opt/bakefarm/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    BAKEFARM_DATA_DIR=/var/lib/bakefarm \
    BAKEFARM_WEB_DIST=/opt/bakefarm/web
USER 10001:10001
WORKDIR /var/lib/bakefarm
# the state folder (results, zones, the watcher's mirror and state) and bare asset repositories
# watched in place (BAKEFARM_VCS_REPO=/srv/git/assets.git): a named volume takes this ownership
VOLUME ["/var/lib/bakefarm", "/srv/git"]
EXPOSE 8600
# /api/v1/health: 200 when the database answers SELECT 1 and the blob store takes a write
HEALTHCHECK --interval=15s --timeout=5s --start-period=30s --retries=3 \
  CMD ["python", "-c", "import sys, urllib.request; sys.exit(urllib.request.urlopen('http://127.0.0.1:8600/api/v1/health', timeout=4).status != 200)"]
ENTRYPOINT ["bakefarm"]
CMD ["serve", "--host", "0.0.0.0", "--port", "8600"]
