#!/usr/bin/env bash
# Soak the network tests: run `pytest -q tests/network` again and again on one commit,
# LANES runs side by side, and stop at the first run that fails. This is the proof a
# fixed intermittent network test asks for ("N consecutive passing runs"), under the load
# that shows such defects: every one found so far failed only with a second run beside
# the first (load 4-6 on 2 cores), never on an idle machine.
#
# Each lane is its own clone of the commit under $OUT (own .venv, TMPDIR, Docker images
# and certificates: the compose tests build and run from the checkout), so lanes share
# nothing but the Docker engine, which scripts/ci_setup.sh starts when none answers and
# scripts/ci_teardown.sh stops at the end (only that one).
#
# Progress: a line per run on stdout and in $OUT/soak.log; $OUT/soak.json (written
# atomically) holds the commit, the tests and every run (lane, seconds, load, pytest's summary).
# Interrupted, it resumes: run again on the same commit and it goes on counting; on
# another commit, or after a failure, it starts over; the runs an interrupt cuts short
# do not count. Every run's log is kept as $OUT/runN.log.
#
# Usage (root for the docker and netns tests, no stdin):
#   scripts/soak_network.sh [RUNS]          RUNS consecutive passes wanted (default 20)
# Environment: LANES (default 2), OUT (default out/soak), COMMIT (default HEAD),
#              TESTS (default tests/network: what each run gives pytest, split on spaces).
set -euo pipefail
exec </dev/null
cd "$(dirname "$0")/.."
ROOT=$PWD
RUNS=${1:-20}
LANES=${LANES:-2}
OUT=$(realpath -m "${OUT:-out/soak}")
TESTS=${TESTS:-tests/network}
for v in RUNS LANES; do
    [[ ${!v} =~ ^[1-9][0-9]*$ ]] || { echo "soak_network: $v must be a positive integer, not '${!v}'" >&2; exit 2; }
done
want=${COMMIT:-HEAD}
COMMIT=$(git rev-parse --verify -q "$want^{commit}") || {
    echo "soak_network: COMMIT '$want' is not a commit of $ROOT" >&2; exit 2; }
mkdir -p "$OUT"
LOG=$OUT/soak.log
STATE=$OUT/soak.json
say() { echo "$(date -u +%FT%TZ) $*" | tee -a "$LOG"; }

# soak.json, read and written in one place, atomically (temp file + rename), the lanes
# taking turns. `state begin` keeps the runs so far when they ran the same tests on this
# commit and none failed, else starts a new record; `state add LANE RC SECONDS LOAD
# SUMMARY` appends a run; `state count`. Each prints the runs recorded, and begin whether
# it kept them, started a record or started over ("<n> kept|new|over").
state() {
    flock "$OUT/.lock" python3 - "$STATE" "$COMMIT" "$TESTS" "$@" <<'EOF'
import json, os, sys
path, commit, tests, op, *args = sys.argv[1:]
try:
    with open(path) as f:
        doc = json.load(f)
    how = "over"
except FileNotFoundError:
    doc, how = None, "new"
except ValueError:  # cut short or not JSON: begin starts over, the others fail
    if op != "begin":
        raise
    doc, how = None, "over"
if op == "begin":
    if doc is not None and [doc.get("commit"), doc.get("tests")] == [commit, tests] and all(
        r["rc"] == 0 for r in doc["runs"]
    ):
        how = "kept"
    else:
        doc = {"commit": commit, "tests": tests, "runs": []}
elif op == "add":
    lane, rc, secs, load, summary = args
    doc["runs"].append({"lane": int(lane), "rc": int(rc), "seconds": int(secs),
                        "load": load, "summary": summary})
if op != "count":
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(doc, f, indent=1)
    os.replace(tmp, path)
if op == "begin":
    print(len(doc["runs"]), how)
else:
    print(len(doc["runs"]))
EOF
}
began=$(state begin)
read -r n how <<<"$began"
[ "$how" != over ] || say "starting over (other tests or commit, or a failure)"

teardown=:
if [ "$(id -u)" -eq 0 ]; then
    # its own state, never an inherited one: ci_teardown stops the engine its state names
    export SAFENAV_CI_STATE=$OUT/ci-state
    scripts/ci_setup.sh >> "$LOG" 2>&1 || say "ci_setup failed: the docker tests will skip"
    teardown='scripts/ci_teardown.sh >> "$LOG" 2>&1 || true'
else
    say "not root: the docker and netns tests will skip"
fi
trap 'eval "$teardown"' EXIT

for lane in $(seq 1 "$LANES"); do
    dir=$OUT/lane$lane
    if [ "$(git -C "$dir" rev-parse HEAD 2>/dev/null || true)" != "$COMMIT" ]; then
        rm -rf "$dir"
        git clone -q "$ROOT" "$dir"
        git -C "$dir" checkout -q --detach "$COMMIT"
    fi
    say "lane $lane: $dir at ${COMMIT:0:12}, installing"
    make -C "$dir" venv >> "$LOG" 2>&1
done

say "soak of ${COMMIT:0:12}: $n of $RUNS passes already; $LANES lane(s)"
one() {  # lane run
    local dir=$OUT/lane$1 s rc summary load
    mkdir -p "$dir/tmp"
    s=$SECONDS
    set +e
    (cd "$dir" && TMPDIR=$dir/tmp .venv/bin/python -m pytest -q $TESTS) > "$OUT/run$2.log" 2>&1
    rc=$?
    set -e
    [ ! -e "$OUT/.stopping" ] || return 0  # cut short: neither a pass nor a failure
    summary=$(grep -E ' in [0-9.]+s' "$OUT/run$2.log" | tail -1 | tr -d '=' | xargs || true)
    load=$(cut -d' ' -f1-3 /proc/loadavg)
    state add "$1" "$rc" "$((SECONDS - s))" "$load" "$summary" >/dev/null
    say "run $2 (lane $1): rc=$rc, $((SECONDS - s)) s, load $load: $summary"
    return "$rc"
}
# Each lane is its own process group with SIGINT as pytest expects it (a background job of
# a script without job control ignores SIGINT): Ctrl-C or SIGTERM reaches every lane's
# pytest as Ctrl-C, so its fixtures stop what the tests started; the cut runs do not count.
set -m
rm -f "$OUT/.stopping"
pids=()
stop_lanes() {
    touch "$OUT/.stopping"
    say "interrupted: stopping the lanes; the cut runs do not count"
    for p in "${pids[@]}"; do kill -INT -- "-$p" 2>/dev/null || true; done
    wait || true
    rm -f "$OUT/.stopping"
    exit 130
}
trap stop_lanes INT TERM
failed=0
while [ "$n" -lt "$RUNS" ] && [ "$failed" -eq 0 ]; do
    pids=()
    for lane in $(seq 1 "$LANES"); do
        [ $((n + lane)) -le "$RUNS" ] || break
        one "$lane" $((n + lane)) & pids+=($!)
    done
    for p in "${pids[@]}"; do wait "$p" || failed=1; done
    n=$(state count)
done
if [ "$failed" -ne 0 ]; then
    say "FAILED: see the run*.log with rc != 0 in $STATE"
    exit 1
fi
say "PASSED: $n consecutive runs of pytest -q $TESTS on ${COMMIT:0:12}"
