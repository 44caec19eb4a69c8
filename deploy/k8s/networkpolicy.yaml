# Who may reach the service's pods: pods labelled ryolo.io/client=true in its namespace (the
# labelling Job's; give the label to any other client) on both ports, and the monitoring
# namespace on the HTTP port (Prometheus scrapes /metrics). Everything else is dropped before
# the API keys are even asked for. Kubelet probes come from the node and are not subject to it
# on the common CNIs.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: ryolo
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: ryolo
  policyTypes:
    - Ingress
  ingress:
    - from:
        - podSelector:
            matchLabels:
              ryolo.io/client: "true"
      ports:
        - protocol: TCP
          port: 8080
        - protocol: TCP
          port: 50051
    - from:
        - namespaceSelector:
            matchLabels:
              kubernetes.io/metadata.name: monitoring
      ports:
        - protocol: TCP
          port: 8080
