# The scheduler's settings that are not secret (BAKEFARM_*: services/bakefarm_service/settings.py,
# BAKEFARM_VCS_*: bakefarm/vcs/config.py).
apiVersion: v1
kind: ConfigMap
metadata:
  name: bakefarm-scheduler
data:
  BAKEFARM_DB_URL: postgresql://bakefarm@bakefarm-postgres:5432/bakefarm
  BAKEFARM_STORE: s3://bakefarm/blobs?endpoint_url=http://bakefarm-s3:8333
  AWS_DEFAULT_REGION: us-east-1
  BAKEFARM_LOG_LEVEL: INFO
  BAKEFARM_PUBLIC_URL: https://bakefarm.studio.example
  BAKEFARM_VCS_REPO: https://git.studio.example/studio/assets.git
  BAKEFARM_VCS_BRANCH: main
  BAKEFARM_VCS_POLL_INTERVAL_S: "60"
  BAKEFARM_VCS_WEBHOOK_REPOS: studio/assets
