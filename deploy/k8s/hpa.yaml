# Scale on CPU: the pipeline is CPU-bound, and at 70% of the 2 requested cores a pod is near
# the rate where p99 starts to climb (README: capacity search).
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: ryolo
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: ryolo
  minReplicas: 2
  maxReplicas: 10
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 70
  behavior:
    scaleDown:
      stabilizationWindowSeconds: 300
