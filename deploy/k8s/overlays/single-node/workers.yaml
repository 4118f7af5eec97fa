# The scaling knob: rollout workers (one SUMO each).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: mtc-worker
spec:
  replicas: 3
