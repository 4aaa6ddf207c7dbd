# The scheduler: `bakefarm serve` with the repository watcher inside (BAKEFARM_VCS_REPO). One
# replica, replaced with Recreate: its state folder is a ReadWriteOnce volume.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: bakefarm-scheduler
  labels:
    app.kubernetes.io/name: bakefarm-scheduler
    app.kubernetes.io/component: scheduler
spec:
  replicas: 1
  strategy:
    type: Recreate
  selector:
    matchLabels:
      app.kubernetes.io/name: bakefarm-scheduler
  template:
    metadata:
      labels:
        app.kubernetes.io/name: bakefarm-scheduler
        app.kubernetes.io/component: scheduler
      annotations:
        # /metrics: bakefarm_queue_depth (the workers' autoscaler reads it), leases, workers
        prometheus.io/scrape: "true"
        prometheus.io/port: "8600"
        prometheus.io/path: /metrics
    spec:
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      terminationGracePeriodSeconds: 30
      containers:
        - name: scheduler
          image: bakefarm/scheduler:0.1.0
          args: ["serve", "--host", "0.0.0.0", "--port", "8600"]
          ports:
            - name: http
              containerPort: 8600
          envFrom:
            - configMapRef:
                name: bakefarm-scheduler
          env:
            - name: BAKEFARM_WORKER_TOKEN
              valueFrom: {secretKeyRef: {name: bakefarm-secrets, key: worker-token}}
            - name: BAKEFARM_SUBMIT_TOKEN
              valueFrom: {secretKeyRef: {name: bakefarm-secrets, key: submit-token}}
            - name: BAKEFARM_VIEWER_TOKEN
              valueFrom: {secretKeyRef: {name: bakefarm-secrets, key: viewer-token}}
            - name: PGPASSWORD
              valueFrom: {secretKeyRef: {name: bakefarm-secrets, key: postgres-password}}
            - name: AWS_ACCESS_KEY_ID
              valueFrom: {secretKeyRef: {name: bakefarm-secrets, key: s3-access-key}}
            - name: AWS_SECRET_ACCESS_KEY
              valueFrom: {secretKeyRef: {name: bakefarm-secrets, key: s3-secret-key}}
            - name: BAKEFARM_VCS_GITHUB_SECRET
              valueFrom: {secretKeyRef: {name: bakefarm-secrets, key: github-secret, optional: true}}
          # The schema migration runs before the server listens: up to 5 minutes to start.
          startupProbe:
            httpGet: {path: /api/v1/health, port: http}
            periodSeconds: 5
            failureThreshold: 60
          # Ready: the database answers SELECT 1 and the blob store takes a write (503 otherwise).
          readinessProbe:
            httpGet: {path: /api/v1/health, port: http}
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 3
          # Alive: the event loop answers. Served without the database, so an outage of
          # PostgreSQL or S3 takes the pod out of the service instead of restarting it.
          livenessProbe:
            httpGet: {path: /openapi.json, port: http}
            periodSeconds: 20
            timeoutSeconds: 5
            failureThreshold: 3
          resources:
            requests: {cpu: "1", memory: 1Gi}
            limits: {cpu: "4", memory: 4Gi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: ["ALL"]}
          volumeMounts:
            - {name: data, mountPath: /var/lib/bakefarm}
            - {name: tmp, mountPath: /tmp}
      volumes:
        - name: data
          persistentVolumeClaim: {claimName: bakefarm-scheduler-data}
        - name: tmp
          emptyDir: {sizeLimit: 4Gi}
