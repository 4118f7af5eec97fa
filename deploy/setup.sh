#!/usr/bin/env bash
# Sets up a fresh Debian 12 machine for mtc and builds it.
#
#   bash deploy/setup.sh            install packages (skips installed ones) + build
#   bash deploy/setup.sh test       ... then run the whole test suite (ctest)
#   bash deploy/setup.sh demo       ... then run the main job (deploy/demo.sh)
#   bash deploy/setup.sh bench      ... plus the benchmark references (PyTorch)
#
# Environment: MTC_BUILD_DIR (default ./build), MTC_BUILD_TYPE (Release),
# MTC_JOBS (default: nproc), MTC_SKIP_APT=1 to skip package installation,
# MTC_SKIP_FUZZ=1 to leave out the fuzz run of `test`.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$here"
mode="${1:-build}"
build_dir="${MTC_BUILD_DIR:-$here/build}"
build_type="${MTC_BUILD_TYPE:-Release}"
jobs="${MTC_JOBS:-$(nproc)}"

# Every Debian package the project needs to build, test and run.
packages=(
  build-essential cmake ninja-build pkg-config ccache git
  libprotobuf-dev protobuf-compiler
  libzmq3-dev cppzmq-dev libsodium-dev
  libeigen3-dev libspdlog-dev libfmt-dev libsqlite3-dev libgtest-dev libgmock-dev libcli11-dev
  libpugixml-dev libcurl4-openssl-dev
  sumo sumo-tools python3 python3-yaml curl
  gnuplot-nox
  # The Python package (python/): pybind11 module, client, policy readers.
  python3-dev pybind11-dev python3-numpy python3-protobuf python3-zmq python3-pandas
)
# `test` also renders the Kubernetes manifests (tests/deploy) with kubectl;
# an existing kubectl (maybe another vendor's package) is kept.
if [ "$mode" = "test" ] && ! command -v kubectl >/dev/null; then
  packages+=(kubernetes-client)
fi
# `test` also runs the Python tests (pytest; load_policy and mtc-export need torch)
# and the sumo-gui screenshot test under a virtual X server (xvfb).
if [ "$mode" = "test" ]; then
  packages+=(python3-pytest python3-torch xvfb)
fi
# `test` also runs the short libFuzzer run (deploy/fuzz.sh): clang and its
# runtime libraries (libFuzzer, ASan, UBSan).
if [ "$mode" = "test" ] && [ "${MTC_SKIP_FUZZ:-0}" != "1" ]; then
  packages+=(clang libclang-rt-dev)
fi
bench_packages=(python3-torch libopenblas0-pthread)

log() { printf '\033[1m[setup]\033[0m %s\n' "$*" >&2; }

install_packages() {
  local missing=()
  for p in "$@"; do
    if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
      missing+=("$p")
    fi
  done
  if [ ${#missing[@]} -eq 0 ]; then
    log "all ${#} packages already installed"
    return
  fi
  log "installing ${missing[*]}"
  local sudo=""
  [ "$(id -u)" -eq 0 ] || sudo="sudo"
  export DEBIAN_FRONTEND=noninteractive
  # apt-get update once per machine (or when the lists are missing).
  if [ ! -f /var/lib/apt/periodic/mtc-updated ] || [ -z "$(ls -A /var/lib/apt/lists 2>/dev/null | grep -v lock)" ]; then
    $sudo apt-get update -qq
    $sudo mkdir -p /var/lib/apt/periodic && $sudo touch /var/lib/apt/periodic/mtc-updated
  fi
  $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
}

if [ "${MTC_SKIP_APT:-0}" != "1" ]; then
  install_packages "${packages[@]}"
  [ "$mode" != "bench" ] || install_packages "${bench_packages[@]}"
fi

export SUMO_HOME="${SUMO_HOME:-/usr/share/sumo}"

log "configuring $build_dir ($build_type)"
cmake -S "$here" -B "$build_dir" -G Ninja -DCMAKE_BUILD_TYPE="$build_type" >/dev/null
log "building with $jobs jobs"
cmake --build "$build_dir" -j "$jobs"
# The Python package into Debian's interpreter's site directory (root only;
# else use PYTHONPATH=$build_dir/python).
if [ -d "$build_dir/python/mtc" ] && [ -w /usr/local/lib ]; then
  cmake --install "$build_dir" --component python >/dev/null &&
    log "installed the Python package: /usr/bin/python3 -c 'import mtc'"
fi

case "$mode" in
  build) ;;
  test)
    log "running tests"
    cd "$build_dir"
    ctest --output-on-failure -j "$jobs" --timeout 600
    cd "$here"
    if [ "${MTC_SKIP_FUZZ:-0}" != "1" ]; then
      log "short fuzz run (15 s per target; deploy/fuzz.sh SECONDS for a longer one)"
      MTC_JOBS="$jobs" bash "$here/deploy/fuzz.sh" 15
    fi
    ;;
  demo)
    MTC_BUILD_DIR="$build_dir" bash "$here/deploy/demo.sh"
    ;;
  bench)
    for b in "$build_dir"/bin/mtc-bench-*; do
      [ -x "$b" ] && { log "running $b"; "$b"; }
    done
    ;;
  *)
    echo "usage: deploy/setup.sh [build|test|demo|bench]" >&2
    exit 2
    ;;
esac
