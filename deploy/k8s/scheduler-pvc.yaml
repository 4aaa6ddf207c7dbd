# The scheduler's state folder (BAKEFARM_DATA_DIR): assembled results, materialised zones, the
# watcher's mirror and state. Blobs live in the S3 store.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: bakefarm-scheduler-data
spec:
  accessModes: ["ReadWriteOnce"]
  resources:
    requests:
      storage: 50Gi
