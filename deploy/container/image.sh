#!/usr/bin/env bash
# Builds the mtc container image (deploy/container/Containerfile) with podman.
#
#   bash deploy/container/image.sh            base (if missing) + image mtc:latest
#   bash deploy/container/image.sh base       only the local Debian 12 base image
#
# This machine has no container registry, so the base is made here from
# Debian's packages: debootstrap --variant=minbase bookworm, then podman
# import, tagged localhost/mtc-base:bookworm. With a registry, build the same
# Containerfile on debian:bookworm-slim (its default):
#   podman build -f deploy/container/Containerfile -t mtc .      (or docker build)
#
# Host quirks are set here, not in the image: podman on this host needs the
# runc runtime (crun fails on its cgroup setup) and default_ulimits = [] in a
# containers.conf (written to $MTC_CONTAINER_WORK and exported as
# CONTAINERS_CONF). Environment: MTC_IMAGE (default mtc:latest),
# MTC_BASE_IMAGE (default localhost/mtc-base:bookworm), MTC_CONTAINER_WORK
# (default ./build-container), MTC_DEBIAN_MIRROR (default deb.debian.org).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
work="${MTC_CONTAINER_WORK:-$here/build-container}"
image="${MTC_IMAGE:-mtc:latest}"
base="${MTC_BASE_IMAGE:-localhost/mtc-base:bookworm}"
mirror="${MTC_DEBIAN_MIRROR:-http://deb.debian.org/debian}"
mode="${1:-image}"
mkdir -p "$work"

log() { printf '\033[1m[image %s]\033[0m %s\n' "$(date +%H:%M:%S)" "$*" >&2; }
timed() {  # timed LABEL CMD...: runs CMD, logs its wall time
  local label="$1" t0 rc=0
  shift
  t0=$(date +%s%N)
  "$@" || rc=$?
  local ms=$(( ($(date +%s%N) - t0) / 1000000 ))
  log "$label: $((ms / 1000)).$(( (ms % 1000) / 100 )) s (exit $rc)"
  return $rc
}

# Host quirks (see above).
source "$here/deploy/container/host_quirks.sh"

build_base() {
  if podman image exists "$base"; then
    log "base $base exists (podman rmi $base to rebuild it)"
    return
  fi
  command -v debootstrap >/dev/null || { echo "image.sh: debootstrap is missing (apt-get install debootstrap)" >&2; exit 1; }
  local root="$work/rootfs"
  rm -rf "$root"
  timed "debootstrap --variant=minbase bookworm" \
    sh -c "debootstrap --variant=minbase bookworm '$root' '$mirror' >'$work/debootstrap.log' 2>&1" ||
    { tail -20 "$work/debootstrap.log" >&2; exit 1; }
  # The same apt sources a bookworm-slim image has (main, updates, security).
  cat >"$root/etc/apt/sources.list" <<SOURCES
deb $mirror bookworm main
deb $mirror bookworm-updates main
deb ${mirror%/debian}/debian-security bookworm-security main
SOURCES
  rm -rf "$root"/var/cache/apt/archives/*.deb "$root"/var/lib/apt/lists/*
  timed "podman import" sh -c "tar -C '$root' -c . | podman import --change 'CMD [\"/bin/bash\"]' - '$base' >/dev/null"
  rm -rf "$root"
}

build_image() {
  # Each output line gets the time, so that the steps' durations can be read.
  local t0 rc ms
  t0=$(date +%s%N)
  set +e
  podman build --build-arg "BASE=$base" --build-arg "JOBS=${MTC_JOBS:-}" \
    -f "$here/deploy/container/Containerfile" -t "$image" "$here" 2>&1 |
    while IFS= read -r line; do printf '%(%H:%M:%S)T %s\n' -1 "$line"; done
  rc=${PIPESTATUS[0]}
  set -e
  ms=$(( ($(date +%s%N) - t0) / 1000000 ))
  log "podman build $image: $((ms / 1000)).$(( (ms % 1000) / 100 )) s (exit $rc)"
  [ "$rc" -eq 0 ] || exit "$rc"
  podman image ls --format '{{.Repository}}:{{.Tag}} {{.Size}}' | grep -E "^(localhost/)?(${image%%:*}|mtc-base)" >&2 || true
}

case "$mode" in
  base) build_base ;;
  image) build_base; build_image ;;
  *) echo "usage: deploy/container/image.sh [image|base]" >&2; exit 2 ;;
esac
