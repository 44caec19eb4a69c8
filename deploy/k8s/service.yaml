apiVersion: v1
kind: Service
metadata:
  name: ryolo
  labels:
    app.kubernetes.io/name: ryolo
spec:
  selector:
    app.kubernetes.io/name: ryolo
  ports:
    - name: http
      port: 8080
      targetPort: http
    - name: grpc
      port: 50051
      targetPort: grpc
      appProtocol: kubernetes.io/h2c
