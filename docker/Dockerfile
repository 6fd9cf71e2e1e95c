# syntax=docker/dockerfile:1
# terrainlog on CPU: the labelling UI, the retrain scheduler and every other command.
#
#   docker build -f docker/Dockerfile -t terrainlog .              (from the repository root)
#   docker build -f docker/Dockerfile --target ray -t terrainlog-ray .   (adds Ray)
#
# The build context is the repository; docker/Dockerfile.dockerignore (BuildKit reads the
# ignore file named after the Dockerfile) lets in only what the install needs. No secret is
# baked in: the label token and the MinIO credentials come from the environment at run time.
# See docs/deploy.md.

ARG PYTHON_IMAGE=python:3.11-slim-bookworm

# ---- build: the project and its runtime extras in a virtual environment -------------------
FROM ${PYTHON_IMAGE} AS build
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PYTHONDONTWRITEBYTECODE=1
# torch 2.13.0 (the project's pin) from the CPU wheel index: PyPI's Linux torch pulls several
# GB of CUDA libraries. Installed first, so the project's `torch==2.13.0` is already met by
# the CPU build and pip never fetches the CUDA one.
RUN python -m venv /opt/terrainlog \
    && /opt/terrainlog/bin/pip install --no-cache-dir \
        --index-url https://download.pytorch.org/whl/cpu torch==2.13.0
WORKDIR /src
COPY pyproject.toml README.md ./
COPY schemas ./schemas
COPY terrainlog ./terrainlog
# The extras a deployment uses: query (duckdb, polars) and s3 (boto3, for s3:// stores on S3
# or MinIO); torch is a dependency (the pin above). `dev` (test tools, Playwright) stays out.
RUN /opt/terrainlog/bin/pip install --no-cache-dir ".[query,s3]" \
    && /opt/terrainlog/bin/pip check

# ---- build-ray: the same environment with the ray extra (`--engine ray`, Ray Tune) --------
FROM build AS build-ray
RUN /opt/terrainlog/bin/pip install --no-cache-dir ".[query,s3,ray]" \
    && /opt/terrainlog/bin/pip check

# ---- base: a non-root user with the store as a volume (each target adds its environment) --
FROM ${PYTHON_IMAGE} AS base
# uid and gid 10001: numeric in USER below, so the host can tell who owns the store's files.
RUN groupadd --system --gid 10001 terrainlog \
    && useradd --system --uid 10001 --gid terrainlog --create-home \
        --home-dir /home/terrainlog --shell /usr/sbin/nologin terrainlog \
    && mkdir /store /config \
    && chown terrainlog:terrainlog /store
COPY --chmod=0755 docker/healthcheck.py /usr/local/bin/terrainlog-healthcheck
# An s3:// store keeps its downloaded objects and columnar caches under XDG_CACHE_HOME.
ENV PATH=/opt/terrainlog/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    TERRAINLOG_STORE=/store \
    XDG_CACHE_HOME=/home/terrainlog/.cache \
    NUMBA_CACHE_DIR=/home/terrainlog/.cache/numba
WORKDIR /home/terrainlog

# ---- ray: a Ray head or worker whose tasks import terrainlog ------------------------------
# `ray start` as the entrypoint (compose's ray-head and ray-worker); drivers run in it too:
# `docker compose exec ray-head terrainlog ingest --engine ray --address auto ...`.
FROM base AS ray
COPY --from=build-ray /opt/terrainlog /opt/terrainlog
USER 10001:10001
VOLUME ["/store"]
ENTRYPOINT ["ray"]
CMD ["--help"]

# ---- runtime (the default target) --------------------------------------------------------
FROM base AS runtime
COPY --from=build /opt/terrainlog /opt/terrainlog
USER 10001:10001
VOLUME ["/store"]
EXPOSE 8080
ENTRYPOINT ["terrainlog"]
CMD ["--help"]
