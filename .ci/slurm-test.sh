#!/usr/bin/env bash
# The SLURM executor against a real SLURM: a single-node cluster on this machine
# (munged, slurmctld, slurmd; a minimal slurm.conf written here, no accounting daemon, no
# cgroups), then
#  1. tests/data/slurm/tiny_pour.calib on `--executor slurm`, the driver killed once its
#     first array is submitted and started again (it must wait for that array, not submit
#     it twice), against the same campaign run locally: report.json equal apart from
#     `provenance`;
#  2. tests/data/slurm/crash.calib, whose "simulator" kills its worker for some seeds: the
#     failed tasks are reported with SLURM's state and retried with new seeds.
# Needs root (apt-get, daemons). Skips, saying why, where SLURM cannot be installed or
# started. CALIB_SLURM_SPEC=specs/quickstart.calib runs the comparison on the quickstart
# (about 4 times longer).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD

skip() {
    echo "== SLURM test SKIPPED: $*"
    exit 0
}

if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
    if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null; then
        skip "slurm-wlm and munge are not installed, and apt-get cannot run as root here"
    fi
    echo "== apt-get install slurm-wlm munge"
    if ! (apt-get install -y -qq slurm-wlm munge >/dev/null 2>&1 ||
        { apt-get update -qq >/dev/null 2>&1 && apt-get install -y -qq slurm-wlm munge >/dev/null 2>&1; }); then
        skip "apt-get could not install slurm-wlm and munge"
    fi
fi
[ "$(id -u)" = 0 ] || skip "the daemons of the test cluster need root"

cargo build --release --locked --quiet
CALIB=$ROOT/target/release/calib

T=$(mktemp -d /tmp/calib-slurm.XXXXXX)
chmod 755 "$T"
HOST=$(hostname -s)
export SLURM_CONF=$T/slurm.conf
PIDS=()
cleanup() {
    for f in "$T"/slurmd.pid "$T"/slurmctld.pid; do
        [ -f "$f" ] && kill "$(cat "$f")" 2>/dev/null || true
    done
    for p in "${PIDS[@]}"; do kill "$p" 2>/dev/null || true; done
    [ -f "$T/run/munged.pid" ] && kill "$(cat "$T/run/munged.pid")" 2>/dev/null || true
    # The daemons write their state as they exit: a removal that races them is retried,
    # and a leftover temporary folder never fails the test.
    if [ "${KEEP:-0}" = 1 ]; then echo "kept $T"; else
        rm -rf "$T" 2>/dev/null || { sleep 2; rm -rf "$T" 2>/dev/null || echo "left $T (still written to)"; }
    fi
}
trap cleanup EXIT

# munge: its own key, socket and pid file in the temp dir (nothing of the system's used).
mkdir -p "$T/munge" "$T/run" "$T/state" "$T/spool"
chown munge:munge "$T/munge" "$T/run" 2>/dev/null || true
chmod 700 "$T/munge"
chmod 755 "$T/run"
dd if=/dev/urandom of="$T/munge/munge.key" bs=1 count=1024 status=none
chown munge:munge "$T/munge/munge.key" 2>/dev/null || true
chmod 400 "$T/munge/munge.key"
MUNGE_SOCKET=$T/run/munge.socket
runuser -u munge -- /usr/sbin/munged --key-file="$T/munge/munge.key" \
    --socket="$MUNGE_SOCKET" --pid-file="$T/run/munged.pid" \
    --log-file="$T/munge/munged.log" --seed-file="$T/munge/munged.seed" ||
    skip "munged would not start ($(tail -1 "$T/munge/munged.log" 2>/dev/null))"

PORT=${CALIB_SLURM_PORT:-6817}
cat >"$SLURM_CONF" <<EOF
ClusterName=calibci
SlurmctldHost=$HOST
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$MUNGE_SOCKET
CredType=cred/munge
StateSaveLocation=$T/state
SlurmdSpoolDir=$T/spool
SlurmctldPidFile=$T/slurmctld.pid
SlurmdPidFile=$T/slurmd.pid
SlurmctldLogFile=$T/slurmctld.log
SlurmdLogFile=$T/slurmd.log
SlurmctldPort=$PORT
SlurmdPort=$((PORT + 1))
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
ReturnToService=2
NodeName=$HOST NodeAddr=127.0.0.1 CPUs=$(nproc) State=UNKNOWN
PartitionName=ci Nodes=$HOST Default=YES MaxTime=INFINITE State=UP
EOF
slurmctld || skip "slurmctld would not start: $(tail -3 "$T/slurmctld.log" 2>/dev/null)"
slurmd || skip "slurmd would not start: $(tail -3 "$T/slurmd.log" 2>/dev/null)"
for _ in $(seq 60); do
    sinfo --noheader --format=%T 2>/dev/null | grep -q '^idle' && break
    sleep 1
