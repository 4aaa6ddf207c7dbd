apiVersion: v1
kind: Namespace
metadata:
  name: bakefarm
  labels:
    # the pods run as non-root with no privileges: enforce it
    pod-security.kubernetes.io/enforce: restricted
