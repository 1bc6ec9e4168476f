# The default sweep, the README's main command: `lfd sweep params/paper.yaml` (results/paper/).
# Both tasks, seeds 0-2, K in {auto, 4, 6, 8, 10}: 30 runs. Demonstrations and preprocessing (01, 02) depend only
# on the task and seed, so they run once per (task, seed) under results/paper/_cache/ and every K reuses them.
name: paper
notebooks: [01_demonstrations, 02_preprocessing, 03_gmm_encoding, 04_gmr_retrieval, 05_control_policy,
            06_generalization]
shared: [01_demonstrations, 02_preprocessing]
kernel: lfd              # registered by the set-up command (python -m ipykernel install --sys-prefix --name lfd)
timeout: 900             # s per cell
reuse_kernel: true       # one kernel per run; its namespace is reset between notebooks
run_name: "{task}-K{n_components}-s{seed}"
# Every other parameter is the pipeline's default (lfd.pipeline.DEFAULTS, the one place; the notebooks repeat
# them literally and a test checks they agree): 10 training + 3 held-out demos, 100 samples per processed demo,
# K by "cv" (held-out GMR error) over 2..12 with 10 folds (leave one demo out), 10 + 10 + 5 closed-loop starts
# (demo region, wider region, moving obstacle).
grid:
  # Runs start in this order (axis by axis, the first axis slowest): the paper's K first, whose full evaluation
  # (below) is the longest, so that no long run starts last and leaves a worker idle. Re-runs start with the
  # runs that took longest last time. The report sorts by task and K whatever the order here.
  n_components: [10, 6, auto, 8, 4]
  task: [task1, task2]
  seed: [0, 1, 2]
overrides:
  # The paper's K (6 for task 1, 10 for task 2) gets the full evaluation: 50 + 50 new starts and 10 with the
  # moving obstacle. The other K get 10 + 10 + 5, which keeps the sweep within 10 minutes on 2 cores; their
  # success rates are therefore coarser (steps of 10 %).
  - when: {task: task1, n_components: 6}
    set: {n_starts: 50, n_wide: 50, n_moving: 10}
  - when: {task: task2, n_components: 10}
    set: {n_starts: 50, n_wide: 50, n_moving: 10}
report:
  # Rows: task, then K (whatever order the grid lists its axes in); mean ± std over the seeds.
  group_by: [task, n_components]
  columns:
    - {metric: 03_gmm_encoding.score, header: CV/BIC score}
    - {metric: 03_gmm_encoding.n_components, header: K}
    - {metric: 04_gmr_retrieval.heldout_rmse, header: "GMR RMSE held-out [m]"}
    - {metric: 05_control_policy.dtw_v, header: DTW v}
    - {metric: 05_control_policy.dtw_omega, header: DTW ω}
    - {metric: 05_control_policy.corr_v, header: corr v}
    - {metric: 05_control_policy.corr_omega, header: corr ω}
    - {metric: 06_generalization.success_rate, header: success}
    - {metric: 06_generalization.wide_success_rate, header: success (wide)}
    - {metric: 06_generalization.moving_success_rate, header: success (moving)}
    - {metric: 06_generalization.min_clearance, header: "min clearance [m]"}
    - {metric: 06_generalization.path_length, header: "path length [m]"}
    - {metric: 06_generalization.relative_path_length, header: path / demonstrator's}
    - {metric: 06_generalization.time_to_goal, header: "time to goal [s]"}
  plots:
    # "auto" is drawn as a star at the mean K it chose.
    - {metric: 03_gmm_encoding.score, x: n_components, ylabel: model-selection score, file: score_vs_k.png,
       x_metric: 03_gmm_encoding.n_components}
    - {metric: 06_generalization.success_rate, x: n_components, ylabel: closed-loop success rate,
       file: success_vs_k.png, x_metric: 03_gmm_encoding.n_components}
