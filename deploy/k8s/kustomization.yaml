# omnid on Kubernetes: `kubectl apply -k deploy/k8s` (namespace omnid). Checked offline by
# tests/python/test_deploy.py (the invariants below, and the ConfigMap's server.yaml loaded by
# omnid-server --check against the repository's models). docs/deploy.md explains each choice.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: omnid
resources:
  - namespace.yaml
  - configmap.yaml
  - models-pvc.yaml
  - deployment.yaml
  - service.yaml
  - pdb.yaml
