# syntax=docker/dockerfile:1
# Build from the repository root:  docker build -f docker/Dockerfile -t ubo .
# Targets: `server` (default, the ubo server) and `simulator` (the grasp-sim client).

FROM rust:1.95-bookworm AS build
RUN apt-get update \
 && apt-get install -y --no-install-recommends libclang-dev pkg-config libfontconfig1-dev \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
RUN cargo build --release --locked -p ubo -p grasp-sim

FROM debian:bookworm-slim AS runtime-base
RUN apt-get update \
 && apt-get install -y --no-install-recommends ca-certificates curl \
 && rm -rf /var/lib/apt/lists/* \
 && useradd --system --uid 10001 --user-group --home-dir /data --no-create-home ubo \
 && mkdir -p /data && chown ubo:ubo /data

FROM runtime-base AS simulator
RUN apt-get update \
 && apt-get install -y --no-install-recommends libfontconfig1 fonts-dejavu-core \
 && rm -rf /var/lib/apt/lists/*
COPY --from=build /src/target/release/grasp-sim /usr/local/bin/grasp-sim
USER ubo
WORKDIR /data
ENTRYPOINT ["grasp-sim"]

FROM runtime-base AS server
COPY --from=build /src/target/release/ubo /usr/local/bin/ubo
USER ubo
VOLUME ["/data"]
ENV UBO_DB=/data/ubo.db \
    UBO_ADDR=0.0.0.0:8080
EXPOSE 8080
# The probe goes to the port UBO_ADDR names, by a loopback name (which the Host check always
# accepts, whatever --allowed-host says).
HEALTHCHECK --interval=10s --timeout=3s --start-period=5s --retries=3 \
  CMD curl -fsS "http://127.0.0.1:${UBO_ADDR##*:}/healthz" || exit 1
ENTRYPOINT ["ubo"]
CMD ["serve"]
