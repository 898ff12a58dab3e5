# One accelpos-server with its SQLite database on a PersistentVolume. ONE replica: SQLite has a
# single writer, and the server keeps live sessions in memory; a StatefulSet never runs two
# pods of the same identity at once, so the old pod has released the volume before the new one
# opens the database.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: accelpos
  labels:
    app.kubernetes.io/name: accelpos
    app.kubernetes.io/component: server
spec:
  replicas: 1
  serviceName: accelpos-headless
  podManagementPolicy: OrderedReady
  updateStrategy:
    type: RollingUpdate
  selector:
    matchLabels:
      app.kubernetes.io/name: accelpos
      app.kubernetes.io/component: server
  template:
    metadata:
      labels:
        app.kubernetes.io/name: accelpos
        app.kubernetes.io/component: server
    spec:
      # SIGTERM starts the drain (--drain-deadline below); the kubelet's SIGKILL must come later.
      terminationGracePeriodSeconds: 30
      automountServiceAccountToken: false
      securityContext:
        # The image's user (deploy/Dockerfile); fsGroup makes the volume writable for it.
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        fsGroupChangePolicy: OnRootMismatch
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: accelpos-server
          image: registry.example.com/accelpos:0.1.0
          imagePullPolicy: IfNotPresent
          args: ["--drain-deadline", "10", "--checkpoint-every", "5"]
          envFrom:
            - configMapRef:
                name: accelpos-config
          ports:
            - name: grpc
              containerPort: 50061
              protocol: TCP
          # `accelpos health` (grpc.health.v1 over ACCELPOS_SERVER with ACCELPOS_CA): SERVING
          # only once the database is open and migrated and while it can be written. Kubernetes'
          # own grpc probe cannot speak TLS, hence exec.
          startupProbe:
            exec:
              command: ["accelpos", "health", "--timeout", "3"]
            periodSeconds: 2
            timeoutSeconds: 5
            failureThreshold: 90
          readinessProbe:
            exec:
              command: ["accelpos", "health", "--timeout", "3"]
            periodSeconds: 5
            timeoutSeconds: 5
            failureThreshold: 2
          livenessProbe:
            exec:
              command: ["accelpos", "health", "--timeout", "3"]
            periodSeconds: 15
            timeoutSeconds: 5
            failureThreshold: 4
          resources:
            requests:
              cpu: 250m
              memory: 256Mi
            limits:
              cpu: "2"
              memory: 1Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: data
              mountPath: /var/lib/accelpos
            - name: tls
              mountPath: /etc/accelpos/tls
              readOnly: true
            # SQLite's temporary files (large sorts) with a read-only root filesystem.
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: tls
          secret:
            secretName: accelpos-tls
            defaultMode: 0440
        - name: tmp
          emptyDir:
            sizeLimit: 256Mi
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 5Gi
