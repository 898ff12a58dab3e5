# accelpos-server container image (deploy/README.md).
#   podman build --format docker -f deploy/Dockerfile -t accelpos:latest .     (context: repo root)
# Two stages: `builder` installs the `build` profile of scripts/setup and compiles the server and
# the CLI (portable: no -march=native; no tests, no benchmarks); the runtime stage
# installs only the `runtime` profile and copies the two stripped binaries.
#
# BASE: any Debian 12 image. With a registry the default works; CI (no registry) imports one
# made by debootstrap and passes --build-arg BASE=localhost/debian:bookworm.
ARG BASE=debian:bookworm

FROM ${BASE} AS builder
COPY scripts/setup /src/scripts/setup
RUN /src/scripts/setup --profile build && rm -rf /var/lib/apt/lists/*
# JOBS: parallel compile jobs (empty: nproc). BUILD_TYPE: RelWithDebInfo is scripts/build's
# (and CI's unit tier's) portable -O2 build, so a ccache shared with that build (below) turns
# the image's compile into cache hits; the debug info is stripped. Release works as well.
ARG JOBS=
ARG BUILD_TYPE=RelWithDebInfo
# BUILD_LOCALE_ENV: "LANG=... LC_ALL=..." of the host whose ccache is mounted (ccache hashes
# these variables); empty: none set.
ARG BUILD_LOCALE_ENV=
# ccache: /ccache is empty unless the build mounts a cache there (`podman build -v
# HOST_DIR:/ccache`; CI mounts the host's own cache). The layout /src + /src/build and the base
# dir make the compile commands the same as a host build in CHECKOUT/build, so they hit when
# the host has the same compiler and headers. The objects go with the RUN step that made them
# (rm -rf /src/build): the layer keeps only /out.
ENV CCACHE_DIR=/ccache CCACHE_BASEDIR=/src CCACHE_NOHASHDIR=1
# Only what the two binaries are built from: edits to tests/, docs/ or deploy/ keep this
# stage's layers cached.
COPY CMakeLists.txt CMakePresets.json /src/
COPY cmake /src/cmake
COPY core /src/core
COPY proto /src/proto
COPY storage /src/storage
COPY server /src/server
COPY client /src/client
RUN mkdir -p "$CCACHE_DIR" \
 && cmake -S /src -B /src/build -G Ninja -DCMAKE_BUILD_TYPE="$BUILD_TYPE" \
      -DACCELPOS_BUILD_TESTS=OFF -DACCELPOS_BUILD_BENCHMARKS=OFF -DACCELPOS_BUILD_FUZZERS=OFF \
      -DACCELPOS_BUILD_SERVICE=ON -DCMAKE_CXX_COMPILER_LAUNCHER=ccache >/dev/null \
 && export CCACHE_STATSLOG=/tmp/ccache-stats.log \
 && env $BUILD_LOCALE_ENV cmake --build /src/build -j "${JOBS:-$(nproc)}" \
      --target accelpos-server accelpos \
 && mkdir -p /out \
 && strip --strip-unneeded -o /out/accelpos-server /src/build/server/accelpos-server \
 && strip --strip-unneeded -o /out/accelpos /src/build/client/accelpos \
 && { ccache --show-log-stats | grep -E '^ *(Hits|Misses):' || true; } \
 && rm -rf /src/build

FROM ${BASE}
COPY scripts/setup /tmp/setup
RUN /tmp/setup --profile runtime && rm -rf /var/lib/apt/lists/* /var/cache/apt/archives/*.deb \
      /tmp/setup
# A fixed, non-root uid (Kubernetes' runAsUser/fsGroup in deploy/k8s use the same number).
RUN groupadd --system --gid 10001 accelpos \
 && useradd --system --uid 10001 --gid accelpos --home-dir /var/lib/accelpos --no-create-home \
      --shell /usr/sbin/nologin accelpos \
 && mkdir -p /var/lib/accelpos /etc/accelpos/tls \
 && chown accelpos:accelpos /var/lib/accelpos && chmod 0750 /var/lib/accelpos
COPY --from=builder /out/accelpos-server /out/accelpos /usr/local/bin/

# service.md: every flag has an ACCELPOS_* variable. The server refuses a non-loopback listener
# without TLS and tokens: set ACCELPOS_TLS_CERT/ACCELPOS_TLS_KEY (and ACCELPOS_TLS_CLIENT_CA for
# client certificates) to files mounted under /etc/accelpos/tls, or pass --insecure, or override
# ACCELPOS_LISTEN with a loopback address (host network). ACCELPOS_SERVER is the CLI's target,
# used by the health check inside the container.
ENV ACCELPOS_LISTEN=0.0.0.0:50061 \
    ACCELPOS_DB=/var/lib/accelpos/accelpos.sqlite \
    ACCELPOS_METRICS=127.0.0.1:9461 \
    ACCELPOS_SERVER=127.0.0.1:50061
VOLUME ["/var/lib/accelpos"]
WORKDIR /var/lib/accelpos
USER 10001:10001
EXPOSE 50061
# `accelpos health` exits 0 SERVING, 1 NOT_SERVING, 3 unreachable, 4 refused; a health check
# knows only 0 healthy and 1 unhealthy.
HEALTHCHECK --interval=15s --timeout=5s --start-period=20s --retries=3 \
  CMD ["/bin/sh", "-c", "accelpos health --timeout 3 || exit 1"]
# SIGTERM drains (--drain-deadline, default 10 s): give the stop at least that (podman/docker
# stop -t 20, Kubernetes terminationGracePeriodSeconds 30).
STOPSIGNAL SIGTERM
ENTRYPOINT ["/usr/local/bin/accelpos-server"]
CMD []
