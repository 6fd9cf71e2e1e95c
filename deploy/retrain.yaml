# An example retrain config for BorealTC-like husky logs: `terrainlog retrain --config
# retrain.yaml`. Every key is described in docs/retraining.md.
name: terrain                   # the model's name (models list|show|promote|rollback NAME)
dataset:                        # the options of `terrainlog dataset create`
  name: terrain                 # default: the model's name
  segments: window
  filters: ["purity>=0.9", "channels has imu"]
  labels: latest                # human and source labels; model suggestions never train
  split: run                    # run-wise folds: a run is never on both sides
  folds: 5
  seed: 0
  channels: [imu, wheels]
candidates:                     # trained on every new dataset version
  - pipeline: alof-adaboost
    calibrate: isotonic         # confidences mean what they say (ECE 0.036 on BorealTC)
  - pipeline: minirocket
    params: {n_kernels: 840}
    calibrate: isotonic         # ECE 0.037 (uncalibrated: 0.335); docs/learned-models.md
promotion:
  metric: macro_f1              # or accuracy (pooled out-of-fold)
  margin: 0.01                  # a challenger must beat the champion by more than this
  refresh: true                 # a kept champion is refitted on the new version
predict: true                   # the current model labels the segments after a change
allow_untestable: false         # as `train --allow-untestable`
reports: reports                # relative to this file (default: STORE/reports/retrain)
hooks:                          # shell commands; TERRAINLOG_RETRAIN_* variables describe it
  on_promotion: 'echo "promoted $TERRAINLOG_RETRAIN_RUN: $TERRAINLOG_RETRAIN_MESSAGE"'
  on_failure: 'echo "retrain failed: $TERRAINLOG_RETRAIN_ERROR" >&2'
