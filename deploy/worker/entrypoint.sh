#!/bin/sh
# The worker image's entrypoint: BAKEFARM_SERVER (the scheduler's URL, which the health check
# also reads) becomes --server; the worker reads BAKEFARM_WORKER_TOKEN itself, so the token is
# never on a command line. Extra arguments (--threads N, --name NAME ...) are passed on.
set -eu
exec /usr/local/bin/bakefarm-worker run \
  --server "${BAKEFARM_SERVER:?set BAKEFARM_SERVER to the scheduler URL, e.g. http://scheduler:8600}" \
  --cache /var/cache/bakefarm-worker "$@"
