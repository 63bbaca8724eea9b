#!/usr/bin/env bash
# Rebuild the shipped models (acdc_edge/models/) from a trained lite checkpoint.
#
#   models/build_shipped.sh CHECKPOINT TRAIN_DATA TEST_DATA [TEST_SPLIT]
#
# CHECKPOINT  an AcdcNet 'lite' checkpoint (e.g. runs/lite/best.pt)
# TRAIN_DATA  the dataset it trained on: parity and int8 calibration frames come from it
# TEST_DATA   held-out simulator sequences (never trained on, e.g. `acdc-edge synth
#             --seed 999`): both cards' metrics and the int8 drop are measured on them
# TEST_SPLIT  optional split of TEST_DATA's splits.json (default: all its sequences)
set -euo pipefail
cd "$(dirname "$0")/.."
ckpt=$1 train=$2 test=$3 split=${4:-}
py=.venv/bin/python
out=${OUT_DIR:-acdc_edge/models}
split_args=()
[ -n "$split" ] && split_args=(--eval-split "$split")
$py -m acdc_export.cli onnx --checkpoint "$ckpt" --out "$out/acdc-lite.onnx" \
    --data "$train" --parity-frames 4 --eval-data "$test" --eval-frames 40 "${split_args[@]}"
$py -m acdc_export.cli quantize --model "$out/acdc-lite.onnx" --out "$out/acdc-lite-int8.onnx" \
    --data "$train" --calib-frames 32 --eval-data "$test" --eval-frames 40 "${split_args[@]}"
ls -la "$out"
