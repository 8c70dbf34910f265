#!/usr/bin/env bash
# End-to-end pipeline run on SYNTHETIC data with the TINY model: shows the loss decreasing,
# an interrupted run resuming, the ControlNet stage, one distillation stage and the export.
# Not a trained motion prior. Outputs under training/runs/demo (git-ignored).
set -euo pipefail
cd "$(dirname "$0")"
PY=${PY:-../.venv/bin/python}
R=runs/demo
mkdir -p $R
$PY -m dip_train.data --out $R/syn.npz --clips 256
common=(--data $R/syn.npz --model tiny --batch 16 --lr 1e-3 --ckpt-every 100)
$PY -m dip_train.train "${common[@]}" --run $R/base --steps 400 --stop-at 200   # interrupted
$PY -m dip_train.train "${common[@]}" --run $R/base --steps 400                 # resumes at 200
$PY -m dip_train.train "${common[@]}" --run $R/control --stage control --steps 100 \
    --init $R/base/ckpt_00000400.npz
$PY -m dip_train.distill --data $R/syn.npz --teacher $R/control/ckpt_00000100.npz --run $R/distill \
    --from-steps 16 --to-steps 8 --steps 50 --batch 8 --schedule-out $R/student_schedule.json
$PY -m dip_train.export --ckpt $R/distill/n8/ckpt_00000050.npz --config $R/distill/n8/config.json \
    --out $R/onnx --name student --batches 1
echo "loss (base):"; sed -n '1p;2p;20p;21p;40p;$p' $R/base/loss.csv
