# export UBO_TOKEN=ubo_$(head -c 32 /dev/urandom | basenc --base64url | tr -d '=')
# docker compose -f docker/compose.yaml up --build
#
# Not built or run on the development machine (it has no docker); the pieces are the ones the
# tests run: PostgreSQL 15, two `ubo serve` replicas on one database, a client.
#
# - postgres: the database (a named volume). The replicas migrate it at start (the migrator
#   holds an advisory lock, so starting together is fine).
# - server-1, server-2: two ubo replicas on that database (UBO_DB=postgres://...). Asks on one
#   study are serialised across them by a PostgreSQL advisory lock; each replica's cached
#   engine catches up when the other changed the study.
# - proxy: nginx on 127.0.0.1:8080 in front of both (round robin; a replica that fails to
#   answer is skipped for 10 s, and a request it could not connect to is retried on the other).
# - simulator: one grasp-sim client running a 3-D UBO study on the mug through the proxy.
#
# The replicas listen on 0.0.0.0 inside their containers, so they need an API token: UBO_TOKEN
# (made as above) is stored as the admin token at start (UBO_BOOTSTRAP_TOKEN, stored once
# however many replicas start) and sent by the simulator. Use the same token for curl
# (`-H "Authorization: Bearer $UBO_TOKEN"`) and make narrower ones with
# `docker compose exec server-1 ubo token create --scope read`.
x-ubo-server: &ubo-server
  build:
    context: ..
    dockerfile: docker/Dockerfile
    target: server
  environment:
    UBO_DB: postgres://ubo:${UBO_PG_PASSWORD:-ubo}@postgres:5432/ubo
    UBO_BOOTSTRAP_TOKEN: ${UBO_TOKEN:?export UBO_TOKEN first (see the top of this file)}
  depends_on:
    postgres:
      condition: service_healthy
  restart: unless-stopped

services:
  postgres:
    image: postgres:15-bookworm
    environment:
      POSTGRES_USER: ubo
      POSTGRES_PASSWORD: ${UBO_PG_PASSWORD:-ubo}
      POSTGRES_DB: ubo
    volumes:
      - pg-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U ubo -d ubo"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

  server-1: *ubo-server
  server-2: *ubo-server

  proxy:
    image: nginx:1.27-alpine
    depends_on:
      server-1:
        condition: service_healthy
      server-2:
        condition: service_healthy
    ports:
      - "127.0.0.1:8080:8080"
    configs:
      - source: nginx
        target: /etc/nginx/conf.d/default.conf
    restart: unless-stopped

  simulator:
    build:
      context: ..
      dockerfile: docker/Dockerfile
      target: simulator
    depends_on:
      proxy:
        condition: service_started
    environment:
      UBO_TOKEN: ${UBO_TOKEN}
    command:
      - optimize
      - --server
      - http://proxy:8080
      - --object
      - mug
      - --strategy
      - ubo
      - --dims
      - "3"
    volumes:
      - sim-out:/data

configs:
  nginx:
    content: |
      upstream ubo {
          server server-1:8080 max_fails=1 fail_timeout=10s;
          server server-2:8080 max_fails=1 fail_timeout=10s;
          keepalive 16;
      }
      server {
          listen 8080;
          client_max_body_size 1m;
          location / {
              proxy_pass http://ubo;
              proxy_http_version 1.1;
              proxy_set_header Connection "";
              # The host the browser named, port included: the server compares a browser's
              # Origin with it (nginx would otherwise send "ubo", and the dashboard's
              # predictions would be refused as cross-origin).
              proxy_set_header Host $http_host;
              # Engine calls may take minutes (the server's own limits stop them).
              proxy_read_timeout 330s;
              # Only a request that never reached a replica is retried on the other: POSTs are
              # not retried after they were sent (a tell is idempotent, an ask only with a
              # client_id; the clients retry those themselves).
              proxy_next_upstream error timeout;
          }
      }

volumes:
  pg-data:
  sim-out:
