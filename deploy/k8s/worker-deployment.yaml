# Workers: `bakefarm-worker run` against the scheduler service. The replica count is the
# autoscaler's (worker-hpa.yaml); `replicas` here is only the count before it first acts.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: bakefarm-worker
  labels:
    app.kubernetes.io/name: bakefarm-worker
    app.kubernetes.io/component: worker
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: bakefarm-worker
  template:
    metadata:
      labels:
        app.kubernetes.io/name: bakefarm-worker
        app.kubernetes.io/component: worker
    spec:
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      # SIGTERM: the worker finishes a job that ends within --grace (25 s) or signs off, and
      # the lease goes back to the queue at once; 60 s leaves room for the last upload.
      terminationGracePeriodSeconds: 60
      containers:
        - name: worker
          image: bakefarm/worker:0.1.0
          # as many bake threads as the CPU limit: TBB would otherwise see every core of the node
          args: ["--threads", "4", "--grace", "25"]
          env:
            - name: BAKEFARM_SERVER
              value: http://bakefarm-scheduler:8600
            - name: BAKEFARM_WORKER_TOKEN
              valueFrom: {secretKeyRef: {name: bakefarm-secrets, key: worker-token}}
          # No probes: a worker listens on nothing, and a worker that cannot reach the scheduler
          # retries with back-off (restarting it would not help). A fatal error exits the
          # container and the kubelet restarts it; a hung one stops heartbeating and the
          # scheduler gives its job to another worker after the lease (30 s).
          resources:
            requests: {cpu: "4", memory: 2Gi}
            limits: {cpu: "4", memory: 8Gi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: ["ALL"]}
          volumeMounts:
            - {name: cache, mountPath: /var/cache/bakefarm-worker}
            - {name: tmp, mountPath: /tmp}
      volumes:
        - name: cache   # blobs, zone layouts, the result spool
          emptyDir: {sizeLimit: 20Gi}
        - name: tmp
          emptyDir: {sizeLimit: 1Gi}
