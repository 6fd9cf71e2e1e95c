# The store in a bucket: MinIO beside the services, every terrainlog service on
# s3://terrainlog/store instead of the `store` volume. From the repository root:
#
#   cp docker/minio.env.example docker/minio.env   # MinIO's root user and password
#   # in docker/.env: TERRAINLOG_STORE_URI=s3://terrainlog/store,
#   #   AWS_ENDPOINT_URL=http://minio:9000, AWS_ACCESS_KEY_ID and AWS_SECRET_ACCESS_KEY
#   #   (the key terrainlog uses; minio-init makes it a MinIO user with read-write access)
#   docker compose -f docker/compose.yaml -f docker/compose.s3.yaml up -d
#
# Any S3 or S3-compatible server works the same way without this file: set
# TERRAINLOG_STORE_URI, AWS_ENDPOINT_URL (none for AWS itself), AWS_REGION and the key in
# docker/.env (docs/object-storage.md). Not run here: no container engine on this machine.

services:
  minio:
    image: ${MINIO_IMAGE:-minio/minio:RELEASE.2025-04-22T22-12-26Z}
    command: ["server", "/data", "--console-address", ":9001"]
    # MINIO_ROOT_USER and MINIO_ROOT_PASSWORD come from docker/minio.env (never committed).
    env_file:
      - path: ./minio.env
        required: true
    volumes:
      - minio:/data
    expose:
      - "9000"
      - "9001"
    healthcheck:
      test: ["CMD", "mc", "ready", "local"]
      interval: 30s
      timeout: 15s
      retries: 3
      start_period: 30s
    restart: unless-stopped

  minio-init:
    # Once: the bucket, and terrainlog's own key as a read-write user (not the root user).
    image: ${MINIO_IMAGE:-minio/minio:RELEASE.2025-04-22T22-12-26Z}
    env_file:
      - path: ./minio.env
        required: true
    environment:
      TERRAINLOG_KEY: ${AWS_ACCESS_KEY_ID:?set AWS_ACCESS_KEY_ID in docker/.env (docs/object-storage.md)}
      TERRAINLOG_SECRET: ${AWS_SECRET_ACCESS_KEY:?set AWS_SECRET_ACCESS_KEY in docker/.env}
    entrypoint: ["/bin/sh", "-c"]
    command:
      - >-
        mc alias set local http://minio:9000 "$$MINIO_ROOT_USER" "$$MINIO_ROOT_PASSWORD" &&
        mc mb --ignore-existing local/terrainlog &&
        mc admin user add local "$$TERRAINLOG_KEY" "$$TERRAINLOG_SECRET" &&
        (mc admin policy attach local readwrite --user "$$TERRAINLOG_KEY" || true)
    depends_on:
      minio:
        condition: service_healthy
    healthcheck:
      disable: true             # runs once and exits
    restart: "no"

  label:
    depends_on:
      minio-init:
        condition: service_completed_successfully

  retrain:
    depends_on:
      minio-init:
        condition: service_completed_successfully

volumes:
  minio:
