# Workers scaled on the scheduler's queue depth: the gauge bakefarm_queue_depth of /metrics
# (jobs waiting for a worker). An External metric, so the cluster needs a metrics adapter that
# serves Prometheus series on external.metrics.k8s.io -- prometheus-adapter with the rule in
# docs/deploy.md. Desired workers = ceil(queue depth / 8), between 1 and 40.
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: bakefarm-worker
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: bakefarm-worker
  minReplicas: 1
  maxReplicas: 40
  metrics:
    - type: External
      external:
        metric:
          name: bakefarm_queue_depth
          selector:
            matchLabels:
              namespace: bakefarm
        target:
          type: AverageValue
          averageValue: "8"
  behavior:
    scaleUp:
      stabilizationWindowSeconds: 0
      policies:
        - {type: Percent, value: 100, periodSeconds: 30}
    # a bake's queue drains in bursts between levels: wait before giving cores back
    scaleDown:
      stabilizationWindowSeconds: 300
      policies:
        - {type: Pods, value: 2, periodSeconds: 60}
