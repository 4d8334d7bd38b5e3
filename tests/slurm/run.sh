#!/usr/bin/env bash
# `ccrl-cli suite --slurm` against a real Slurm on this machine.
#
# Installs Debian's slurm-wlm and munge (when missing), writes a single-node
# slurm.conf for this machine (no cgroup plugins), starts munged, slurmctld
# and slurmd on localhost, then:
#   1. submits the small suite in this folder with --slurm --submit
#      --after-report and checks that every run finished and that the report
#      job's tables hold every row;
#   2. submits it into a fresh folder, cancels one task mid-run with scancel,
#      checks the report lists it, submits again and checks that it resumed;
#   3. runs the same suite locally with `ccrl-cli suite` and checks that both
#      Slurm folders hold the same results, byte for byte apart from times.
# Stops the daemons it started. Needs root, and is not part of
# `cargo test` because it installs system packages. The last line is
# `N passed, N failed`.
#
# CCRL_SLURM_WAIT: seconds any one wait may take [default 1800].
# CCRL_SLURM_KEEP=1: keep the work folder (runs, logs, slurm.conf) even when
# every check passed.
set -uo pipefail

here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
suite=$here/suite.ron
limit=${CCRL_SLURM_WAIT:-1800}
passed=0
failed=0
started=()
work=

check() {
    local what=$1
    shift
    if "$@"; then
        passed=$((passed + 1))
        echo "ok: $what"
    else
        failed=$((failed + 1))
        echo "FAIL: $what"
    fi
}

die() {
    echo "error: $*" >&2
    failed=$((failed + 1))
    exit 1
}

# Ends our jobs, then the daemons this script started (by their pids only).
finish() {
    if [ -n "${SLURM_CONF:-}" ] && command -v scancel >/dev/null; then
        scancel --user=root 2>/dev/null
        for _ in $(seq 30); do
            [ -z "$(squeue -h 2>/dev/null)" ] && break
            sleep 1
        done
    fi
    for pid in "${started[@]}"; do
        kill "$pid" 2>/dev/null
    done
    local alive=0
    for pid in "${started[@]}"; do
        for _ in $(seq 100); do
            kill -0 "$pid" 2>/dev/null || break
            sleep 0.2
        done
        if kill -0 "$pid" 2>/dev/null; then
            echo "daemon $pid did not stop on SIGTERM; killed" >&2
            kill -KILL "$pid" 2>/dev/null
            alive=1
        fi
    done
    [ "${#started[@]}" -gt 0 ] && check "the daemons this test started stopped" test "$alive" -eq 0
    if [ -n "$work" ]; then
        if [ "$failed" -eq 0 ] && [ -z "${CCRL_SLURM_KEEP:-}" ]; then
            rm -rf "$work"
        else
            echo "kept $work for inspection"
        fi
    fi
    echo "$passed passed, $failed failed"
    [ "$failed" -eq 0 ]
}
trap finish EXIT

# True once none of the given jobs is pending or running; false after $limit s.
wait_jobs() {
    local ids
    ids=$(IFS=,; echo "$*")
    local end=$((SECONDS + limit))
    while [ "$SECONDS" -lt "$end" ]; do
        [ -z "$(squeue -h -j "$ids" 2>/dev/null)" ] && return 0
        sleep 2
    done
    echo "jobs $ids still queued after ${limit}s:" >&2
    squeue >&2
    return 1
}

# --- Slurm on localhost ------------------------------------------------------
if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null || ! command -v sbatch >/dev/null \
    || ! command -v munged >/dev/null; then
    apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y slurm-wlm munge \
        || die "cannot install slurm-wlm and munge"
fi
pgrep -x slurmctld >/dev/null && die "a slurmctld is already running here; this test starts its own"
pgrep -x slurmd >/dev/null && die "a slurmd is already running here; this test starts its own"

