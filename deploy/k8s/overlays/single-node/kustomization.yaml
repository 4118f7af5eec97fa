# A one-node cluster (kind, minikube, k3s): the image loaded into the node
# (no registry), a smaller claim for the server and three rollout workers.
#   kubectl apply -k deploy/k8s/overlays/single-node
namespace: mtc
bases:
  - ../../base
images:
  - name: mtc
    newName: localhost/mtc
    newTag: latest
patchesStrategicMerge:
  - workers.yaml
  - storage.yaml
