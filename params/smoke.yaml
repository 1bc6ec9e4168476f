# A tiny sweep for the tests and a quick check of the set-up: `lfd sweep params/smoke.yaml` (about a minute).
# One task and seed, K in {auto, 2}: every notebook runs with few demos, small K and few rollouts.
name: smoke
notebooks: [01_demonstrations, 02_preprocessing, 03_gmm_encoding, 04_gmr_retrieval, 05_control_policy,
            06_generalization]
shared: [01_demonstrations, 02_preprocessing]
kernel: lfd
timeout: 300
parameters:
  n_demos: 4
  n_heldout: 1
  n_samples: 40
  k_min: 2
  k_max: 3
  n_folds: 2
  n_starts: 1
  n_wide: 1
  n_moving: 1
  more_sensors: [lidar]
grid:
  task: [task1]
  seed: [0]
  n_components: [auto, 2]
report:
  group_by: [task, n_components]
  columns:
    - {metric: 03_gmm_encoding.n_components, header: K}
    - {metric: 04_gmr_retrieval.heldout_rmse, header: "GMR RMSE held-out [m]"}
    - {metric: 05_control_policy.corr_v, header: corr v}
    - {metric: 06_generalization.success_rate, header: success}
  plots:
    - {metric: 06_generalization.success_rate, x: n_components, ylabel: closed-loop success rate,
       file: success_vs_k.png, x_metric: 03_gmm_encoding.n_components}
