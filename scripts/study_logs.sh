#!/usr/bin/env bash
# Keeps a study's trial logs in git, xz-packed, so that a study run over several sessions (on
# machines that do not keep out/) resumes instead of running its trials again: the runner counts
# a trial done only when its log is there.
#
#   bash scripts/study_logs.sh pack   out/study docs/simstudy/trials   # the logs not yet packed
#   bash scripts/study_logs.sh unpack out/study docs/simstudy/trials   # before resuming
#
# pack writes one new archive, logs-<UTC time>-<count>.tar.xz, of the logs in STUDY/trials that
# no archive holds yet (about 1.2 MB a trial: the study's first 38 took 44 MB); unpack extracts
# every archive into STUDY, leaving logs that are already there as they are.
set -euo pipefail
shopt -s nullglob
command=$1 study=$2 archives=$3
mkdir -p "$archives"
case $command in
  pack)
    packed=$(for a in "$archives"/*.tar.xz; do tar -tJf "$a"; done | sort -u)
    new=$(cd "$study" && printf '%s\n' trials/*.arrows | grep . | sort | comm -23 - <(echo "$packed") || true)
    if [[ -z $new ]]; then echo "study_logs: every log in $study/trials is packed already"; exit 0; fi
    count=$(echo "$new" | wc -l)
    archive="$archives/logs-$(date -u +%Y%m%dT%H%M%S)-$count.tar.xz"
    (cd "$study" && echo "$new" | tar -c -T -) | xz -T0 -6 > "$archive"
    echo "study_logs: packed $count logs into $archive ($(du -h "$archive" | cut -f1))" ;;
  unpack)
    mkdir -p "$study"
    for a in "$archives"/*.tar.xz; do
      tar -xJf "$a" -C "$study" --skip-old-files
    done
    logs=("$study"/trials/*.arrows)
    echo "study_logs: ${#logs[@]} logs in $study/trials" ;;
  *) echo "usage: study_logs.sh pack|unpack STUDY_DIR ARCHIVE_DIR" >&2; exit 2 ;;
esac
