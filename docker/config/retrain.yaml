# The retrain config of docker/compose.yaml's `retrain` service, mounted read-only at
# /config/retrain.yaml. Every key is described in docs/retraining.md; this is
# deploy/retrain.yaml without `reports:`, so that the reports land on the store volume
# (/store/reports/retrain) and not beside this read-only file.
name: terrain
dataset:
  name: terrain
  segments: window
  filters: ["purity>=0.9", "channels has imu"]
  labels: latest
  split: run
  folds: 5
  seed: 0
  channels: [imu, wheels]
candidates:
  - pipeline: alof-adaboost
    calibrate: isotonic
  - pipeline: minirocket
    params: {n_kernels: 840}
    calibrate: isotonic
promotion:
  metric: macro_f1
  margin: 0.01
  refresh: true
predict: true
allow_untestable: false
hooks:                          # their output goes to the container's log
  on_promotion: 'echo "promoted $TERRAINLOG_RETRAIN_RUN: $TERRAINLOG_RETRAIN_MESSAGE"'
  on_failure: 'echo "retrain failed: $TERRAINLOG_RETRAIN_ERROR" >&2'
