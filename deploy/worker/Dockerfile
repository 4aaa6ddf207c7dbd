# syntax=docker/dockerfile:1
# The worker image: `bakefarm-worker run` (C++, Embree), which leases jobs from the scheduler
# at BAKEFARM_SERVER with the token in BAKEFARM_WORKER_TOKEN. Built from the repository root:
#   docker build -f deploy/worker/Dockerfile -t bakefarm/worker:0.1.0 .
# The build stage has the compilers and -dev packages; the runtime stage only the shared
# libraries the binary links (readelf -d: Embree 3, OpenImageIO 2.4, TBB, tinygltf,
# tinyobjloader, libcurl, OpenSSL) and curl for the health check.
# tests/deploy/test_images.py lints this file (hadolint) and checks the rules of docs/deploy.md.

FROM debian:bookworm-20241223-slim AS build
# GTest: the CMake project declares its tests; only the worker target is built here
RUN apt-get update \
 && apt-get install -y --no-install-recommends build-essential cmake ninja-build pkg-config \
      libembree-dev libopenimageio-dev libopenexr-dev libglm-dev libtbb-dev libtinygltf-dev \
      libtinyobjloader-dev nlohmann-json3-dev libcurl4-openssl-dev libssl-dev libgtest-dev libstb-dev \
 && rm -rf /var/lib/apt/lists/*
COPY baker-worker/ /src/baker-worker/
COPY engine/ /src/engine/
RUN cmake -S /src/baker-worker -B /build -G Ninja -DCMAKE_BUILD_TYPE=Release \
 && cmake --build /build --target bakefarm-worker \
 && strip /build/bakefarm-worker

FROM debian:bookworm-20241223-slim AS runtime
RUN apt-get update \
 && apt-get install -y --no-install-recommends libembree3-3 libopenimageio2.4 libtbb12 libtinygltf2d \
      libtinyobjloader2rc10 libcurl4 libssl3 ca-certificates curl \
 && rm -rf /var/lib/apt/lists/* \
 && groupadd --system --gid 10001 bakefarm \
 && useradd --system --uid 10001 --gid bakefarm --home-dir /var/cache/bakefarm-worker --create-home bakefarm
COPY --from=build /build/bakefarm-worker /usr/local/bin/bakefarm-worker
COPY deploy/worker/entrypoint.sh /usr/local/bin/bakefarm-worker-entrypoint
USER 10001:10001
# blobs, zone layouts and the result spool (results spooled before a restart are uploaded first)
VOLUME ["/var/cache/bakefarm-worker"]
# The worker listens on nothing: healthy = the scheduler it leases from answers its health
# endpoint from this container. A worker that dies exits the container (restart policy).
HEALTHCHECK --interval=30s --timeout=5s --start-period=10s --retries=3 \
  CMD ["sh", "-c", "curl -fsS -o /dev/null --max-time 4 \"$BAKEFARM_SERVER/api/v1/health\""]
ENTRYPOINT ["/usr/local/bin/bakefarm-worker-entrypoint"]
