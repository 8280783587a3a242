# navrl image: the `navrl` binary and the shared libraries it links, nothing else.
# No registry is needed: `deploy/build-image.sh` stages the files and builds FROM scratch.
FROM scratch
COPY rootfs/ /
WORKDIR /work
ENV NAVRL_LOG=info,zenoh=warn,zenoh_transport=warn
ENTRYPOINT ["/usr/local/bin/navrl"]
