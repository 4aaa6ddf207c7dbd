# bakefarm on Kubernetes (docs/deploy.md): `kubectl apply -k deploy/k8s` after filling
# secret.yaml (or replacing it with your secret manager's) and external-services.yaml.
# Every resource below is validated by tests/deploy/test_manifests.py against the Kubernetes
# schemas that kubernetes-validate ships (strict: unknown fields fail).
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: bakefarm
labels:
  - pairs:
      app.kubernetes.io/part-of: bakefarm
resources:
  - namespace.yaml
  - secret.yaml
  - configmap.yaml
  - external-services.yaml
  - scheduler-pvc.yaml
  - scheduler-deployment.yaml
  - scheduler-service.yaml
  - worker-deployment.yaml
  - worker-hpa.yaml
  - worker-pdb.yaml
images:
  - name: bakefarm/scheduler
    newTag: 0.1.0
  - name: bakefarm/worker
    newTag: 0.1.0