done
sinfo --noheader --format=%T | grep -q '^idle' || skip "the node never became idle: $(tail -3 "$T/slurmd.log")"
echo "== single-node SLURM up: $(sinfo --noheader --format='%P %D %c %T')"

SPEC=${CALIB_SLURM_SPEC:-tests/data/slurm/tiny_pour.calib}
START=$SECONDS

echo "== $SPEC on SLURM, the driver killed after its first submission"
"$CALIB" run "$SPEC" --executor slurm --store "$T/store-slurm" --out "$T/out-slurm" \
    >"$T/driver1.log" 2>&1 &
DRIVER=$!
PIDS+=("$DRIVER")
for _ in $(seq 120); do
    compgen -G "$T/store-slurm/slurm/*.submitted.json" >/dev/null && break
    sleep 0.5
done
compgen -G "$T/store-slurm/slurm/*.submitted.json" >/dev/null ||
    { cat "$T/driver1.log"; echo "FAIL: no array was submitted"; exit 1; }
sleep 2
kill -TERM "$DRIVER" # (a background job of a script ignores SIGINT)
wait "$DRIVER" || true
FIRST=$(cat "$T"/store-slurm/slurm/*.submitted.json | python3 -c 'import json,sys; print(json.load(sys.stdin)["job_id"])')
echo "   killed the driver; array $FIRST still in the queue: $(squeue --noheader --array --jobs "$FIRST" | wc -l) task(s)"
# `calib run` exits 1 when the campaign's verification does not pass; that is the
# campaign's verdict, not the executor's failure: only a campaign that stopped fails here.
verdict_ok() {
    python3 -c 'import json,sys; s=json.load(open(sys.argv[1]))["verdict"]["status"]; print("   verdict:", s); sys.exit(s == "stopped")' "$1"
}
"$CALIB" run "$SPEC" --executor slurm --store "$T/store-slurm" --out "$T/out-slurm" \
    >"$T/driver2.log" 2>&1 || verdict_ok "$T/out-slurm/report.json" ||
    { cat "$T/driver2.log"; echo "FAIL: the SLURM campaign failed"; exit 1; }
cat "$T/driver2.log"
grep -q "waiting for SLURM array $FIRST submitted earlier" "$T/driver2.log" ||
    { echo "FAIL: the restarted driver did not wait for array $FIRST"; exit 1; }
STAGE=$(basename "$(ls "$T"/store-slurm/slurm/*.submitted.json | head -1)" | cut -d- -f1)
if grep -q "^ *$STAGE: submitted SLURM array" "$T/driver2.log"; then
    echo "FAIL: the restarted driver submitted runs of the $STAGE stage again"
    exit 1
fi
SLURM_S=$((SECONDS - START))

echo "== $SPEC locally"
START=$SECONDS
"$CALIB" run "$SPEC" --quiet --store "$T/store-local" --out "$T/out-local" ||
    verdict_ok "$T/out-local/report.json" || { echo "FAIL: the local campaign failed"; exit 1; }
LOCAL_S=$((SECONDS - START))

echo "== report.json: SLURM vs local, apart from provenance"
python3 - "$T/out-slurm/report.json" "$T/out-local/report.json" <<'EOF'
import json, sys
a, b = (json.load(open(p)) for p in sys.argv[1:3])
for r in (a, b):
    r.pop("provenance")
if a != b:
    for k in a:
        if a.get(k) != b.get(k):
            print(f"FAIL: report.json differs in `{k}`")
    sys.exit(1)
print(f"   equal: {len(a['stages'])} stages, {len(a['runs'])} runs")
EOF

echo "== a task that dies: SLURM's reason, a retry with another seed"
"$CALIB" run tests/data/slurm/crash.calib --executor slurm --store "$T/store-crash" \
    --out "$T/out-crash" >"$T/crash.log" 2>&1 || { cat "$T/crash.log"; echo "FAIL: the crash campaign failed"; exit 1; }
python3 - "$T/out-crash/runs.csv" <<'EOF'
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1])))
retried = [r for r in rows if r["status"].startswith("retried: SLURM task")]
if not retried or not all("exit code 0:9" in r["status"] for r in retried):
    print("FAIL: expected runs retried after their task was killed (signal 9):")
    for r in rows:
        print("  ", r["status"])
    sys.exit(1)
print(f"   {len(retried)} of {len(rows)} runs retried; e.g. {retried[0]['status'][:160]}")
EOF

echo "== SLURM test passed (SLURM campaign ${SLURM_S} s, local ${LOCAL_S} s)"
