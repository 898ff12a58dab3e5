# kubectl apply -k deploy/k8s   (after creating the Secret accelpos-tls: deploy/README.md)
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
labels:
  - pairs:
      app.kubernetes.io/part-of: accelpos
resources:
  - configmap.yaml
  - service.yaml
  - statefulset.yaml
# secret-tls.example.yaml is a template only: the real Secret is created out of band.
