# Template of the Secret the StatefulSet mounts (NOT applied by kustomization.yaml). Create the
# real one from your files instead:
#   kubectl create secret generic accelpos-tls \
#     --from-file=tls.crt=server.crt --from-file=tls.key=server.key --from-file=ca.crt=ca.crt
# The server certificate must name the Service (accelpos, accelpos.<namespace>.svc) and
# "localhost" (the probes run `accelpos health` inside the pod).
apiVersion: v1
kind: Secret
metadata:
  name: accelpos-tls
  labels:
    app.kubernetes.io/name: accelpos
type: Opaque
stringData:
  tls.crt: |
    -----BEGIN CERTIFICATE-----
    (server certificate chain, PEM)
    -----END CERTIFICATE-----
  tls.key: |
    -----BEGIN PRIVATE KEY-----
    (server private key, PEM)
    -----END PRIVATE KEY-----
  ca.crt: |
    -----BEGIN CERTIFICATE-----
    (CA that signed tls.crt; with ACCELPOS_TLS_CLIENT_CA also the client certificates' CA)
    -----END CERTIFICATE-----
