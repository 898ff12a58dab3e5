# The server's and the in-pod CLI's settings (service.md: environment variables mirror flags).
apiVersion: v1
kind: ConfigMap
metadata:
  name: accelpos-config
  labels:
    app.kubernetes.io/name: accelpos
data:
  # Non-loopback listener: the server requires TLS (and tokens) for it.
  ACCELPOS_LISTEN: "0.0.0.0:50061"
  # On the PersistentVolume (statefulset.yaml, volumeClaimTemplates "data").
  ACCELPOS_DB: "/var/lib/accelpos/accelpos.sqlite"
  # Prometheus /metrics stays on the pod's loopback (the server refuses a non-loopback
  # metrics listener without --insecure); scrape it through a sidecar or port-forward.
  ACCELPOS_METRICS: "127.0.0.1:9461"
  # Files of the Secret accelpos-tls, mounted at /etc/accelpos/tls.
  ACCELPOS_TLS_CERT: "/etc/accelpos/tls/tls.crt"
  ACCELPOS_TLS_KEY: "/etc/accelpos/tls/tls.key"
  # For client certificates (mutual TLS) add:  ACCELPOS_TLS_CLIENT_CA: "/etc/accelpos/tls/ca.crt"
  # One JSON object per log line (ts, level, msg, session, sensor_set, ...) for the cluster's
  # log collector.
  ACCELPOS_LOG_FORMAT: "json"
  # The probes' `accelpos health` inside the pod: the certificate must name "localhost".
  ACCELPOS_SERVER: "localhost:50061"
  ACCELPOS_CA: "/etc/accelpos/tls/ca.crt"
