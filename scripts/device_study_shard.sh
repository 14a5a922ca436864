#!/usr/bin/env bash
# One shard of the synthetic study on a lent machine with many cores (the GPU machine: 16), after
# ../shared/tools/device-wheels' install has put Drake and Warp under /tmp/site. It runs the study's
# trials whose place in the plan is K modulo N, one per core, until they are done or BUDGET
# seconds have passed (then it stops as Ctrl-C stops the runner: what is finished is kept), and
# packs their logs, summary and plan into $OUT/shardK.tar.xz (about 1.7 MB a 7-minute trial).
#
#   bash scripts/device_study_shard.sh K/N BUDGET_S
#
# Put the shards' trials/ together in one study directory (with the local shards') and run the
# study's simstudy command there: with every log in place it runs nothing and writes the summary.
set -uo pipefail
shard=$1
budget=$2
k=${shard%/*}
out=/tmp/study-shard$k
export OMP_NUM_THREADS=1  # one core per trial
timeout -s INT "$budget" python3 -m teleop_drake.study.runtime.simstudy --participants 20 \
    --skill calibrated --controls --scenario study --workers "$(nproc)" --out "$out" --shard "$shard"
(cd "$out" && tar -cf - trials study.json summary.csv timings.csv 2>/dev/null) \
    | xz -T0 -3 > "$OUT/shard$k.tar.xz"
ls -la "$OUT"
