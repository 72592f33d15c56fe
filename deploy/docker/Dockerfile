# The omnid-server image deploy/k8s/ runs: Debian 12, the project's own dependency script, a
# Release build, and the server, its plugins and the shipped models at fixed paths. One stage:
# the runtime libraries are the -dev packages' own, so nothing is left out by a hand-kept list
# (the image is large; a slim runtime stage is future work).
#   docker build -f deploy/docker/Dockerfile -t omnid:latest .
# The shipped models are copied to /models as a default; deploy/k8s/ mounts a repository there.
FROM debian:12
WORKDIR /src
COPY scripts/install-deps.sh scripts/install-deps.sh
RUN bash scripts/install-deps.sh && rm -rf /var/lib/apt/lists/*
COPY . .
RUN cmake -S . -B build -DCMAKE_BUILD_TYPE=Release && cmake --build build -j"$(nproc)" \
 && install -D -t /usr/bin build/bin/omnid-server build/bin/omnid-cli \
 && install -D -t /usr/lib/omnid/plugins build/plugins/*.so \
 && cp -r config/models /models
USER 65532:65532
EXPOSE 50051 50052 9464
ENTRYPOINT ["/usr/bin/omnid-server"]
CMD ["--config", "/etc/omnid/server.yaml"]
