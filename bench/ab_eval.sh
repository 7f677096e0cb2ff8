#!/usr/bin/env bash
# Interleaved A/B timing of two builds of `examples/eval` (issue 13): on a
# shared machine single runs vary by tens of percent from minute to minute,
# so the two binaries alternate, and each repetition times a V1 run of
# EPISODES low-noise bins on one thread. Prints each binary's wall seconds
# per bin, one column per repetition.
#
#   bench/ab_eval.sh BIN_A BIN_B [REPS=3] [EPISODES=6]
#
# Build the two binaries from two commits, e.g.
#   cargo build --release -p tightpack-scripted --example eval && cp target/release/examples/eval /tmp/eval_new
# and the same in a `git worktree` of the older commit.
set -euo pipefail
A=$1
B=$2
REPS=${3:-3}
EPISODES=${4:-6}
for _ in $(seq "$REPS"); do
  for X in "$A" "$B"; do
    s=$(date +%s.%N)
    "$X" --pipeline v1 --episodes "$EPISODES" --seed 0 --noise low --threads 1 --json /dev/null >/dev/null 2>&1
    e=$(date +%s.%N)
    echo "$X $(python3 -c "print(round(($e - $s) / $EPISODES, 3))")"
  done
done | awk '{a[$1] = a[$1] " " $2} END {for (k in a) print k ":" a[k]}'
