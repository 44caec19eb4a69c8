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
            # Callers need a key (README, "Access: API keys"); the file comes from the Secret
            # below and rotates without a restart (the server re-reads it when it changes).
            - name: RYOLO_API_KEYS_FILE
              value: /etc/ryolo/keys/keys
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
          volumeMounts:
            - name: api-keys
              mountPath: /etc/ryolo/keys
              readOnly: true
      volumes:
        # kubectl create secret generic ryolo-api-keys --from-file=keys=./keys
        # (one name:key a line). Not optional: without it the pod does not start, so the
        # service never runs open by accident.
        - name: api-keys
          secret:
            secretName: ryolo-api-keys
            defaultMode: 0440
