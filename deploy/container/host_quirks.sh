# Sourced by the container scripts: podman settings this host needs, kept out
# of the image. runc instead of crun (crun fails on this host's cgroup
# setup) and no default ulimits (the host refuses podman's default nofile).
# Uses $work (a scratch folder) and exports CONTAINERS_CONF.
if ! command -v podman >/dev/null; then
  echo "podman is missing: apt-get install podman runc (and podman-compose for compose)" >&2
  exit 1
fi
if [ -z "${CONTAINERS_CONF:-}" ]; then
  cat >"$work/containers.conf" <<'CONF'
[containers]
default_ulimits = []

[engine]
runtime = "runc"
CONF
  export CONTAINERS_CONF="$work/containers.conf"
fi
