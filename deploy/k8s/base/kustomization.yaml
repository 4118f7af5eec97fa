# mtc on Kubernetes: mtc-server (job store on a PersistentVolumeClaim, a
# Service for the client and cluster APIs), one mtc-learner, and the rollout
# workers as a Deployment whose replica count is the scaling knob.
# Render: kubectl kustomize deploy/k8s/base; apply an overlay with -k.
# Kept to fields kustomize v2.0.3 knows (Debian 12's kubectl 1.20) and newer
# ones still accept.
namespace: mtc
commonLabels:
  app.kubernetes.io/part-of: mtc
resources:
  - storage.yaml
  - server.yaml
  - learner.yaml
  - worker.yaml
images:
  - name: mtc
    newName: localhost/mtc
    newTag: latest
