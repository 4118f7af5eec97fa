# Several nodes (a cloud node pool, a lab cluster) without ReadWriteMany
# storage: the server's claim is ReadWriteOnce (base), members have their own
# emptyDir caches and get their content over the cluster API, so workers may
# run on any node. Six workers spread over the nodes.
#   kubectl apply -k deploy/k8s/overlays/multi-node
namespace: mtc
bases:
  - ../../base
images:
  - name: mtc
    newName: localhost/mtc
    newTag: latest
patchesStrategicMerge:
  - workers.yaml
