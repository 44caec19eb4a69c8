apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: ryolo
spec:
  minAvailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: ryolo
