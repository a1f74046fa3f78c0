#!/usr/bin/env bash
# Builds synthgen with `--device torch` (cargo feature `tch`: libtorch's CPU kernels through
# burn-tch). tch 0.22 links PyTorch 2.9.0, which this installs from PyPI into a virtual
# environment in the user cache on first use (about 7 GB with the CUDA libraries PyPI's Linux
# wheel depends on); the binary finds libtorch there through its rpath (generator/build.rs).
# Usage: scripts/libtorch.sh [more cargo build arguments]; the binary is target/tch/release/synthgen.
set -euo pipefail
cd "$(dirname "$0")/.."
venv="${XDG_CACHE_HOME:-$HOME/.cache}/synthgen/libtorch"
if ! "$venv/bin/python" -c "import torch, sys; sys.exit(torch.__version__.split('+')[0] != '2.9.0')" 2>/dev/null; then
  echo "installing torch 2.9.0 into $venv" >&2
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet torch==2.9.0
fi
export LIBTORCH_USE_PYTORCH=1 PATH="$venv/bin:$PATH"
exec cargo build --release -p synthgen --features tch --target-dir target/tch "$@"
