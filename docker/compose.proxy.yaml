# The labelling UI behind an authenticating proxy (Caddy: TLS and HTTP basic auth), for a
# team labelling from their browsers. Layered on docker/compose.yaml:
#
#   docker compose -f docker/compose.yaml -f docker/compose.proxy.yaml up -d
#
# The proxy decides who gets in, so the UI runs without its token (--no-token) and is no
# longer published on the host at all: the only way in is https://$TERRAINLOG_LABEL_HOST
# through the proxy, which passes the browsers' Host and Origin on unchanged (the UI accepts
# that name through --allow-host). Set in docker/.env:
#   TERRAINLOG_LABEL_HOST  the public name (its DNS must point at this host for Caddy's
#                          automatic certificates; see docs/deploy.md for other setups)
#   LABEL_PROXY_USER       the sign-in name
#   LABEL_PROXY_HASH       its password hash: `docker run --rm caddy:2.10 caddy hash-password`,
#                          in single quotes in docker/.env (a bcrypt hash holds `$`)
# docker/compose.yaml still asks for TERRAINLOG_LABEL_TOKEN; the UI here does not use it.
# Not run here (no container engine): validated with compose's loader by tests/docker.

services:
  label:
    command:
      - label
      - --store
      - ${TERRAINLOG_STORE_URI:-/store}     # as compose.yaml: the bucket with compose.s3.yaml
      - --segments
      - ${TERRAINLOG_LABEL_SEGMENTS:-window}
      - --host
      - 0.0.0.0
      - --port
      - "8080"
      - --no-token
      - --allow-host
      - ${TERRAINLOG_LABEL_HOST:?set TERRAINLOG_LABEL_HOST in docker/.env to the proxy's public name}
    environment:
      TERRAINLOG_LABEL_TOKEN: ""
    ports: !reset []

  proxy:
    image: ${CADDY_IMAGE:-caddy:2.10}
    ports:
      - "80:80"
      - "443:443"
    environment:
      TERRAINLOG_LABEL_HOST: ${TERRAINLOG_LABEL_HOST:?set TERRAINLOG_LABEL_HOST in docker/.env}
      LABEL_PROXY_USER: ${LABEL_PROXY_USER:?set LABEL_PROXY_USER in docker/.env}
      LABEL_PROXY_HASH: ${LABEL_PROXY_HASH:?set LABEL_PROXY_HASH in docker/.env (caddy hash-password)}
    volumes:
      - ./Caddyfile:/etc/caddy/Caddyfile:ro
      - caddy-data:/data
    depends_on:
      label:
        condition: service_healthy
    healthcheck:
      # Caddy's admin API answers on loopback inside the container once it has loaded its config.
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:2019/config/"]
      interval: 30s
      timeout: 10s
      retries: 3
      start_period: 30s
    restart: unless-stopped

volumes:
  caddy-data:                   # Caddy's certificates and keys
