apiVersion: v1
kind: Service
metadata:
  name: bakefarm-scheduler
  labels:
    app.kubernetes.io/name: bakefarm-scheduler
spec:
  selector:
    app.kubernetes.io/name: bakefarm-scheduler
  ports:
    - name: http
      port: 8600
      targetPort: http
