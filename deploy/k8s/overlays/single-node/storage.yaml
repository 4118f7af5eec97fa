apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: mtc-home
spec:
  accessModes: [ReadWriteOnce]
  resources:
    requests:
      storage: 5Gi
