# mtc-learner: SAC for the running training job. It binds its data sockets on
# the pod's own address (downward API) and advertises them to the server,
# which hands them to the workers; those ports are ephemeral, so no Service.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: mtc-learner
spec:
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: mtc-learner
  template:
    metadata:
      labels:
        app.kubernetes.io/name: mtc-learner
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      containers:
        - name: learner
          image: mtc
          command: [mtc-learner]
          args:
            - serve
            - --server=tcp://mtc-server:7701
            - --curve-secret=/etc/mtc/keys/member.key
            - --curve-server-key=/etc/mtc/keys/server.pub
            - --bind-host=$(POD_IP)
            - --health-file=$(MTC_HEALTH_FILE)
            # Its own home (an emptyDir): its content cache and the job's
            # files before they are uploaded to the server.
            - --home=/var/lib/mtc-member
          env:
            - name: POD_IP
              valueFrom:
                fieldRef:
                  fieldPath: status.podIP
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
          # The health file is rewritten after every heartbeat the server
          # answers: its age is the time since the last contact.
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
          # Measured (deploy/footprint.sh; default SAC: 256,256 hidden, batch
          # 256; 2 shared cores, load 15-20): peak RSS 76 MiB with a part-full
          # replay (a full 5e4 one adds ~25 MB); CPU used 0.13 cores (starved),
          # used + waited 1.4 cores. One training thread: request one core.
          # The limit leaves room for jobs that ask a 10x replay capacity.
          resources:
            requests: {cpu: "1", memory: 256Mi}
            limits: {memory: 1Gi}
      volumes:
        # No shared volume: what the server's assignments name comes over
        # the cluster API into this cache (lost with the pod, fetched again).
        - name: home
          emptyDir:
            sizeLimit: 4Gi
        - name: tmp
          emptyDir: {}
        # CURVE key files (see kustomization.yaml). 0440 with fsGroup: the
        # mtc user reads them through its group.
        - name: curve-keys
          secret:
            secretName: mtc-curve-keys
            defaultMode: 0440
