#!/usr/bin/env bash
# The joint search of docs/sensitivity.md (The mobile ceiling over a joint grid of readings): the worlds in the order
# they ran, each with 3 to 10 runs of 1000 measured steps (joint_ceiling.py adds runs while its 95% interval holds the
# paper's best seen fraction), then the table and the plot. Resumable: a world's runs already in OUT are kept.
# Usage: docs/sensitivity/joint_ceiling.sh [OUT]   (default out/joint)
set -euo pipefail
cd "$(dirname "$0")/../.."
out=${1:-out/joint}
paper=${PAPER:-../shared/data/paper-table2a.csv}
search() { nice -n 19 .venv/bin/python docs/sensitivity/joint_ceiling.py --paper "$paper" "$@"; }
mkdir -p "$out"
# One unknown-case world: lambda, target speed, sensor speed, unknown_target_wall, source speed, frame, warm-up.
one() {
    search --case unknown --reading "emission_rate=$1" --reading "target_speed=$2" --reading "sensor_speed=$3" \
        --reading "unknown_target_wall=$4" --reading "source_speed=$5" --reading "emission_frame=$6" \
        --reading "warmup=$7" --out "$out/unknown.jsonl"
}
# Lambda shared by the two sources (0.0125 each), and a tenth of the stated one: the paper states it for the known
# case only.
one 0.0125 2 3 leave 2 wall 600
one 0.0125 2 3 leave 2 wall 0
one 0.0125 2 3 leave 2 screen 600
one 0.0125 2 3 leave 2 screen 0
one 0.0125 2 3 leave 0 wall 600
one 0.0125 2 3 leave 0 wall 0
one 0.0025 2 3 leave 2 wall 600
one 0.0025 2 3 leave 2 wall 0
one 0.0025 2 3 leave 2 screen 600
one 0.0025 2 3 leave 2 screen 0
# The stated lambda: every reading that can raise the ceiling, together (the corner), then each put back in turn,
# then the readings one and two at a time.
one 0.025 1 6 stay 0 screen 0
one 0.025 2 3 leave 2 wall 600
one 0.025 2 6 stay 0 screen 0
one 0.025 1 3 stay 0 screen 0
one 0.025 1 6 leave 0 screen 0
one 0.025 1 6 stay 2 screen 0
one 0.025 1 6 stay 0 wall 0
one 0.025 1 6 stay 0 screen 600
one 0.025 2 3 leave 2 screen 0
one 0.025 2 6 leave 2 screen 0
one 0.025 2 6 leave 2 wall 0
one 0.025 2 6 leave 2 screen 600
one 0.025 2 6 leave 2 wall 600
one 0.025 2 3 leave 2 wall 0
one 0.025 2 3 leave 2 screen 600
# The known case: the default world and the corner's readings that touch it.
known() {
    search --case known --reading emission_rate=0.025 --reading "target_speed=$1" --reading "sensor_speed=$2" \
        --reading "emission_frame=$3" --reading "warmup=$4" --out "$out/known.jsonl"
}
known 2 3 wall 600
known 1 6 screen 0
search --report "$out/unknown.jsonl" "$out/known.jsonl" --plot docs/sensitivity/joint_ceiling.png
