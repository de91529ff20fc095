#!/usr/bin/env bash
# Reproduces the shipped `learned` perception model (sufia/perception/models/learned-needle.onnx):
# a seeded sweep of recorded trials (needle tasks N1-N5, vessel and shunt tasks, with perturbations),
# exported as a data set, then trained. Seeds 100+ only: bench/learned_perception.py measures on seeds 0-9.
#
#   bash scripts/train_learned.sh [WORKDIR]      (needs `pip install -e '.[train]'`; about 15 min on 2 cores)
#
# Deterministic for one machine and torch build (docs/perception-onnx.md says how far).
set -euo pipefail
WORK=${1:-/tmp/sufia-learned}
STORE="$WORK/store"
RUN="nice -n 10 sufia trial run --store $STORE --format json"
export MUJOCO_GL=${MUJOCO_GL:-egl}
rm -rf "$WORK" && mkdir -p "$WORK"
MOVE='{"kind": "move_object", "object": "needle", "trigger_distance": 0.03, "offset": [0.01, -0.008]}'
for variant in N1 N2 N3 N4 N5; do
  $RUN --task needle_lift --variant "$variant" --seed 100 --trials 4 > /dev/null
  $RUN --task needle_lift --variant "$variant" --seed 110 --trials 2 --perturb "$MOVE" > /dev/null
  $RUN --task needle_handover --variant "$variant" --seed 100 --trials 2 > /dev/null
done
$RUN --task vessel_dilation --seed 100 --trials 4 > /dev/null
$RUN --task shunt_insertion --seed 100 --trials 4 > /dev/null
sufia perception dataset --store "$STORE" --out "$WORK/data" --format json
nice -n 10 sufia perception train --data "$WORK/data" --out "$WORK/learned-needle.onnx" --seed 0 --steps 1500 | tee "$WORK/train.json"
echo "trained: $WORK/learned-needle.onnx (copy it to sufia/perception/models/ to ship it)"
