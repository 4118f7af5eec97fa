# mtc-server: the control plane (job store, scheduler). One replica only: it
# owns $MTC_HOME/jobs.sqlite, hence strategy Recreate.
apiVersion: v1
kind: Service
metadata:
  name: mtc-server
spec:
  selector:
    app.kubernetes.io/name: mtc-server
  ports:
    - name: client
      port: 7700
      targetPort: client
    - name: cluster
      port: 7701
      targetPort: cluster
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: mtc-server
spec:
  replicas: 1
  strategy:
    type: Recreate
  selector:
    matchLabels:
      app.kubernetes.io/name: mtc-server
  template:
    metadata:
      labels:
        app.kubernetes.io/name: mtc-server
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      initContainers:
        # A small synthetic catalog on first start; replace it with the
        # benchmark (mtc-scenarios build ...) by a Job on the same claim.
        - name: catalog
          image: mtc
          command: [mtc-scenarios]
          args: [synth, --out=/var/lib/mtc/catalog, --demands=1000,3000]
          volumeMounts:
            - name: home
              mountPath: /var/lib/mtc
          resources:
            requests: {cpu: 500m, memory: 256Mi}
            limits: {memory: 512Mi}
      containers:
        - name: server
          image: mtc
          command: [mtc-server]
          args:
            - --client-bind=tcp://0.0.0.0:7700
            - --cluster-bind=tcp://0.0.0.0:7701
            - --curve-secret=/etc/mtc/keys/server.key
            - --curve-allow-clients=/etc/mtc/keys/clients.allow
            - --curve-allow-members=/etc/mtc/keys/members.allow
            - --catalog=/var/lib/mtc/catalog
          ports:
            - name: client
              containerPort: 7700
            - name: cluster
              containerPort: 7701
          volumeMounts:
            - name: home
              mountPath: /var/lib/mtc
            - name: curve-keys
              mountPath: /etc/mtc/keys
              readOnly: true
          # A real request on the client API (lists at most one job).
          readinessProbe:
            exec:
              command: [mtc, list, --server=tcp://127.0.0.1:7700, --limit=1,
                      --curve-secret=/etc/mtc/keys/probe.key,
                      --curve-server-key=/etc/mtc/keys/server.pub]
            periodSeconds: 10
            timeoutSeconds: 12
          livenessProbe:
            exec:
              command: [mtc, list, --server=tcp://127.0.0.1:7700, --limit=1,
                      --curve-secret=/etc/mtc/keys/probe.key,
                      --curve-server-key=/etc/mtc/keys/server.pub]
            initialDelaySeconds: 20
            periodSeconds: 20
            timeoutSeconds: 12
            failureThreshold: 6
          # Measured (deploy/footprint.sh; 2 shared cores, load 15-20): peak RSS
          # 12 MiB, 0.01 cores used while serving a train and an eval job. The
          # limit leaves room for big evaluation reports. No CPU limits in
          # this base: throttling only slows a role down.
          resources:
            requests: {cpu: 100m, memory: 64Mi}
            limits: {memory: 256Mi}
      volumes:
        - name: home
          persistentVolumeClaim:
            claimName: mtc-home
        # CURVE key files (see kustomization.yaml). 0440 with fsGroup: the
        # mtc user reads them through its group.
        - name: curve-keys
          secret:
            secretName: mtc-curve-keys
            defaultMode: 0440
