# syntax=docker/dockerfile:1
# The CURVE risk service as an image: `curve serve` on 0.0.0.0:8000 with the shipped checkpoint.
#
#   docker build -t curve-risk .
#   docker run --rm -p 127.0.0.1:8000:8000 curve-risk      # in-process session store
#
# Two stages: `build` installs the serve lock (CPU torch) and the package into a virtualenv;
# `runtime` copies that virtualenv and the checkpoint onto a clean base and runs as a non-root
# user. docs/deploy.md has the compose stack built from this image and what CI checks of it.

ARG PYTHON_IMAGE=python:3.11-slim-bookworm

# --- build: the virtualenv ------------------------------------------------------------------------
FROM ${PYTHON_IMAGE} AS build

# torch is locked to its CPU build (torch==2.13.0+cpu), which only PyTorch's CPU wheel index
# carries: with it as an extra index pip takes that build and never a CUDA one (the same install
# as the Makefile's TORCH_INDEX).
ARG TORCH_INDEX=https://download.pytorch.org/whl/cpu
# Where pip finds the rest of the lock (pip's default, PyPI); a build that cannot reach PyPI
# names its own index (tests/deploy/test_image.py offers the host's downloaded wheels).
ARG PIP_INDEX_URL=https://pypi.org/simple
ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PATH=/opt/venv/bin:$PATH
RUN python -m venv /opt/venv
WORKDIR /src

# The lock first, alone: its layer (about 1 GB of wheels) is rebuilt only when the lock changes.
COPY requirements/serve.lock requirements/serve.lock
RUN pip install --extra-index-url "${TORCH_INDEX}" -r requirements/serve.lock

# Then the package itself, without dependencies (the lock has them all). Not editable: the
# runtime stage has no source tree.
COPY pyproject.toml README.md ./
COPY curve_core curve_core
COPY service service
COPY curve_client curve_client
RUN pip install --no-deps . \
    && python -c "import torch; assert not torch.cuda.is_available() and '+cpu' in torch.__version__, torch.__version__"

# --- runtime ------------------------------------------------------------------------------------
FROM ${PYTHON_IMAGE} AS runtime

# A fixed, numeric non-root uid/gid, so `runAsNonRoot` (Kubernetes) can verify it.
RUN groupadd --system --gid 10001 curve \
    && useradd --system --uid 10001 --gid curve --no-create-home --home-dir /nonexistent \
       --shell /usr/sbin/nologin curve

COPY --from=build /opt/venv /opt/venv
# The shipped checkpoint, owned by root and read-only to the service (it verifies the sha256
# beside the weights at start-up).
COPY weights/curve-v3.json weights/curve-v3.safetensors /app/weights/

# CURVE_CHECKPOINT is absolute: the default (weights/ beside the source) is not in the image.
# The service writes nothing, so no byte-code either (site-packages is root's).
ENV PATH=/opt/venv/bin:$PATH \
    PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    CURVE_HOST=0.0.0.0 \
    CURVE_PORT=8000 \
    CURVE_CHECKPOINT=/app/weights/curve-v3
WORKDIR /app
USER 10001:10001
EXPOSE 8000

# Ready = model loaded, store reachable, not draining (503 otherwise, which urlopen raises on).
# start-period: loading torch and the checkpoint takes a few seconds on a small CPU.
HEALTHCHECK --interval=10s --timeout=3s --start-period=60s --retries=3 \
    CMD ["python", "-c", "import os, urllib.request as r; r.urlopen('http://127.0.0.1:%s/health/ready' % os.environ.get('CURVE_PORT', '8000'), timeout=2)"]

# SIGTERM drains (CURVE_SHUTDOWN_GRACE_S, 30 s): give `docker stop` a longer timeout (-t 35).
STOPSIGNAL SIGTERM
ENTRYPOINT ["curve", "serve"]
