# Three omnid replicas. Readiness and liveness are the gRPC health service itself
# (grpc.health.v1: "" is readiness, NOT_SERVING while loading and from SIGTERM on; "liveness"
# stays SERVING while a replica drains). Requests and limits come from the measured per-chunk
# cost (docs/deploy.md, "Capacity", 2026-12-16): on 2 cores a replica serves 16-32 robots at 10 Hz
# with the 50-step lift policies (25 ms CPU a chunk) and 128+ with their 2-step consistency
# students (4 ms); peak RSS 201-214 MiB. replicas = robots / 16 (or / 128), plus one spare.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: omnid
  labels: {app.kubernetes.io/name: omnid}
spec:
  replicas: 3
  selector:
    matchLabels: {app.kubernetes.io/name: omnid}
  strategy:
    type: RollingUpdate
    rollingUpdate: {maxSurge: 1, maxUnavailable: 0}
  template:
    metadata:
      labels: {app.kubernetes.io/name: omnid}
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
    spec:
      # > limits.drain_delay_s + limits.drain_timeout_s (configmap.yaml): 5 + 20 < 30.
      terminationGracePeriodSeconds: 30
      securityContext: {runAsNonRoot: true, runAsUser: 65532, runAsGroup: 65532}
      containers:
        - name: omnid
          image: omnid:latest  # deploy/docker/Dockerfile
          args: ["--config", "/etc/omnid/server.yaml"]
          ports:
            - {name: grpc, containerPort: 50051}
            - {name: agent, containerPort: 50052}
            - {name: metrics, containerPort: 9464}
          env:
            - name: PGPASSWORD
              valueFrom: {secretKeyRef: {name: omnid-postgres, key: password}}
          # Loading plugins and models takes seconds; until then the replica gets no traffic.
          startupProbe:
            grpc: {port: 50051}
            periodSeconds: 2
            failureThreshold: 60
          readinessProbe:
            grpc: {port: 50051}
            periodSeconds: 2
            failureThreshold: 1
            successThreshold: 1
          livenessProbe:
            grpc: {port: 50051, service: liveness}
            periodSeconds: 10
            timeoutSeconds: 2
            failureThreshold: 3
          resources:
            requests: {cpu: "2", memory: 512Mi}
            limits: {memory: 1Gi}
          volumeMounts:
            - {name: config, mountPath: /etc/omnid, readOnly: true}
            - {name: models, mountPath: /models, readOnly: true}
      volumes:
        - name: config
          configMap: {name: omnid-config}
        - name: models
          persistentVolumeClaim: {claimName: omnid-models, readOnly: true}
