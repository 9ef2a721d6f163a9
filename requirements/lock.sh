#!/bin/sh
# Resolve requirements/<install>.lock for each install the Makefile makes, in a fresh virtualenv.
set -eu
cd "$(dirname "$0")/.."
index=${TORCH_INDEX:+--extra-index-url $TORCH_INDEX}
# serve.lock is what `make serve` and the image install: the service and its client (the
# README's examples run on it); dev.lock is everything.
for pair in serve:serve,client dev:dev; do
    lock=${pair%%:*} extras=${pair#*:}
    venv=$(mktemp -d)
    "${PYTHON:-python3}" -m venv "$venv"
    # The CPU build of torch first, so nothing later can resolve a CUDA build.
    "$venv/bin/pip" install --quiet $index torch==2.13.0
    "$venv/bin/pip" install --quiet $index -e ".[$extras]"
    {
        echo "# Pinned install of the '$extras' set (Makefile). Regenerate: make lock"
        # --all keeps setuptools, which torch requires at run time; pip is left to the installer.
        "$venv/bin/pip" freeze --all --exclude pip --exclude-editable
        # What only an older 3.11 needs, which the freeze leaves out (older_python.py).
        "$venv/bin/python" requirements/older_python.py
    } > "requirements/$lock.lock"
    rm -rf "$venv"
done
