#!/usr/bin/env bash
# Builds the `navrl:latest` image from the release binary, FROM scratch: the binary,
# the libraries `ldd` lists, the dynamic loader, the default config and the worlds.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/.." && pwd)"
tag="${1:-navrl:latest}"
bin="${CARGO_TARGET_DIR:-$root/target}/release/navrl"
[ -x "$bin" ] || (cd "$root" && cargo build --release)
stage="$(mktemp -d)"
trap 'rm -rf "$stage"' EXIT
mkdir -p "$stage/rootfs/usr/local/bin" "$stage/rootfs/work" "$stage/rootfs/etc" "$stage/rootfs/secrets" "$stage/writable/data" "$stage/writable/runs" "$stage/writable/tmp"
cp "$bin" "$stage/rootfs/usr/local/bin/navrl"
for lib in $(ldd "$bin" | awk '/=>/ {print $3} /ld-linux/ {print $1}'); do
  mkdir -p "$stage/rootfs$(dirname "$lib")"
  cp -L "$lib" "$stage/rootfs$lib"
done
cp -r "$root/configs" "$root/worlds" "$stage/rootfs/work/"
cp -r "$here/zenoh" "$stage/rootfs/work/zenoh"
echo "navrl:x:1000:1000::/work:/usr/local/bin/navrl" > "$stage/rootfs/etc/passwd"
echo "navrl:x:1000:" > "$stage/rootfs/etc/group"
cp "$here/Dockerfile" "$stage/"
docker build -q -t "$tag" "$stage"
echo "built $tag"
