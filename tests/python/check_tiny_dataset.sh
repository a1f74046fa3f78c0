#!/usr/bin/env bash
# The Python reader check: writes the tiny dataset with dataset_spec's example and reads
# it back with the PyPI `webdataset` package (tests/python/read_webdataset.py).
#
#   bash tests/python/check_tiny_dataset.sh
#
# Needs python3 (with venv) and network access to PyPI the first time; the virtual
# environment is kept in $PY_VENV (default target/python-venv) and reused.
set -euo pipefail
repo=$(cd "$(dirname "$0")/../.." && pwd)
venv=${PY_VENV:-$repo/target/python-venv}
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
fi
"$venv/bin/pip" install --quiet --disable-pip-version-check -r "$repo/tests/python/requirements.txt"
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
(cd "$repo" && cargo run --quiet -p dataset_spec --example write_tiny_dataset -- "$out/tiny")
"$venv/bin/python" "$repo/tests/python/read_webdataset.py" "$out/tiny"
