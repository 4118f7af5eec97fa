# MTC_HOME of every role. The server's assignments name server-local paths
# (catalog scenarios, policies, the learner's checkpoint directory), so the
# learner and the workers mount the same volume at the same path: the claim
# is ReadWriteMany (NFS, CephFS, ...). On a one-node cluster ReadWriteOnce
# is enough (overlays/single-node).
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: mtc-home
spec:
  accessModes: [ReadWriteMany]
  resources:
    requests:
      storage: 20Gi
