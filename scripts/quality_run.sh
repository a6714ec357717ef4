#!/bin/bash
# The captioner's quality run (issue 6 / thesis Table 4.2 rows 3-5) on recorded train and test datasets:
#   scripts/quality_run.sh TRAIN_ROOT TEST_ROOT OUT_DIR [STEPS]
# Builds the frozen EfficientNet-Lite0 region caches once, trains the "both", "control" and "image" rows
# side by side (one thread each), evaluates each on the test set and writes OUT_DIR/comparison.md.
# Every step is resumable: rerun the same command after an interruption.
set -euo pipefail
TRAIN=${1:?train dataset root}; TEST=${2:?test dataset root}; OUT=${3:?output dir}; STEPS=${4:-2000}
PY=${PY:-.venv/bin/python}
export HF_HUB_OFFLINE=1 OMP_NUM_THREADS=1
mkdir -p "$OUT"
for root in "$TRAIN" "$TEST"; do
  $PY -c "import sys; from robodesc.data.episodes import DatasetConfig, EpisodeIndex; \
from robodesc.data.cache import load_regions; load_regions(EpisodeIndex.load(DatasetConfig(root=sys.argv[1])))" "$root"
done
row() {
  $PY -m robodesc.study comparison --train.root="$TRAIN" --test.root="$TEST" --output_dir="$OUT" \
    --scale.steps="$STEPS" --rows="[$1]" --progress=false > "$OUT/$1.log" 2>&1
}
row ours_both & p1=$!
row ours_control & p2=$!
row ours_image & p3=$!
wait $p1 $p2 $p3
$PY -m robodesc.study comparison --train.root="$TRAIN" --test.root="$TEST" --output_dir="$OUT" \
  --scale.steps="$STEPS" --rows="[ours_control,ours_image,ours_both]" --progress=false
cat "$OUT/comparison.md"
