# Voluntary disruptions (node drains, upgrades) take at most a quarter of the workers at once:
# each one evicted signs off and its lease goes back to the queue.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: bakefarm-worker
spec:
  maxUnavailable: 25%
  selector:
    matchLabels:
      app.kubernetes.io/name: bakefarm-worker
