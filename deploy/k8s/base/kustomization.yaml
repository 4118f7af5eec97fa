# mtc on Kubernetes: mtc-server (job store on a PersistentVolumeClaim, a
# Service for the client and cluster APIs), one mtc-learner, and the rollout
# workers as a Deployment whose replica count is the scaling knob.
# Render: kubectl kustomize deploy/k8s/base; apply an overlay with -k.
# Kept to fields kustomize v2.0.3 knows (Debian 12's kubectl 1.20) and newer
# ones still accept.
#
# CURVE keys (issue 7): the Secret mtc-curve-keys, made outside the
# manifests (no secret is committed), mounted read-only at /etc/mtc/keys in
# every pod:
#   server.key  server.pub     the server's key pair
#   member.key  member.pub     one key pair shared by the learner and workers
#                              (replicas come and go: one allow-list line)
#   probe.key   probe.pub      the server pod's own probe client
#   members.allow              member.pub
#   clients.allow              probe.pub and each user's .pub line
#   for k in server member probe; do mtc keygen --out keys/$k; done
#   mtc keygen --out ~/.mtc/alice          # a user's pair; only alice.pub goes in
#   cat keys/member.pub > keys/members.allow
#   cat keys/probe.pub ~/.mtc/alice.pub > keys/clients.allow
#   kubectl -n mtc create secret generic mtc-curve-keys --from-file=keys/
namespace: mtc
commonLabels:
  app.kubernetes.io/part-of: mtc
resources:
  - namespace.yaml
  - storage.yaml
  - server.yaml
  - learner.yaml
  - worker.yaml
images:
  - name: mtc
    newName: localhost/mtc
    newTag: latest
