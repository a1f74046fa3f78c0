#!/usr/bin/env bash
# The Python reader check: reads a dataset with the PyPI `webdataset` package
# (tests/python/read_webdataset.py). Without an argument it writes the tiny dataset of
# dataset_spec's example first; generator/tests/it/python_reader.rs passes a dataset that
# `synthgen render` made, which is also loaded with Hugging Face `datasets`
# (tests/python/load_with_hf_datasets.py, through the dataset card `synthgen index` writes).
#
#   bash tests/python/check_tiny_dataset.sh [DATASET_DIR]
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
if [ $# -ge 1 ]; then
    "$venv/bin/python" "$repo/tests/python/read_webdataset.py" "$1"
    exec "$venv/bin/python" "$repo/tests/python/load_with_hf_datasets.py" "$1"
fi
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
(cd "$repo" && cargo run --quiet -p dataset_spec --example write_tiny_dataset -- "$out/tiny")
"$venv/bin/python" "$repo/tests/python/read_webdataset.py" "$out/tiny"
