# export UBO_TOKEN=ubo_$(head -c 32 /dev/urandom | basenc --base64url | tr -d '=')
# docker compose -f docker/compose.yaml up --build
#
# The ubo server with its SQLite database on a named volume, and one grasp-sim client that runs
# a 3-D UBO study on the mug against it once the server reports healthy. The server listens on
# 0.0.0.0 inside its container, so it needs an API token: UBO_TOKEN (made as above) is stored
# as the server's admin token at start (UBO_BOOTSTRAP_TOKEN) and sent by the simulator. Use the
# same token for curl (`-H "Authorization: Bearer $UBO_TOKEN"`) and make narrower ones with
# `docker compose exec server ubo token create --scope read`.
services:
  server:
    build:
      context: ..
      dockerfile: docker/Dockerfile
      target: server
    environment:
      UBO_BOOTSTRAP_TOKEN: ${UBO_TOKEN:?export UBO_TOKEN first (see the top of this file)}
    ports:
      - "127.0.0.1:8080:8080"
    volumes:
      - ubo-data:/data
    restart: unless-stopped

  simulator:
    build:
      context: ..
      dockerfile: docker/Dockerfile
      target: simulator
    depends_on:
      server:
        condition: service_healthy
    environment:
      UBO_TOKEN: ${UBO_TOKEN}
    command:
      - optimize
      - --server
      - http://server:8080
      - --object
      - mug
      - --strategy
      - ubo
      - --dims
      - "3"
    volumes:
      - sim-out:/data

volumes:
  ubo-data:
  sim-out:
