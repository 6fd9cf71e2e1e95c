# terrainlog as containers sharing one store volume. From the repository root:
#
#   cp docker/env.example docker/.env        # then set TERRAINLOG_LABEL_TOKEN in it
#   docker compose -f docker/compose.yaml build
#   docker compose -f docker/compose.yaml --profile tools run --rm cli \
#       ingest --profile husky-borealtc /logs     # logs from $TERRAINLOG_LOGS (default docker/logs)
#   docker compose -f docker/compose.yaml up -d  # the labelling UI and the retrain scheduler
#
# Profiles (off unless named with --profile):
#   tools  `cli`: one-off terrainlog commands on the store (ingest, segment, store verify, ...)
#   ray    `ray-head`, `ray-worker`: a Ray cluster for `--engine ray` (ingest, training
#          folds, parameter searches); drivers run in the head:
#            docker compose -f docker/compose.yaml --profile ray up -d --scale ray-worker=4
#            docker compose -f docker/compose.yaml exec ray-head terrainlog ingest \
#                --engine ray --address auto --profile husky-borealtc /logs
#
# The store is the `store` volume unless TERRAINLOG_STORE_URI names an s3:// one:
# docker/compose.s3.yaml adds MinIO and points every service at s3://terrainlog/store.
#
# The labelling UI listens on the compose network (other services reach it as label:8080) and
# is published on the host's loopback only. To let a team label, put an authenticating proxy
# with TLS in front of it (docs/deploy.md, docs/label-ui-security.md): never publish 8080 on
# an open interface.
#
# What was run where: no container engine runs on the machine this was written on. The
# Dockerfile is linted (hadolint) and this file validated (the compose binary's own parser and
# the compose-spec schema) by tests/docker; the label and retrain commands and their
# healthchecks were run outside a container, `--engine ray` on a local Ray instance and
# s3:// stores against moto's S3 server. Nothing here has been built or started.

name: terrainlog

x-terrainlog: &terrainlog
  image: ${TERRAINLOG_IMAGE:-terrainlog:0.1.0}
  build:
    context: ..
    dockerfile: docker/Dockerfile
    target: runtime
  init: true                    # an init as pid 1 reaps the retrain hooks' children
  volumes:
    - store:/store
  environment: &s3-environment
    # Read only by an s3:// store (docker/compose.s3.yaml sets them); empty otherwise.
    AWS_ENDPOINT_URL: ${AWS_ENDPOINT_URL:-}
    AWS_REGION: ${AWS_REGION:-us-east-1}
    AWS_ACCESS_KEY_ID: ${AWS_ACCESS_KEY_ID:-}
    AWS_SECRET_ACCESS_KEY: ${AWS_SECRET_ACCESS_KEY:-}
  security_opt:
    - no-new-privileges:true
  cap_drop:
    - ALL

services:
  label:
    <<: *terrainlog
    # --host 0.0.0.0: the container's own interface, reached only through the compose
    # network and the loopback port below. The UI checks every request's Host and Origin:
    # `label` is its name on the compose network, TERRAINLOG_LABEL_HOST the name a proxy's
    # users address it by (docs/label-ui-security.md).
    command:
      - label
      - --store
      - ${TERRAINLOG_STORE_URI:-/store}
      - --segments
      - ${TERRAINLOG_LABEL_SEGMENTS:-window}
      - --host
      - 0.0.0.0
      - --port
      - "8080"
      - --allow-host
      - label
      - --allow-host
      - ${TERRAINLOG_LABEL_HOST:-localhost}
    environment:
      <<: *s3-environment
      # The token browsers must send (`terrainlog label` reads it from here, so it is not on
      # the command line); the healthcheck sends it too. A fixed token lets open pages
      # reconnect after a restart.
      TERRAINLOG_LABEL_TOKEN: ${TERRAINLOG_LABEL_TOKEN:?set TERRAINLOG_LABEL_TOKEN in docker/.env (see docs/deploy.md)}
      TERRAINLOG_AUTHOR: ${TERRAINLOG_AUTHOR:-}
    expose:
      - "8080"
    ports:
      - "127.0.0.1:8080:8080"
    healthcheck:
      # GET / with the token: 200 and the page is healthy; a refused connection, a 403 (a
      # token or Host the UI refuses) or any other answer is not.
      test: ["CMD", "terrainlog-healthcheck", "label", "--port", "8080"]
      interval: 30s
      timeout: 15s
      retries: 3
      start_period: 2m
      start_interval: 5s
    stop_grace_period: 30s
    restart: unless-stopped

  retrain:
    <<: *terrainlog
    # A retrain every TERRAINLOG_RETRAIN_EVERY (default 1h) until SIGTERM (docs/retraining.md);
    # --wait: a retrain started by hand (cli) holding the store's retrain lock is waited for.
    command:
      - retrain
      - --store
      - ${TERRAINLOG_STORE_URI:-/store}
      - --config
      - /config/retrain.yaml
      - --every
      - ${TERRAINLOG_RETRAIN_EVERY:-1h}
      - --wait
      - "600"
    volumes:
      - store:/store
      - ./config:/config:ro
    healthcheck:
      # The loop runs, its config loads and the loop's store (the volume, or the bucket that
      # TERRAINLOG_STORE_URI names) is a store. (Without a store the service stops at start,
      # as `label` does: ingest first, with `cli`.)
      test: ["CMD", "terrainlog-healthcheck", "retrain", "--config", "/config/retrain.yaml", "--store", "${TERRAINLOG_STORE_URI:-/store}"]
      interval: 1m
      timeout: 30s
      retries: 3
      start_period: 1m
      start_interval: 5s
    stop_grace_period: 1m
    restart: unless-stopped

  cli:
    <<: *terrainlog
    profiles: [tools]
    # One-off commands: `docker compose -f docker/compose.yaml --profile tools run --rm cli
    # ARGS...`. Logs to ingest are mounted read-only at /logs.
    command: ["store", "verify", "--store", "${TERRAINLOG_STORE_URI:-/store}"]
    volumes:
      - store:/store
      - ./config:/config:ro
      - ${TERRAINLOG_LOGS:-./logs}:/logs:ro
    healthcheck:
      disable: true             # a command that runs and exits: nothing to probe
    restart: "no"

  # ---- Ray: `--engine ray` runs a command's tasks on these (profile ray) -------------------
  # Tasks read the robot logs (mounted at /logs on every node, as in cli) and return what they
  # made to the driver, which alone writes to the store (docs/scaling.md).

  ray-head:
    image: ${TERRAINLOG_RAY_IMAGE:-terrainlog-ray:0.1.0}
    build:
      context: ..
      dockerfile: docker/Dockerfile
      target: ray
    profiles: [ray]
    init: true
    command: ["start", "--head", "--block", "--port=6379", "--dashboard-host=0.0.0.0", "--disable-usage-stats"]
    shm_size: 2gb               # Ray's object store lives in /dev/shm
    volumes:
      - store:/store
      - ./config:/config:ro
      - ${TERRAINLOG_LOGS:-./logs}:/logs:ro
    environment: *s3-environment
    expose:
      - "6379"
      - "8265"
    healthcheck:
      test: ["CMD", "terrainlog-healthcheck", "url", "http://127.0.0.1:8265/api/gcs_healthz", "--expect", "success"]
      interval: 30s
      timeout: 15s
      retries: 3
      start_period: 1m
    restart: unless-stopped

  ray-worker:
    image: ${TERRAINLOG_RAY_IMAGE:-terrainlog-ray:0.1.0}
    profiles: [ray]
    init: true
    command: ["start", "--address=ray-head:6379", "--block", "--disable-usage-stats"]
    shm_size: 2gb
    volumes:
      - store:/store
      - ${TERRAINLOG_LOGS:-./logs}:/logs:ro
    environment: *s3-environment
    depends_on:
      ray-head:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "terrainlog-healthcheck", "url", "http://127.0.0.1:52365/api/local_raylet_healthz", "--expect", "success"]
      interval: 30s
      timeout: 15s
      retries: 3
      start_period: 1m
    restart: unless-stopped

volumes:
  store:                        # the one store every terrainlog service reads and writes