work=$(mktemp -d /tmp/ccrl-slurm-test.XXXXXX)
host=$(hostname -s)
node=$(slurmd -C | head -n 1)
case "$node" in NodeName=*) ;; *) die "slurmd -C printed no node line: $node" ;; esac
mkdir -p "$work/state" "$work/spool"
cat >"$work/slurm.conf" <<EOF
# Single node on localhost, for tests/slurm/run.sh; no cgroups needed.
ClusterName=ccrltest
SlurmctldHost=$host(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
SlurmctldPidFile=$work/slurmctld.pid
SlurmdPidFile=$work/slurmd.pid
SlurmctldLogFile=$work/slurmctld.log
SlurmdLogFile=$work/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
MpiDefault=none
SwitchType=switch/none
ReturnToService=2
$node NodeAddr=127.0.0.1 State=UNKNOWN
PartitionName=test Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
export SLURM_CONF=$work/slurm.conf

# Records the pid a daemon wrote to $1 (it may write it after forking).
record_pid() {
    for _ in $(seq 50); do
        [ -s "$1" ] && break
        sleep 0.2
    done
    [ -s "$1" ] || die "no pid in $1"
    started+=("$(cat "$1")")
}

# Reuse a munged that already answers; otherwise start one as user munge.
if ! munge -n >/dev/null 2>&1; then
    mkdir -p /run/munge && chown munge:munge /run/munge
    rm -f /run/munge/munged.pid
    runuser -u munge -- munged || die "munged did not start"
    record_pid /run/munge/munged.pid
    munge -n >/dev/null || die "munged does not answer"
fi
slurmctld || die "slurmctld did not start (see $work/slurmctld.log)"
record_pid "$work/slurmctld.pid"
slurmd || die "slurmd did not start (see $work/slurmd.log)"
record_pid "$work/slurmd.pid"
for _ in $(seq 60); do
    sinfo -h -o %T 2>/dev/null | grep -qx idle && break
    sleep 1
done
check "the single-node cluster is up" bash -c 'sinfo -h -o %T | grep -qx idle'

# --- the binary and the suite -------------------------------------------------
(cd "$root" && nice -n 10 cargo build --release -p ccrl-cli) || die "the release build failed"
bin=$root/target/release/ccrl-cli
# One thread per run, here and in the tasks (which inherit the environment).
export RAYON_NUM_THREADS=1
mapfile -t runs < <("$bin" suite "$suite" --list --out /x | sed -n 's#^ccrl-cli run .* --out /x/##p')
[ "${#runs[@]}" -eq 6 ] || die "the suite should plan six runs, not ${#runs[@]}: ${runs[*]}"
victim=${runs[0]}

finished_all() {
    local r
    for r in "${runs[@]}"; do [ -f "$1/$r/summary.json" ] || return 1; done
}

# method,seeds of every row of tables.csv, in order.
rows_ok() {
    [ "$(tail -n +2 "$1/tables.csv" | cut -d, -f2,3 | tr '\n' ' ')" = "CCAC,2 CCAC-PI,1 FWP-20,1 MF-PD,1 SMPC,1 " ] \
        && grep -q '^| 90.0% | CCAC | 2 |' "$1/tables.md" && grep -q '^| 90.0% | SMPC | 1 |' "$1/tables.md" \
        && ! grep -q 'Not finished' "$1/tables.md"
}

# Submits the suite into $1; sets $array and $report to the job ids.
submit() {
    local ids
    ids=$("$bin" suite "$suite" --slurm --out "$1" --cpus-per-task 1 --time 30:00 --mem 2G --submit --after-report) \
        || return 1
    array=$(sed -n 1p <<<"$ids")
    report=$(sed -n 2p <<<"$ids")
    [[ "$array" =~ ^[0-9]+$ && "$report" =~ ^[0-9]+$ ]]
}

# --- 1. the whole suite as a job array ----------------------------------------
a=$work/a
check "submitting prints the array's and the report's job ids" submit "$a"
check "the array and the report job end in time" wait_jobs "$array" "$report"
check "every run of the suite finished under Slurm" finished_all "$a"
check "every task's log records exit status 0" \
    test "$(grep -l '^ccrl-task: exit status 0$' "$a"/slurm/logs/run-*-job-"$array".log | wc -l)" -eq 6
check "the report job ran after the array and found all six runs" \
    grep -q '6 of 6 runs of suite slurm_test_suite finished' "$a/slurm/logs/report-job-$report.log"
check "the report's tables hold every method with its seeds" rows_ok "$a"
check "report --require-complete passes on the finished suite" \
    "$bin" report "$a" --suite "$suite" --require-complete >/dev/null 2>&1
check "submitting again writes no array: nothing is left to do" \
    bash -c '"$0" suite "$1" --slurm --out "$2" 2>&1 | grep -q "no array to submit" && ! test -e "$2/slurm/suite.sbatch"' \
    "$bin" "$suite" "$a"

# --- 2. a task cancelled mid-run, then resumed --------------------------------
b=$work/b
check "the second submission is accepted" submit "$b"
end=$((SECONDS + limit))
until [ -f "$b/$victim/checkpoint.json" ] || [ "$SECONDS" -ge "$end" ]; do sleep 0.2; done
check "the task of $victim wrote a checkpoint" test -f "$b/$victim/checkpoint.json"
scancel "${array}_1"
check "the array and the report job end in time" wait_jobs "$array" "$report"
check "the cancelled run kept its checkpoint and has no summary" \
    bash -c 'test -f "$0/checkpoint.json" && ! test -f "$0/summary.json"' "$b/$victim"
others_finished() {
    local r
    for r in "${runs[@]:1}"; do [ -f "$b/$r/summary.json" ] || return 1; done
}
check "the other five runs finished" others_finished
check "the report lists the cancelled run as failed, resumable, with its log" \
    grep -q "^| $victim | failed | cancelled by Slurm; checkpoint at iteration [0-9]* of 200 | $b/slurm/logs/run-1-job-$array.log |" \
    "$b/tables.md"
check "report --require-complete fails while a run is unfinished" \
    bash -c '! "$0" report "$1" --suite "$2" --require-complete >/dev/null 2>&1' "$bin" "$b" "$suite"
first=$array
check "the resubmission is accepted" submit "$b"
check "the new array holds the cancelled run only" grep -qx '#SBATCH --array=1' "$b/slurm/suite.sbatch"
check "the resubmitted jobs end in time" wait_jobs "$array" "$report"
check "the resubmitted task resumed from the checkpoint" \
    grep -q "^resuming slurm_ccac_90 at iteration" "$b/slurm/logs/run-1-job-$array.log"
check "the old log is kept beside the new one" test -f "$b/slurm/logs/run-1-job-$first.log"
check "every run finished after the resubmission" finished_all "$b"
check "the new report's tables hold every row" rows_ok "$b"

# --- 3. the same suite run locally, compared ----------------------------------
c=$work/c
check "the local suite runs" bash -c '"$0" suite "$1" --out "$2" >"$3" 2>&1' "$bin" "$suite" "$c" "$work/local.log"

# Every file of every run of $1 equals $c's: summary.json without its two
# timings, metrics.csv without its wall_seconds column, checkpoint.json
# (training state with times) left out.
same_as_local() {
    local r f name ok=0
    for r in "${runs[@]}"; do
        for f in "$c/$r"/*; do
            name=$(basename "$f")
            case "$name" in
                checkpoint.json) continue ;;
                summary.json) cmp -s <(grep -Ev '"(wall|eval)_seconds":' "$f") \
                    <(grep -Ev '"(wall|eval)_seconds":' "$1/$r/$name") ;;
                metrics.csv) cmp -s <(cut -d, -f2 --complement "$f") <(cut -d, -f2 --complement "$1/$r/$name") ;;
                *) cmp -s "$f" "$1/$r/$name" ;;
            esac || { echo "  $1/$r/$name differs from the local run's" >&2; ok=1; }
        done
    done
    for f in tables.csv paired.csv regions.csv; do
        [ -f "$c/$f" ] || continue
        cmp -s "$c/$f" "$1/$f" || { echo "  $1/$f differs from the local run's" >&2; ok=1; }
    done
    return $ok
}
check "the local run trained the same policies (policy.json exists)" test -f "$c/$victim/policy.json"
check "the Slurm runs equal the local runs apart from times" same_as_local "$a"
check "the cancelled-and-resumed suite equals the local runs apart from times" same_as_local "$b"
