# Labels one recorded drive across 8 pods: each takes its shard from JOB_COMPLETION_INDEX
# (ryolo label --shards 8) and streams its frames to the ryolo Service over gRPC. Outputs go to
# one shared volume; writes are atomic and a retried pod skips the frames it finished, so a
# per-index retry neither loses nor duplicates a frame's labels.
apiVersion: batch/v1
kind: Job
metadata:
  name: ryolo-label-drive
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  backoffLimitPerIndex: 3
  maxFailedIndexes: 1
  template:
    metadata:
      labels:
        app.kubernetes.io/name: ryolo-label
        # Admitted by the service's NetworkPolicy (networkpolicy.yaml).
        ryolo.io/client: "true"
    spec:
      restartPolicy: Never
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      containers:
        - name: label
          image: ryolo:latest
          args:
            - label
            - --kitti=/data/drive
            - --out=/data/labels
            - --server=http://ryolo:50051
            - --log-json
          env:
            - name: RYOLO_SHARDS
              value: "8"
            # The labeller's own key: kubectl create secret generic ryolo-labeller-key
            # --from-literal=key=KEY (the same KEY as its line in ryolo-api-keys).
            - name: RYOLO_API_KEY
              valueFrom:
                secretKeyRef:
                  name: ryolo-labeller-key
                  key: key
          resources:
            requests:
              cpu: 250m
              memory: 128Mi
            limits:
              cpu: "1"
              memory: 512Mi
          volumeMounts:
            - name: data
              mountPath: /data
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: ryolo-drives
