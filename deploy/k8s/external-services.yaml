# PostgreSQL and the S3-compatible store run outside the cluster (a managed database, the
# studio's object store). The pods reach them by these in-cluster names.
#
# PostgreSQL by DNS name: an ExternalName service is a CNAME.
apiVersion: v1
kind: Service
metadata:
  name: bakefarm-postgres
spec:
  type: ExternalName
  externalName: postgres.studio.example
  ports:
    - name: postgres
      port: 5432
---
# The S3 store by address: a service without a selector and the endpoints it forwards to.
apiVersion: v1
kind: Service
metadata:
  name: bakefarm-s3
spec:
  ports:
    - name: s3
      port: 8333
      targetPort: 8333
---
apiVersion: discovery.k8s.io/v1
kind: EndpointSlice
metadata:
  name: bakefarm-s3-1
  labels:
    kubernetes.io/service-name: bakefarm-s3
addressType: IPv4
ports:
  - name: s3
    port: 8333
    protocol: TCP
endpoints:
  - addresses:
      - 10.20.0.15
