# mtc-worker: one libsumo simulation per pod. Each registers with the server
# by itself and gets training or evaluation work: `replicas` is the scaling
# knob (overlays set it; `kubectl scale deployment/mtc-worker --replicas=N`).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: mtc-worker
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: mtc-worker
  template:
    metadata:
      labels:
        app.kubernetes.io/name: mtc-worker
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      # Gives the assignment back to the server on SIGTERM.
      terminationGracePeriodSeconds: 30
      containers:
        - name: worker
          image: mtc
          command: [mtc-worker]
          args:
            - serve
            - --server=tcp://mtc-server:7701
            - --curve-secret=/etc/mtc/keys/member.key
            - --curve-server-key=/etc/mtc/keys/server.pub
            - --health-file=$(MTC_HEALTH_FILE)
            # Its own home (an emptyDir): the content cache.
            - --home=/var/lib/mtc-member
            - --cache-max-mb=6144
          env:
            - name: MTC_HEALTH_FILE
              value: /tmp/mtc-health
          volumeMounts:
            - name: home
              mountPath: /var/lib/mtc-member
            - name: tmp
              mountPath: /tmp
            - name: curve-keys
              mountPath: /etc/mtc/keys
              readOnly: true
          startupProbe:
            exec:
              command: [sh, -c, 'test -f "$MTC_HEALTH_FILE"']
            periodSeconds: 5
            failureThreshold: 60
          readinessProbe:
            exec:
              command: [sh, -c, 'test $(( $(date +%s) - $(stat -c %Y "$MTC_HEALTH_FILE") )) -lt 10']
            periodSeconds: 10
          livenessProbe:
            exec:
              command: [sh, -c, 'test $(( $(date +%s) - $(stat -c %Y "$MTC_HEALTH_FILE") )) -lt 60']
            periodSeconds: 20
            failureThreshold: 3
          # Measured (deploy/footprint.sh; the main job's four real maps at
          # 1000 and 3000 veh/h; 2 shared cores, load 15-20): peak RSS 109 MiB
          # (67 MiB idle); CPU used 0.16 cores (starved), used + waited up to
          # 2 cores (an upper bound). One SUMO thread: request one core.
          resources:
            requests: {cpu: "1", memory: 256Mi}
            limits: {memory: 512Mi}
      volumes:
        # No shared volume: what the server's assignments name comes over
        # the cluster API into this cache (lost with the pod, fetched again).
        - name: home
          emptyDir:
            sizeLimit: 8Gi
        - name: tmp
          emptyDir: {}
        # CURVE key files (see kustomization.yaml). 0440 with fsGroup: the
        # mtc user reads them through its group.
        - name: curve-keys
          secret:
            secretName: mtc-curve-keys
            defaultMode: 0440
