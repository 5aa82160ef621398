#!/usr/bin/env bash
# The main job end to end on the embedded default warehouse (./warehouse):
# simulate a small AutoTest batch -> local Prefect server + served deployments ->
# `prefect deployment run 'ingest/batch'` -> batch report -> training snapshot ->
# the default network and a small DNN -> evaluation against last-seen and kinematic -> report.
# Knobs: SS2D_DEMO_GAMES (default 16), SS2D_DEMO_MINUTES (per model, CPU minutes of one thread,
#        default 1.5: what a budget buys does not depend on what else the machine runs),
#        SS2D_PREFECT_PORT (default 4200).
set -euo pipefail
cd "$(dirname "$0")/.."
. .venv/bin/activate
export PREFECT_SERVER_ANALYTICS_ENABLED=false DO_NOT_TRACK=1
GAMES=${SS2D_DEMO_GAMES:-16}
MINUTES=${SS2D_DEMO_MINUTES:-1.5}
BATCH_DIR="$PWD/warehouse/batches/demo-$GAMES"
BATCH_ID="demo-$GAMES"
t0=$(date +%s)
step() { echo; echo "== [$(( $(date +%s) - t0 )) s] $*"; }

step "simulate $GAMES matches into $BATCH_DIR"
ss2d simulate --games "$GAMES" --out "$BATCH_DIR" --seed 1 --workers 2 --quiet
ss2d inspect "$(ls "$BATCH_DIR"/*.csv | head -n 1)"

step "start the local Prefect server and serve the deployments"
ss2d server start
eval "$(ss2d server env)"
trap 'echo; echo "== stopping the Prefect server"; ss2d server stop || true' EXIT
ss2d server serve --detach

step "prefect deployment run 'ingest/batch' (watched until it finishes)"
prefect deployment run 'ingest/batch' --param batch_dir="$BATCH_DIR" --param batch_id="$BATCH_ID" --watch
ss2d ingest --show-last --batch-id "$BATCH_ID"

step "warehouse: PlayOn sequences and the pos-count distribution"
ss2d sql sequence_lengths --limit 10
ss2d sql samples_per_pos_count --limit 12

step "build a training snapshot (L = 5, 10, 15; split by game hash with the retrain flow's floors)"
# --min-games retrain: at least 5 test games (what the promotion rule needs for an interval), 2
# validation and 3 training games, topped up from the games ranked by hash
SNAP=$(ss2d build-training --batches "$BATCH_ID" --min-games retrain --json \
       | python -c "import json,sys; s=json.load(sys.stdin); print(s['snapshot_id']); print('games', s['games'], file=sys.stderr)")
echo "snapshot $SNAP"

step "train the default network (per-opponent, lookback 10) and a small DNN (dnn1), $MINUTES CPU-min each"
PEROP=$(ss2d train --snapshot "$SNAP" --max-minutes "$MINUTES" --budget-clock cpu --threads 1 --quiet --promote \
        | python -c "import json,sys; print(json.load(sys.stdin)['run_id'])")
DNN=$(ss2d train --snapshot "$SNAP" --model dnn1 --lookback 5 --max-minutes "$MINUTES" --budget-clock cpu --threads 1 \
      --quiet \
      | python -c "import json,sys; print(json.load(sys.stdin)['run_id'])")
echo "default (perop) $PEROP, dnn $DNN"

step "evaluate both against the last-seen and kinematic baselines on the test games"
ss2d evaluate --snapshot "$SNAP" --model "$PEROP" --model "$DNN"

step "done in $(( $(date +%s) - t0 )) s"
