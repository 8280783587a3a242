#!/usr/bin/env bash
# Brings the docker-compose cluster up (replay server as router, learner, N workers in
# their own containers on a compose network), lets it train for a while, SIGKILLs one
# worker, stops the rest with SIGTERM and checks what each role reports:
# - the learner updated and wrote train.csv;
# - every cleanly stopped worker received weights (policy_version > 0);
# - the replay server stored transitions with no duplicates;
# - the replay server saw the killed worker leave (liveliness).
# Usage: deploy/compose-smoke.sh [seconds] [workers]
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
secs="${1:-90}"
workers="${2:-2}"
project="navrl-smoke-$$"
work="$(mktemp -d)"
cp "$here/docker-compose.yml" "$work/"
compose() { docker-compose -p "$project" -f "$work/docker-compose.yml" "$@"; }
cleanup() {
  compose down -t 5 >/dev/null 2>&1 || true
  rm -rf "$work" 2>/dev/null || true
}
trap cleanup EXIT

"$here/build-image.sh" >/dev/null
echo "compose: up with $workers workers for ${secs}s (project $project)"
compose up -d --scale worker="$workers"
sleep "$secs"

victim="$(compose ps -q worker | sed -n 1p)"   # sed reads it all: no SIGPIPE under pipefail
echo "compose: SIGKILL worker ${victim:0:12}"
docker kill -s KILL "$victim" >/dev/null
sleep 5
compose stop -t 30 worker
compose stop -t 30 learner
compose stop -t 30 replay
compose logs --no-color > "$work/logs.txt" 2>&1 || true

fail() { echo "compose smoke FAILED: $*"; tail -40 "$work/logs.txt"; exit 1; }
# Each role prints one JSON summary line when it stops (keys in sorted order).
json() { grep -o "{.*\"role\":\"$1\".*}" "$work/logs.txt" || true; }

learner="$(json learner | tail -1)"
replay="$(json replay | tail -1)"
[ -n "$learner" ] || fail "the learner printed no summary"
[ -n "$replay" ] || fail "the replay server printed no summary"
updates="$(python3 -c 'import json,sys; print(json.loads(sys.argv[1])["updates"])' "$learner")"
[ "$updates" -gt 0 ] || fail "the learner made no update"
[ "$(wc -l < "$work/runs-compose/compose/train.csv")" -gt 1 ] || fail "train.csv has no rows"
python3 - "$replay" <<'EOF' || fail "replay summary"
import json, sys
r = json.loads(sys.argv[1])
assert r["inserted"] > 0, "nothing stored"
assert r["duplicates"] == 0, f"{r['duplicates']} duplicates"
print(f"replay: {r['inserted']} stored from {len(r['origins'])} origins, 0 duplicates, {r['gaps']} gaps")
EOF
clean=0
while read -r w; do
  v="$(python3 -c 'import json,sys; print(json.loads(sys.argv[1])["policy_version"])' "$w")"
  [ "$v" -gt 0 ] || fail "a worker never received weights: $w"
  clean=$((clean + 1))
done < <(json worker)
[ "$clean" -eq $((workers - 1)) ] || fail "$clean clean worker summaries, expected $((workers - 1))"
grep -q "replay: worker .* left" "$work/logs.txt" || fail "the replay server did not log the killed worker leaving"
echo "compose smoke passed: learner $updates updates, $clean workers with weights, killed worker seen leaving"
