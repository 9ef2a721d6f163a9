#!/bin/sh
# Resolve requirements/<extra>.lock for each install the Makefile makes, in a fresh virtualenv.
set -eu
cd "$(dirname "$0")/.."
index=${TORCH_INDEX:+--extra-index-url $TORCH_INDEX}
for extra in serve dev; do
    venv=$(mktemp -d)
    "${PYTHON:-python3}" -m venv "$venv"
    # The CPU build of torch first, so nothing later can resolve a CUDA build.
    "$venv/bin/pip" install --quiet $index torch==2.13.0
    "$venv/bin/pip" install --quiet $index -e ".[$extra]"
    {
        echo "# Pinned install of the '$extra' set (Makefile). Regenerate: make lock"
        "$venv/bin/pip" freeze --exclude-editable
    } > "requirements/$extra.lock"
    rm -rf "$venv"
done
