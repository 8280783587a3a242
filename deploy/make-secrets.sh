#!/usr/bin/env bash
# Makes what a secure cluster needs, in DIR (default deploy/secrets):
# - certs/ca.pem, certs/router.pem, certs/router-key.pem: a CA and the router's TLS
#   certificate (names: replay, localhost, 127.0.0.1; add yours with ROUTER_NAMES);
# - credentials.txt: the router's user:password dictionary, random passwords, one user
#   per role of deploy/zenoh/acl.json5 (w1 w2 w3 learner robot monitor);
# - <user>.env: NAVRL_ZENOH_USER / NAVRL_ZENOH_PASSWORD for each role;
# - weights.key (the learner's signing key, 0600) and weights.key.pub.
# Files are owned by uid 1000, the image's user, when run as root.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
out="${1:-$here/secrets}"
names="${ROUTER_NAMES:-DNS:replay,DNS:localhost,IP:127.0.0.1}"
navrl="${NAVRL:-${CARGO_TARGET_DIR:-$here/../target}/release/navrl}"
mkdir -p "$out/certs"
cd "$out"
umask 077
openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -days 365 \
  -subj "/CN=navrl-ca" -keyout certs/ca-key.pem -out certs/ca.pem 2>/dev/null
openssl req -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes \
  -subj "/CN=replay" -keyout certs/router-key.pem -out certs/router.csr 2>/dev/null
printf "subjectAltName=%s\nbasicConstraints=CA:FALSE\nextendedKeyUsage=serverAuth\n" "$names" > certs/ext.cnf
openssl x509 -req -in certs/router.csr -CA certs/ca.pem -CAkey certs/ca-key.pem -CAcreateserial \
  -days 365 -extfile certs/ext.cnf -out certs/router.pem 2>/dev/null
rm -f certs/router.csr certs/ext.cnf certs/ca.srl
: > credentials.txt
for u in w1 w2 w3 learner robot monitor; do
  p="$(head -c 18 /dev/urandom | base64 | tr -d '/+=')"
  echo "$u:$p" >> credentials.txt
  printf "NAVRL_ZENOH_USER=%s\nNAVRL_ZENOH_PASSWORD=%s\n" "$u" "$p" > "$u.env"
done
[ -e weights.key ] || "$navrl" keygen weights.key >/dev/null
chmod 0644 certs/ca.pem certs/router.pem weights.key.pub
[ "$(id -u)" = 0 ] && chown -R 1000:1000 "$out"
echo "secrets in $out"
