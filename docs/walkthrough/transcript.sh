#!/bin/bash
# Runs every command of docs/walkthrough/README.md in order and prints each with its output
# and exit status, to check the page against the current terrainlog:
#   bash docs/walkthrough/transcript.sh > /tmp/transcript.txt
# It works in /tmp/imu-walk (removed first) and takes about three minutes on two cores.
cd "$(dirname "$0")/../.." || exit 1
export PATH=$PWD/.venv/bin:$PATH
unset TERRAINLOG_STORE
rm -rf /tmp/imu-walk
r() { echo "\$ $*"; bash -c "$*" 2>&1; echo "[exit $?]"; echo; }
r python docs/walkthrough/make_dataset.py /tmp/imu-walk/csv
r head -3 /tmp/imu-walk/csv/snow_omar_00.csv
r terrainlog profile check docs/walkthrough/imu-operators-broken.yaml
r terrainlog profile check docs/walkthrough/imu-operators.yaml
export TERRAINLOG_STORE=/tmp/imu-walk/store
echo "\$ export TERRAINLOG_STORE=/tmp/imu-walk/store"; echo
r terrainlog ingest /tmp/imu-walk/csv --profile docs/walkthrough/imu-operators.yaml --no-progress
r terrainlog logs
SNOW=$(terrainlog logs --json | python -c 'import json,sys; print([r["log_id"] for r in map(json.loads, sys.stdin) if r["name"]=="csv/snow_omar_00"][0])')
r terrainlog show $SNOW
r "terrainlog segments --kind window --log $SNOW | head -4"
r terrainlog labels list --counts
r terrainlog dataset create imu-loo --segments window --split meta.operator
r terrainlog dataset create imu-loo --segments window --split meta.operator --folds 3
r terrainlog dataset show imu-loo@1
r "terrainlog pipelines alof-adaboost minirocket quant | grep -A3 -E '^(alof-adaboost|minirocket|quant)\$'"
r "terrainlog train --dataset imu-loo@1 --pipeline alof-adaboost | tee /tmp/imu-walk/train-a.txt"
r "terrainlog train --dataset imu-loo@1 --pipeline minirocket | tee /tmp/imu-walk/train-b.txt"
A="$(sed -n 's/^run \([0-9a-f]*\):.*/\1/p' /tmp/imu-walk/train-a.txt) $(sed -n 's/^run \([0-9a-f]*\):.*/\1/p' /tmp/imu-walk/train-b.txt)"
echo "# runs: $A"
r terrainlog evaluate $A
r terrainlog report $A --out /tmp/imu-walk/report
r "sed -n 1,30p /tmp/imu-walk/report/report.md"
B=$(sed -n 's/^run \([0-9a-f]*\):.*/\1/p' /tmp/imu-walk/train-b.txt)
r terrainlog predict --run $B
r "terrainlog labels list --rule any --log $SNOW | head -3"
r terrainlog store verify
r "sed 's/unit: ms}/unit: s}/' docs/walkthrough/imu-operators.yaml > /tmp/imu-walk/wrong-unit.yaml"
r terrainlog ingest /tmp/imu-walk/csv/snow_omar_00.csv --profile /tmp/imu-walk/wrong-unit.yaml --store /tmp/imu-walk/scratch --no-progress
r mv /tmp/imu-walk/csv/snow_omar_00.csv /tmp/imu-walk/csv/Snow_omar_00.csv
r terrainlog ingest /tmp/imu-walk/csv/Snow_omar_00.csv --profile docs/walkthrough/imu-operators.yaml --no-progress
r "terrainlog ingest /tmp/imu-walk/csv --profile docs/walkthrough/imu-operators.yaml --no-progress | tail -3"
r mv /tmp/imu-walk/csv/Snow_omar_00.csv /tmp/imu-walk/csv/snow_omar_00.csv
r terrainlog dataset create imu-loo --segments window --split meta.user --folds 3
r terrainlog train --dataset imu-loo@1 --pipeline sailr-svm-puk
r "head -n -2 docs/walkthrough/imu-operators.yaml > /tmp/imu-walk/no-segments.yaml"
r "terrainlog ingest /tmp/imu-walk/csv --profile /tmp/imu-walk/no-segments.yaml --store /tmp/imu-walk/scratch2 --no-progress | tail -1"
r terrainlog dataset create imu-loo --segments window --split meta.operator --folds 3 --store /tmp/imu-walk/scratch2
r "terrainlog segment --kind window --param length_s=1.28 --param stride_s=0.64 --store /tmp/imu-walk/scratch2 | head -3"
r terrainlog dataset create imu-loo --segments window --split meta.operator --folds 3 --store /tmp/imu-walk/scratch2
r terrainlog labels taxonomy list --store /tmp/imu-walk/no-store-here
