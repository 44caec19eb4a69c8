# The ryolo service. Sizing (README, "Service capacity"): one request costs ~32 ms of CPU on the
# reference 2-core machine, and 2 workers on 2 cores serve ~58 frames/s within p99 250 ms; so a
# pod gets 2 full cores (requests = limits: no CFS throttling in the middle of an inference)
# and runs 2 workers. Resident memory is 175-260 MiB under the soak; the worst case the limits allow
# (tests/budget.rs: four 16 MP full-native requests at threshold 0.01 and 40 uploads of 32 MiB at
# once) peaks at 644 MiB, so the 1 GiB limit leaves 1.6x.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: ryolo
  labels:
    app.kubernetes.io/name: ryolo
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: ryolo
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxUnavailable: 0
      maxSurge: 1
  template:
    metadata:
      labels:
        app.kubernetes.io/name: ryolo
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "8080"
        prometheus.io/path: /metrics
    spec:
      # SIGTERM drains: the server stops taking requests, finishes what it accepted, exits.
      terminationGracePeriodSeconds: 30
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: ryolo
          image: ryolo:latest
          imagePullPolicy: IfNotPresent
          args: ["serve"]
          ports:
            - name: http
              containerPort: 8080
            - name: grpc
              containerPort: 50051
          env:
            - name: RYOLO_WORKERS
              value: "2"
            - name: RYOLO_QUEUE
              value: "16"
            - name: RYOLO_DEFAULT_TIMEOUT_MS
              value: "10000"
            - name: RYOLO_LOG_JSON
              value: "true"
          resources:
            requests:
              cpu: "2"
              memory: 512Mi
            limits:
              cpu: "2"
              memory: 1Gi
          # Ready only once the model is loaded and warmed up.
          readinessProbe:
            httpGet:
              path: /readyz
              port: http
            periodSeconds: 5
            failureThreshold: 2
          livenessProbe:
            httpGet:
              path: /healthz
              port: http
            periodSeconds: 10
            failureThreshold: 3
          startupProbe:
            httpGet:
              path: /healthz
              port: http
            periodSeconds: 2
            failureThreshold: 30
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
