# Clients (gateways, readers) use the ClusterIP Service "accelpos"; the headless one gives the
# StatefulSet's single pod its stable name (accelpos-0.accelpos-headless).
apiVersion: v1
kind: Service
metadata:
  name: accelpos
  labels:
    app.kubernetes.io/name: accelpos
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: accelpos
    app.kubernetes.io/component: server
  ports:
    - name: grpc
      port: 50061
      targetPort: grpc
      protocol: TCP
---
apiVersion: v1
kind: Service
metadata:
  name: accelpos-headless
  labels:
    app.kubernetes.io/name: accelpos
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/name: accelpos
    app.kubernetes.io/component: server
  ports:
    - name: grpc
      port: 50061
      targetPort: grpc
      protocol: TCP
