#!/usr/bin/env bash
# The install steps of synthgen's container image (scripts/container/Containerfile). They live
# here, not in the Containerfile, so that CI runs the very same steps on its own machine: no
# image registry is reachable there, so this script is what gets tested.
#
#   install.sh packages            Debian packages that Blender's bpy and synthgen need at run
#                                  time (root; installs only what is missing)
#   install.sh build PREFIX [BIN]  synthgen into PREFIX/bin: a release build (needs cargo), or
#                                  the already built binary BIN (CI passes its test build)
#   install.sh blender PREFIX      Blender as bpy 4.5 into synthgen's cache ($XDG_CACHE_HOME),
#                                  through `synthgen blender`, the same path a user's first run takes
#   install.sh check PREFIX        renders one tiny frame on the CPU and verifies the shard
set -euo pipefail

# What `ldd` lists for bpy 4.5's module beyond glibc, plus Python 3.11 (Debian 12's python3)
# with venv and pip for the bpy wheel.
packages=(ca-certificates python3 python3-venv python3-pip libx11-6 libxrender1 libxfixes3 libxi6
  libxkbcommon0 libxext6 libxxf86vm1 libsm6 libice6 libgl1)

usage() {
  echo "usage: $0 packages | build PREFIX [BINARY] | blender PREFIX | check PREFIX" >&2
  exit 2
}

step=${1:-}
[[ -n $step ]] || usage
shift

case $step in
packages)
  missing=()
  for package in "${packages[@]}"; do
    dpkg-query -W -f='${Status}' "$package" 2>/dev/null | grep -q "install ok installed" || missing+=("$package")
  done
  if ((${#missing[@]} == 0)); then
    echo "packages: all ${#packages[@]} present"
    exit 0
  fi
  if ((EUID != 0)); then
    echo "packages: missing ${missing[*]}; run this step as root (apt-get install)" >&2
    exit 1
  fi
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}"
  rm -rf /var/lib/apt/lists/*
  python3 -c 'import sys; assert sys.version_info[:2] == (3, 11), f"bpy 4.5 needs Python 3.11, python3 is {sys.version}"'
  echo "packages: installed ${missing[*]}"
  ;;
build)
  prefix=${1:?"build needs PREFIX"}
  binary=${2:-}
  if [[ -z $binary ]]; then
    cd "$(dirname "$0")/../.."
    # An empty build argument means "not given": let build.rs ask git instead.
    [[ -n ${SYNTHGEN_GIT_REVISION:-} ]] || unset SYNTHGEN_GIT_REVISION
    cargo build --release --locked -p synthgen
    binary=target/release/synthgen
  fi
  install -D -m 0755 "$binary" "$prefix/bin/synthgen"
  "$prefix/bin/synthgen" --version
  ;;
blender)
  prefix=${1:?"blender needs PREFIX"}
  "$prefix/bin/synthgen" blender
  ;;
check)
  prefix=${1:?"check needs PREFIX"}
  scratch=$(mktemp -d)
  trap 'rm -rf "$scratch"' EXIT
  # --device cpu whatever the image's default: image builds have no GPU.
  "$prefix/bin/synthgen" render --frames 1 --sequence-length 1 --scale 0.05 --samples 1 --device cpu \
    --seed 0 --out "$scratch/dataset"
  "$prefix/bin/synthgen" verify "$scratch/dataset"
  echo "check: one frame rendered and verified with $prefix/bin/synthgen"
  ;;
*) usage ;;
esac
