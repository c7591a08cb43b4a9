#!/usr/bin/env bash
# The sweeps behind docs/sensitivity.md: one `mtd experiments --set` per model choice the paper
# leaves open, on the standard config, 10 runs x 1000 measured steps per cell, seed 1.
# Usage: docs/sensitivity/run.sh [OUT]   (default out/sensitivity; resumable, like the grid)
#        SCHEDULER=tcp://HOST:8786 docs/sensitivity/run.sh   runs them on that Dask cluster (docs/cluster.md)
set -euo pipefail
cd "$(dirname "$0")/../.."
out=${1:-out/sensitivity}
paper=${PAPER:-../shared/data/paper-table2a.csv}
sweep() {
    local name=$1; shift
    .venv/bin/mtd experiments --configs standard --runs 10 --paper "$paper" --out "$out/$name" \
        ${SCHEDULER:+--scheduler "$SCHEDULER"} "$@" > "$out/$name.log"
    echo "$name: done"
}
mkdir -p "$out"
sweep fov --set 'fov={shape: square, side: 60},{shape: square, half_width: 60},{shape: circle, radius: 60}'
sweep sensor_speed --set sensor_speed=2.5,3,4,6
sweep target_speed --set target_speed=1,2,3
sweep warmup --set warmup=300,600,1000
sweep source_speed --cases unknown --set source_speed=0,2,4
sweep emission_frame --set emission_frame=wall,screen
sweep unknown_obstacle --cases unknown --set unknown_target_obstacle=stay,follow
