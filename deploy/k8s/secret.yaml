# The farm's secrets. Left empty on purpose: the scheduler refuses an empty or short token at
# start (exit 2, naming the setting), so a forgotten value fails loudly instead of running with
# a token from a repository. Fill them with `kubectl create secret generic bakefarm-secrets
# --from-literal=worker-token=$(openssl rand -hex 24) ...` or your secret manager.
apiVersion: v1
kind: Secret
metadata:
  name: bakefarm-secrets
type: Opaque
stringData:
  worker-token: ""    # BAKEFARM_WORKER_TOKEN: workers register with it
  submit-token: ""    # BAKEFARM_SUBMIT_TOKEN: the CLI, the watcher's webhooks, cancelling
  viewer-token: ""    # BAKEFARM_VIEWER_TOKEN: the dashboard, read only
  postgres-password: ""  # PGPASSWORD: libpq reads it for BAKEFARM_DB_URL, which names no password
  s3-access-key: ""   # AWS_ACCESS_KEY_ID of the blob store
  s3-secret-key: ""   # AWS_SECRET_ACCESS_KEY
  github-secret: ""   # BAKEFARM_VCS_GITHUB_SECRET: push webhooks (empty: GitHub hooks refused)
