#!/usr/bin/env bash
# Brings the secure docker-compose cluster up (the replay server as the TLS router
# with user/password and access control, the learner, three workers with their own
# credentials, every container as uid 1000), lets it train, probes the router's access
# control from a container on the compose network (`navrl chaos acl`: what a worker's
# credentials must not do, and what they must), SIGKILLs one worker, stops the rest
# with SIGTERM and checks what each role reports:
# - the learner updated and wrote train.csv;
# - every cleanly stopped worker received (signed) weights;
# - the replay server stored transitions with no duplicates, and saw the killed worker leave;
# - the containers ran as uid 1000.
# Usage: deploy/compose-smoke.sh [seconds]
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
secs="${1:-60}"
project="navrl-smoke-$$"
work="$(mktemp -d)"
cp "$here/docker-compose.yml" "$work/"
compose() { docker-compose -p "$project" -f "$work/docker-compose.yml" "$@"; }
cleanup() {
  compose down -v -t 5 >/dev/null 2>&1 || true
  rm -rf "$work" 2>/dev/null || true
}
trap cleanup EXIT

"$here/build-image.sh" >/dev/null
"$here/make-secrets.sh" "$work/secrets" >/dev/null
echo "compose: up with 3 workers for ${secs}s (project $project)"
compose up -d
sleep "$secs"

pw() { grep "^$1:" "$work/secrets/credentials.txt" | cut -d: -f2; }
echo "compose: probing the router's access control"
docker run --rm --network "${project}_default" -v "$work/secrets:/secrets:ro" -w /secrets navrl:latest \
  chaos acl --connect tls/replay:7447 --zenoh-config /work/zenoh/client.json5 --run default \
  --worker "w1:$(pw w1)" --other "w2:$(pw w2)" --learner "learner:$(pw learner)" > "$work/acl.txt" 2>&1 || true

victim="$(compose ps -q worker3)"
echo "compose: SIGKILL worker3 ${victim:0:12}"
docker kill -s KILL "$victim" >/dev/null
sleep 5
compose stop -t 30 worker1 worker2
compose stop -t 30 learner
compose stop -t 30 replay
compose logs --no-color > "$work/logs.txt" 2>&1 || true
docker cp "$(compose ps -q learner):/runs/compose/train.csv" "$work/train.csv" 2>/dev/null || true

fail() { echo "compose smoke FAILED: $*"; tail -40 "$work/logs.txt"; cat "$work/acl.txt"; exit 1; }
# Each role prints one JSON summary line when it stops (keys in sorted order).
json() { grep -o "{.*\"role\":\"$1\".*}" "$work/logs.txt" || true; }

grep -q '"passed":true' "$work/acl.txt" || fail "the access-control probe failed"
learner="$(json learner | tail -1)"
replay="$(json replay | tail -1)"
[ -n "$learner" ] || fail "the learner printed no summary"
[ -n "$replay" ] || fail "the replay server printed no summary"
updates="$(python3 -c 'import json,sys; print(json.loads(sys.argv[1])["updates"])' "$learner")"
[ "$updates" -gt 0 ] || fail "the learner made no update"
[ "$(wc -l < "$work/train.csv" 2>/dev/null || echo 0)" -gt 1 ] || fail "train.csv has no rows"
python3 - "$replay" <<'PY' || fail "replay summary"
import json, sys
r = json.loads(sys.argv[1])
assert r["inserted"] > 0, "nothing stored"
assert r["duplicates"] == 0, f"{r['duplicates']} duplicates"
print(f"replay: {r['inserted']} stored from {len(r['origins'])} origins, 0 duplicates, {r['gaps']} gaps")
PY
clean=0
while read -r w; do
  v="$(python3 -c 'import json,sys; print(json.loads(sys.argv[1])["policy_version"])' "$w")"
  [ "$v" -gt 0 ] || fail "a worker never received weights: $w"
  clean=$((clean + 1))
done < <(json worker)
[ "$clean" -eq 2 ] || fail "$clean clean worker summaries, expected 2"
grep -q "replay: worker w3 left" "$work/logs.txt" || fail "the replay server did not log the killed worker leaving"
for s in replay learner worker1; do
  u="$(docker inspect -f '{{.Config.User}}' "$(compose ps -q $s)")"
  [ "$u" = "1000:1000" ] || fail "$s runs as '$u', not uid 1000"
done
refused="$(python3 -c 'import json,sys; c=json.loads(open(sys.argv[1]).read().strip().splitlines()[-1])["checks"]; print(sum(1 for x in c if not x["expected"]))' "$work/acl.txt")"
echo "compose smoke passed: learner $updates updates, $clean workers with signed weights, killed worker seen leaving, $refused refusals of the access control confirmed, uid 1000"
