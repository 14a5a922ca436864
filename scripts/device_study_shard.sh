#!/usr/bin/env bash
# One shard of the synthetic study on a lent machine with many cores (the GPU machine: 16), after
# ../shared/tools/device-wheels' install has put Drake and Warp under /tmp/site. It runs the study's
# trials whose place in the plan is K modulo N (or any of the Ks of K1,K2/N), one per core.
#
#   bash scripts/device_study_shard.sh K/N WAIT_S      (or K1,K2,K3/N: several shards in one pool)
#
# A call starts the shard's runner unless one is at work already (from an earlier call on the same
# warm machine), waits until it ends or WAIT_S seconds have passed, and packs the logs that finished
# since the last call into $OUT/shardK-HHMMSS.part-NN (shardK1-K2-...; 4 MB pieces of one .tar.xz,
# about 1.7 MB a 7-minute trial: the machine sends back only a few files, each under a size limit),
# with the shard's summary.csv and study.json. The runner outlives the call: a 7-minute trial may
# take longer than one call may run, so call again (back to back, before the machine goes idle) to
# collect the next ones. A trial still running when the machine goes back is lost; the runner
# counts a trial done only by its complete log, so it runs again on the next resume.
#
# Put the pieces together (cat shardK-*.part-* | xz -d | tar -x), the shards' trials/ in one study
# directory (with the local shards'), and run the study's simstudy command there: with every log
# in place it runs nothing and writes the summary.
set -uo pipefail
shard=$1
wait_s=$2
k=${shard%/*}
k=${k//,/-}  # shards 0,3/6 pack as shard0-3-... (a comma may not travel back)
out=/tmp/study-shard$k
pidfile=$out/runner.pid
sent=$out/sent.txt  # the logs already packed by an earlier call
mkdir -p "$out/trials"
touch "$sent"
if [ -s "$pidfile" ] && kill -0 "$(cat "$pidfile")" 2>/dev/null; then
    echo "the runner of shard $shard is at work already (pid $(cat "$pidfile")): collecting"
else
    workers=$(nproc)  # counted before OMP_NUM_THREADS=1, which nproc honours
    # setsid and nohup: the runner, in a session of its own with no terminal, outlives this call.
    OMP_NUM_THREADS=1 setsid nohup python3 -m teleop_drake.study.runtime.simstudy \
        --participants 20 --skill calibrated --controls --scenario study --workers "$workers" \
        --out "$out" --shard "$shard" --quiet >>"$out/runner.log" 2>&1 </dev/null &
    echo $! >"$pidfile"
    echo "started the runner of shard $shard (pid $!, $workers workers)"
fi
runner=$(cat "$pidfile")
for ((waited = 0; waited < wait_s; waited += 5)); do
    kill -0 "$runner" 2>/dev/null || break
    sleep 5
done
kill -0 "$runner" 2>/dev/null && echo "the runner is still at work" || echo "the runner has ended"
tail -n 5 "$out/runner.log"
(cd "$out" && ls trials/*.arrows 2>/dev/null | sort | comm -23 - <(sort "$sent")) >"$out/new.txt"
echo "$(wc -l <"$out/new.txt") new trial logs, $(wc -l <"$sent") sent before"
if [ -s "$out/new.txt" ]; then
    (cd "$out" && tar -cf - -T new.txt) | xz -T0 -3 |
        split -b 4M -d - "$OUT/shard$k-$(date +%H%M%S).part-"
    cat "$out/new.txt" >>"$sent"
fi
cp "$out/summary.csv" "$out/study.json" "$OUT/" 2>/dev/null
ls -la "$OUT"
