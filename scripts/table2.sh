#!/usr/bin/env bash
# The paper's Table II with three perception modules: needle_lift N1-N5 x {sim-segmentation, color, learned},
# SEEDS trials each with the reference planner, then `sufia report --by variant`.
#
#   bash scripts/table2.sh [STORE] [SEEDS]      (default /tmp/sufia-table2, 3 seeds: 45 trials, a few minutes)
set -euo pipefail
STORE=${1:-/tmp/sufia-table2}
SEEDS=${2:-3}
MODULES=${MODULES:-"sim-segmentation color learned"}
export MUJOCO_GL=${MUJOCO_GL:-egl}
for perception in $MODULES; do
  for variant in N1 N2 N3 N4 N5; do
    nice -n 10 sufia trial run --store "$STORE" --task needle_lift --variant "$variant" --perception "$perception" \
      --seed 0 --trials "$SEEDS" --format json > /dev/null
  done
done
sufia report --store "$STORE" --by variant
