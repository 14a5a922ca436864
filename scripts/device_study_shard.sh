#!/usr/bin/env bash
# One shard of the synthetic study on a lent machine with many cores (the GPU machine: 16), after
# ../shared/tools/device-wheels' install has put Drake and Warp under /tmp/site. It runs the study's
# trials whose place in the plan is K modulo N, one per core, until they are done or BUDGET
# seconds have passed (then its whole process group gets Ctrl-C, as a terminal's would: what is
# finished is kept; a SIGINT to the runner alone leaves its pool's workers running to the end of
# their trials), and packs their logs into $OUT/shardK.part-NN (4 MB pieces of one .tar.xz, about
# 1.7 MB a 7-minute trial: the machine sends back only a few files, each under a size limit),
# with the shard's summary.csv and study.json.
#
#   bash scripts/device_study_shard.sh K/N BUDGET_S
#
# Put the pieces together (cat shardK.part-* | xz -d | tar -x), the shards' trials/ in one study
# directory (with the local shards'), and run the study's simstudy command there: with every log
# in place it runs nothing and writes the summary.
set -uo pipefail
shard=$1
budget=$2
k=${shard%/*}
out=/tmp/study-shard$k
workers=$(nproc)  # counted before OMP_NUM_THREADS=1, which nproc honours
export OMP_NUM_THREADS=1  # one core per trial
# A job started with & in a script ignores SIGINT, and Python keeps it ignored: the budget's Ctrl-C
# would do nothing (it did not, once). Give the runner Python's own SIGINT handler back; its spawned
# workers then get the default one.
setsid python3 -c 'import signal, sys
signal.signal(signal.SIGINT, signal.default_int_handler)
from teleop_drake.study.runtime.simstudy import main
sys.exit(main())' \
    --participants 20 --skill calibrated --controls --scenario study --workers "$workers" \
    --out "$out" --shard "$shard" &
runner=$!
( sleep "$budget" && kill -INT -- "-$runner" 2>/dev/null ) &
timer=$!
wait "$runner"
kill "$timer" 2>/dev/null
cp "$out/summary.csv" "$out/study.json" "$OUT/" 2>/dev/null
(cd "$out" && tar -cf - trials) | xz -T0 -3 | split -b 4M -d - "$OUT/shard$k.part-"
ls -la "$OUT"
