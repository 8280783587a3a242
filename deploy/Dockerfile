# navrl image: the `navrl` binary and the shared libraries it links, nothing else.
# No registry is needed: `deploy/build-image.sh` stages the files and builds FROM scratch.
FROM scratch
COPY rootfs/ /
# Writable by the image's user only (named volumes take this ownership).
COPY --chown=1000:1000 writable/ /
WORKDIR /work
ENV NAVRL_LOG=info,zenoh=warn,zenoh_transport=warn,cdr_encoding=error
# Not root: the image's one user owns /data, /runs and /tmp, nothing else.
USER 1000:1000
ENTRYPOINT ["/usr/local/bin/navrl"]
