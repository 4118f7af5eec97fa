# mtc on one box: server + learner + N rollout workers, one image, every role
# by its command. Works with podman-compose (Debian's 1.0.3) and docker compose.
#
#   MTC_IMAGE=localhost/mtc:latest podman-compose -p mtc -f deploy/compose.yaml up -d
#   mtc submit train --server tcp://127.0.0.1:7700 ... --wait
#
# Scaling: workers register with the server by themselves (no ports of their
# own). docker compose: `up -d --scale worker=N`. podman-compose 1.0.3 parses
# --scale but ignores it; it reads deploy.replicas, so set MTC_WORKERS=N:
#   MTC_WORKERS=3 podman-compose -p mtc -f deploy/compose.yaml up -d worker
# (give both to stay portable: MTC_WORKERS=3 ... up -d --scale worker=3 worker).
#
# Storage: only the server (and its one-shot catalog helper) mounts the
# volume mtc-home at /var/lib/mtc (MTC_HOME: job store, catalog, artifacts).
# The learner and the workers share no volume with it: each has a home of its
# own (an anonymous volume at /var/lib/mtc-member; podman-compose 1.0.3 gives
# the replicas of a service one such volume, which the cache allows) where
# scenarios and policies arrive over the cluster API by hash, and the
# learner keeps the job's files before it uploads them to the server
# (issue 18). Only the CURVE keys (mtc-keys, read-only) are mounted by all.
# The catalog service builds a small synthetic scenario catalog once; to use
# the benchmark maps instead, run
#   podman-compose ... run --rm -v ../shared/benchmark:/bench:ro catalog \
#     mtc-scenarios build --manifest /bench/MANIFEST.csv --osm-dir /bench/osm --out /var/lib/mtc/catalog
#
# Only the server's client API is published, on the host's loopback
# (MTC_CLIENT_PORT, default 7700); the cluster API and the learner's data
# sockets stay on the compose network.
#
# CURVE keys (every TCP endpoint beyond loopback is authenticated): the
# one-shot keygen service writes key pairs and allow-lists to the volume
# mtc-keys (kept when present), mounted read-only at /etc/mtc/keys in every
# role: server.key (the server), member.key (learner and workers, one pair
# for all replicas), probe.key (the server's healthcheck), client.key (the
# host's `mtc`), members.allow, clients.allow. A client on the host copies
# client.key and server.pub out of the volume and passes them:
#   podman run --rm -v mtc_mtc-keys:/k:ro localhost/mtc cat /k/client.key > client.key
#   mtc list --server tcp://127.0.0.1:7700 --curve-secret client.key --curve-server-key server.pub
# (or MTC_CURVE_SECRET / MTC_CURVE_SERVER_KEY). To allow more clients, append
# their .pub lines to clients.allow and restart the server.

x-mtc: &mtc
  image: ${MTC_IMAGE:-localhost/mtc:latest}
  environment:
    MTC_LOG: ${MTC_LOG:-info}
  volumes:
    - mtc-home:/var/lib/mtc
    - mtc-keys:/etc/mtc/keys:ro
  restart: unless-stopped

# Members: no MTC_HOME volume; a home of their own per container.
x-member: &member
  image: ${MTC_IMAGE:-localhost/mtc:latest}
  environment:
    MTC_LOG: ${MTC_LOG:-info}
  volumes:
    - /var/lib/mtc-member
    - mtc-keys:/etc/mtc/keys:ro
  restart: unless-stopped

services:
  # One-shot: CURVE key pairs and allow-lists on mtc-keys (kept when present).
  keygen:
    <<: *mtc
    restart: "no"
    volumes:
      - mtc-home:/var/lib/mtc
      - mtc-keys:/etc/mtc/keys
    command:
      - sh
      - -c
      - >-
        cd /etc/mtc/keys || exit 1; test -f server.key || {
        mtc keygen --out server && mtc keygen --out member &&
        mtc keygen --out probe && mtc keygen --out client &&
        cat member.pub > members.allow && cat probe.pub client.pub > clients.allow; }

  # One-shot: the scenario catalog on the volume (skipped when present).
  catalog:
    <<: *mtc
    restart: "no"
    command:
      - sh
      - -c
      - test -f /var/lib/mtc/catalog/catalog.json ||
        exec mtc-scenarios synth --out /var/lib/mtc/catalog --demands ${MTC_DEMANDS:-1000}

  server:
    <<: *mtc
    # Starts with keygen; restarts until the key files and the catalog are there.
    depends_on: [keygen]
    command:
      - mtc-server
      - --client-bind=tcp://0.0.0.0:7700
      - --cluster-bind=tcp://0.0.0.0:7701
      - --curve-secret=/etc/mtc/keys/server.key
      - --curve-allow-clients=/etc/mtc/keys/clients.allow
      - --curve-allow-members=/etc/mtc/keys/members.allow
      - --catalog=/var/lib/mtc/catalog
    ports:
      - "127.0.0.1:${MTC_CLIENT_PORT:-7700}:7700"
    healthcheck:
      # A real request: the client API lists (at most) one job. (A string,
      # i.e. CMD-SHELL: podman-compose 1.0.3 mis-quotes the CMD list form and
      # pops the list's first item in place, which breaks replicas.)
      test: mtc list --server tcp://127.0.0.1:7700 --limit 1
        --curve-secret /etc/mtc/keys/probe.key --curve-server-key /etc/mtc/keys/server.pub
      interval: 10s
      timeout: 12s
      retries: 3

  learner:
    <<: *member
    depends_on: [server]
    command:
      - mtc-learner
      - serve
      - --server=tcp://server:7701
      - --curve-secret=/etc/mtc/keys/member.key
      - --curve-server-key=/etc/mtc/keys/server.pub
      # Binds its data sockets on the container's interface and advertises
      # that address to workers.
      - --bind-host=eth0
      - --health-file=/tmp/mtc-health
      - --home=/var/lib/mtc-member
    healthcheck: &member-health
      # The server answered this member's heartbeat in the last 20 s.
      test: test $$(( $$(date +%s) - $$(stat -c %Y /tmp/mtc-health) )) -lt 20
      interval: 10s
      timeout: 5s
      retries: 3

  worker:
    <<: *member
    depends_on: [server]
    command:
      - mtc-worker
      - serve
      - --server=tcp://server:7701
      - --curve-secret=/etc/mtc/keys/member.key
      - --curve-server-key=/etc/mtc/keys/server.pub
      - --health-file=/tmp/mtc-health
      - --home=/var/lib/mtc-member
    healthcheck: *member-health
    deploy:
      replicas: ${MTC_WORKERS:-2}

volumes:
  mtc-home:
  mtc-keys:
