# bakefarm on one host (docs/deploy.md): the scheduler with its repository watcher, PostgreSQL,
# an S3-compatible blob store (SeaweedFS) and N workers.
#
#   cp deploy/compose.env.example .env      # then put real secrets into .env (never commit it)
#   docker compose up -d --scale worker=4   # or BAKEFARM_WORKERS=4 in .env
#
# The images are built elsewhere (no Docker engine runs on the development machines);
# tests/deploy/test_compose.py validates this file offline with `docker-compose config` and
# the compose specification's JSON schema. Every BAKEFARM_* variable below is a setting the
# scheduler (services/bakefarm_service/settings.py, bakefarm/vcs/config.py), the worker or its
# image's entrypoint reads; a test checks that too.

x-restart: &restart
  restart: unless-stopped

services:
  postgres:
    <<: *restart
    image: postgres:15.10-bookworm
    environment:
      POSTGRES_DB: bakefarm
      POSTGRES_USER: bakefarm
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in .env (see deploy/compose.env.example)}
    volumes:
      - postgres:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "--username=bakefarm", "--dbname=bakefarm"]
      interval: 5s
      timeout: 3s
      retries: 12

  # SeaweedFS: master, volume server, filer and the S3 gateway in one process (as the S3 tests
  # run it, tests/farm/s3kit.py). Its only S3 identity is written from the environment at start,
  # so no key sits in a file of the repository.
  s3:
    <<: *restart
    image: chrislusf/seaweedfs:4.53  # the release the tests build from the Go module proxy (weed version)
    entrypoint: ["/bin/sh", "-c"]
    command:
      - >-
        printf '{"identities":[{"name":"bakefarm","credentials":[{"accessKey":"%s","secretKey":"%s"}],
        "actions":["Admin","Read","List","Tagging","Write"]}]}' "$$S3_ACCESS_KEY" "$$S3_SECRET_KEY" > /tmp/s3.json
        && exec weed server -dir=/data -s3 -s3.port=8333 -s3.config=/tmp/s3.json -master.volumeSizeLimitMB=1024
    environment:
      S3_ACCESS_KEY: ${S3_ACCESS_KEY:?set S3_ACCESS_KEY in .env}
      S3_SECRET_KEY: ${S3_SECRET_KEY:?set S3_SECRET_KEY in .env}
    volumes:
      - seaweedfs:/data
    healthcheck:
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:9333/cluster/status"]
      interval: 10s
      timeout: 5s
      retries: 6

  # The scheduler: API, queue, assembler and the watcher of BAKEFARM_VCS_REPO (a thread of the
  # scheduler, not a process of its own: it bakes through this scheduler's queue). The default
  # is a bare repository on the assets-repo volume, used in place; a URL is fetched into a
  # mirror under the data volume and check-ins are pushed back.
  scheduler:
    <<: *restart
    build:
      context: .
      dockerfile: deploy/scheduler/Dockerfile
    image: bakefarm/scheduler:${BAKEFARM_VERSION:-0.1.0}
    environment:
      # libpq reads PGPASSWORD: the URL names no password (none to escape, none in the URL)
      BAKEFARM_DB_URL: postgresql://bakefarm@postgres:5432/bakefarm
      PGPASSWORD: ${POSTGRES_PASSWORD}
      BAKEFARM_STORE: s3://bakefarm/blobs?endpoint_url=http://s3:8333&create=1
      AWS_ACCESS_KEY_ID: ${S3_ACCESS_KEY}
      AWS_SECRET_ACCESS_KEY: ${S3_SECRET_KEY}
      AWS_DEFAULT_REGION: us-east-1
      BAKEFARM_WORKER_TOKEN: ${BAKEFARM_WORKER_TOKEN:?set BAKEFARM_WORKER_TOKEN in .env}
      BAKEFARM_SUBMIT_TOKEN: ${BAKEFARM_SUBMIT_TOKEN:?set BAKEFARM_SUBMIT_TOKEN in .env}
      BAKEFARM_VIEWER_TOKEN: ${BAKEFARM_VIEWER_TOKEN:?set BAKEFARM_VIEWER_TOKEN in .env}
      BAKEFARM_LOG_LEVEL: ${BAKEFARM_LOG_LEVEL:-INFO}
      BAKEFARM_PUBLIC_URL: ${BAKEFARM_PUBLIC_URL:-http://localhost:8600}
      BAKEFARM_VCS_REPO: ${BAKEFARM_VCS_REPO:-/srv/git/assets.git}
      BAKEFARM_VCS_BRANCH: ${BAKEFARM_VCS_BRANCH:-main}
      BAKEFARM_VCS_POLL_INTERVAL_S: ${BAKEFARM_VCS_POLL_INTERVAL_S:-30}
      BAKEFARM_VCS_GITHUB_SECRET: ${BAKEFARM_VCS_GITHUB_SECRET:-}
    volumes:
      - scheduler-data:/var/lib/bakefarm
      - assets-repo:/srv/git
    ports:
      - "${BAKEFARM_PORT:-8600}:8600"
    depends_on:
      postgres:
        condition: service_healthy
      s3:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c",
             "import sys, urllib.request; sys.exit(urllib.request.urlopen('http://127.0.0.1:8600/api/v1/health', timeout=4).status != 200)"]
      interval: 15s
      timeout: 5s
      start_period: 30s
      retries: 3

  # Workers: one container per worker, each baking with all the cores it is given. Scale with
  # BAKEFARM_WORKERS or `docker compose up --scale worker=N`. A stop sends SIGTERM: the worker
  # finishes a job that ends within its grace (25 s) or signs off, so the lease returns at once.
  worker:
    <<: *restart
    build:
      context: .
      dockerfile: deploy/worker/Dockerfile
    image: bakefarm/worker:${BAKEFARM_VERSION:-0.1.0}
    environment:
      BAKEFARM_SERVER: http://scheduler:8600
      BAKEFARM_WORKER_TOKEN: ${BAKEFARM_WORKER_TOKEN:?set BAKEFARM_WORKER_TOKEN in .env}
    command: ["--threads", "${BAKEFARM_WORKER_THREADS:-0}"]
    stop_grace_period: 40s
    deploy:
      replicas: ${BAKEFARM_WORKERS:-2}
      resources:
        limits:
          memory: 8g
    depends_on:
      scheduler:
        condition: service_healthy
    healthcheck:
      test: ["CMD-SHELL", "curl -fsS -o /dev/null --max-time 4 \"$$BAKEFARM_SERVER/api/v1/health\""]
      interval: 30s
      timeout: 5s
      retries: 3

volumes:
  postgres:
  seaweedfs:
  scheduler-data:
  assets-repo:
