#!/usr/bin/env bash
# One shard of the synthetic study on a lent machine with many cores (the GPU machine: 16), after
# ../shared/tools/device-wheels' install has put Drake and Warp under /tmp/site. It runs the study's
# trials whose place in the plan is K modulo N (or any of the Ks of K1,K2/N), one per core.
#
#   bash scripts/device_study_shard.sh K/N WAIT_S      (or K1,K2,K3/N: several shards in one pool)
#
# A call starts the shard's runner unless one is at work already (from an earlier call on the same
# warm machine), waits until it ends or WAIT_S seconds have passed, and packs logs that finished
# since the last call into $OUT/shardK-HHMMSS.part-NN (shardK1-K2-...; 15 MB pieces of one .tar.xz,
# about 1.7 MB a 7-minute trial), with the shard's summary.csv and study.json (of the trials done
# when the runner last wrote it). A call sends back at most 8 files of 16 MiB, 64 MiB in all, so
# one call packs at most MAX_PACK_MB of logs and leaves the others for the next call. The runner
# outlives the call: a 7-minute trial may take longer than one call may run, so call again (back
# to back, before the machine goes idle) to collect the next ones. A trial still running when the
# machine goes back is lost, and a fresh machine starts the shard from nothing (its /tmp is empty):
# the logs already brought back run again unless their shard is left out.
#
# Put each call's pieces together and unpack them (for f in $(ls shardK-*.part-00); do
# cat ${f%00}* | xz -d | tar -x; done), the shards' trials/ in one study directory (with the local
# shards'), and run the study's simstudy command there: with every log in place it runs nothing
# and writes the summary.
set -uo pipefail
shard=$1
wait_s=$2
k=${shard%/*}
k=${k//,/-}  # shards 0,3/6 pack as shard0-3-... (a comma may not travel back)
out=/tmp/study-shard$k
pidfile=$out/runner.pid
sent=$out/sent.txt  # the logs already packed by an earlier call
max_pack_mb=${MAX_PACK_MB:-56}
mkdir -p "$out/trials"
touch "$sent"
if [ -s "$pidfile" ] && kill -0 "$(cat "$pidfile")" 2>/dev/null; then
    echo "the runner of shard $shard is at work already (pid $(cat "$pidfile")): collecting"
else
    workers=$(nproc)
    # setsid and nohup: the runner, in a session of its own with no terminal, outlives this call.
    # In a script (no job control) setsid does not fork, so $! is the runner's own pid.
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
# Pack the new logs, halving the batch until it fits what one call may send back.
cp "$out/new.txt" "$out/batch.txt"
while [ -s "$out/batch.txt" ]; do
    if (cd "$out" && tar -cf - -T batch.txt) | xz -T0 -3 >"$out/batch.tar.xz" &&
        [ "$(du -m "$out/batch.tar.xz" | cut -f1)" -le "$max_pack_mb" ]; then
        split -b 15M -d "$out/batch.tar.xz" "$OUT/shard$k-$(date +%H%M%S).part-" &&
            cat "$out/batch.txt" >>"$sent" &&
            echo "packed $(wc -l <"$out/batch.txt") logs; $(($(wc -l <"$out/new.txt") - $(wc -l <"$out/batch.txt"))) left for the next call"
        break
    fi
    head -n $(($(wc -l <"$out/batch.txt") / 2)) "$out/batch.txt" >"$out/half.txt" && mv "$out/half.txt" "$out/batch.txt"
done
rm -f "$out/batch.tar.xz"
cp "$out/summary.csv" "$out/study.json" "$OUT/" 2>/dev/null
ls -la "$OUT"
