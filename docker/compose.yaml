# docker compose -f docker/compose.yaml up --build
# The ubo server with its SQLite database on a named volume, and one grasp-sim client that runs
# a 3-D UBO study on the mug against it once the server reports healthy.
services:
  server:
    build:
      context: ..
      dockerfile: docker/Dockerfile
      target: server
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
