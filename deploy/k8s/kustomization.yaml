# kubectl apply -k deploy/k8s   (set the image with `kustomize edit set image ryolo=REGISTRY/ryolo:TAG`)
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - deployment.yaml
  - service.yaml
  - hpa.yaml
  - pdb.yaml
  - label-job.yaml
  - networkpolicy.yaml
labels:
  - pairs:
      app.kubernetes.io/part-of: ryolo
