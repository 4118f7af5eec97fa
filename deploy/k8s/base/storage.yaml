# MTC_HOME of the server: the job store, the catalog, the artifacts users
# download. Only the server mounts it: members get scenarios and policies
# over the cluster API (by hash, into their own cache) and the learner
# uploads its checkpoints and policies, so ReadWriteOnce is enough on any
# cluster, one node or many (issue 18).
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: mtc-home
spec:
  accessModes: [ReadWriteOnce]
  resources:
    requests:
      storage: 20Gi
