#!/usr/bin/env bash
# Every benchmark of docs/performance.md that a code change can move, run on an older tree
# ("before") and on this one ("after"), one right after the other, so that the comparison holds on
# a shared machine. The figures land in OUT/<bench>.<before|after>.<n>.txt; read them side by side.
#
#   git archive <commit> | tar -x -C BEFORE        # the older tree (uses this tree's .venv)
#   bench/before_after.sh BEFORE REAL_DIR OUT [quick]
#
# REAL_DIR: a folder of real Layout A match CSVs (the batches are made from them). "quick" runs
# each pair once and the snapshot build on 60 games instead of 300.
set -euo pipefail
BEFORE=$(cd "$1" && pwd); REAL=$(cd "$2" && pwd); OUT=$3; MODE=${4:-full}
AFTER=$(cd "$(dirname "$0")/.." && pwd)
PY=$AFTER/.venv/bin/python
mkdir -p "$OUT"; OUT=$(cd "$OUT" && pwd)
SCRATCH=$(mktemp -d)
trap 'rm -rf "$SCRATCH"' EXIT
REPS=3; GAMES=300
if [ "$MODE" = quick ]; then REPS=1; GAMES=60; fi
export PREFECT_SERVER_ANALYTICS_ENABLED=false DO_NOT_TRACK=1

# run NAME SIDE N CMD...: CMD in the tree of SIDE, its output to OUT/NAME.SIDE.N.txt
run() {
  local name=$1 side=$2 n=$3; shift 3
  local tree=$AFTER; [ "$side" = before ] && tree=$BEFORE
  echo "== $name $side $n: $*" >&2
  (cd "$tree" && PYTHONPATH=$tree PREFECT_HOME=$SCRATCH/ph-$side "$@") > "$OUT/$name.$side.$n.txt" 2>&1 \
    || echo "   (rc $? - see $OUT/$name.$side.$n.txt)" >&2
}
pair() {  # pair NAME N CMD...: before, then after
  local name=$1 n=$2; shift 2
  run "$name" before "$n" "$@"; run "$name" after "$n" "$@"
}

FIRST=$(ls "$REAL"/*.csv | head -1)
[ -d "$SCRATCH/b12" ] || "$PY" "$AFTER/bench/ingest.py" --make 12 --out "$SCRATCH/b12" --real "$REAL" --no-flow >/dev/null
for n in $(seq "$REPS"); do
  pair ingest "$n" "$PY" bench/ingest.py "$SCRATCH/b12" --no-flow --interleave 7
done
pair ingest_flow 1 "$PY" bench/ingest.py "$SCRATCH/b12" --no-serial
pair read_formats 1 env POLARS_MAX_THREADS=1 "$PY" bench/read_formats.py --file "$FIRST"
run windows before 1 "$PY" bench/windows.py --games "$GAMES" --batches 4 --real "$REAL" --lake "$SCRATCH/lb" --no-analysis
run windows after 1 "$PY" bench/windows.py --games "$GAMES" --batches 4 --real "$REAL" --lake "$SCRATCH/la" --no-analysis
for n in $(seq "$REPS"); do
  run analysis before "$n" "$PY" bench/analysis.py --lake "$SCRATCH/lb"
  run analysis after "$n" "$PY" bench/analysis.py --lake "$SCRATCH/la"
done
pair train_input 1 "$PY" bench/train_input.py --threads 1
pair sql_stream 1 "$PY" bench/sql_stream.py --rows 20000000 --repeat 2
"$PY" -m cli.main simulate --games 12 --out "$SCRATCH/sim12" --seed 3 >/dev/null
pair refresh 1 "$PY" bench/refresh.py --sim "$SCRATCH/sim12" --games 300
pair replay 1 "$PY" bench/replay.py --speed 10 --real "$FIRST"
pair archive_writers 1 "$PY" bench/archive_writers.py "$FIRST" --repeat 9
echo "figures in $OUT" >&2
