# The scaling knob, and the workers spread over the nodes (best effort).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: mtc-worker
spec:
  replicas: 6
  template:
    spec:
      topologySpreadConstraints:
        - maxSkew: 1
          topologyKey: kubernetes.io/hostname
          whenUnsatisfiable: ScheduleAnyway
          labelSelector:
            matchLabels:
              app.kubernetes.io/name: mtc-worker
