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
parameters:
  # Every K gets the full closed-loop evaluation, every policy on the same starts: 50 starts in the demo region,
  # 50 in the wider region around it, 10 with the moving obstacle, 50 with sensor noise and 10 with the moving
  # obstacle and noise (all starts of a condition run at once in one pybullet world).
  # next to the paper's time-driven policy, on the same starts (06_generalization.policies): GMR on the sensed state,
  # and the stable dynamical system distilled from the same model (the moving box tracked from the scan)
  more_policies: [state, stable]
  # every policy again on the same starts with a 360-degree lidar in place of the Kinect (06_generalization.sensors)
  more_sensors: [lidar]
  n_starts: 50
  n_wide: 50
  n_moving: 10
  n_noise: 50
  n_moving_noise: 10
  # every policy and the demonstrator from the whole free space too: the centre of every 0.5 m cell the robot fits
  # in, facing +x, +y, -x and -y (06_generalization.grid_success_rate: the share that reaches the goal)
  grid_spacing: 0.5
  grid_headings: 4
# Every other parameter is the pipeline's default (lfd.pipeline.parameters.DEFAULTS, the one place; the notebooks repeat
# them literally and a test checks they agree): 10 training + 3 held-out demos, 100 samples per processed demo,
# K by "cv" (held-out GMR error) over 2..12 with 10 folds (leave one demo out), the time-driven policy first.
grid:
  # Runs start in this order (axis by axis, the first axis slowest); re-runs start with the runs that took
  # longest last time. The report sorts by task and K whatever the order here.
  n_components: [10, 6, auto, 8, 4]
  task: [task1, task2]
  seed: [0, 1, 2]
report:
  # Rows: task, then K (whatever order the grid lists its axes in); mean ± std over the seeds.
  group_by: [task, n_components]
  # The README's headline: the paper's K on each map (6 and 10) and the automatic choice; summary.md has every K.
  headline:
    - {task: task1, n_components: 6}
    - {task: task2, n_components: 10}
    - {n_components: auto}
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
    - {metric: "06_generalization.conditions.noise/demo.success_rate", header: success (noise)}
    - {metric: "06_generalization.conditions.moving+noise/demo.success_rate", header: success (moving + noise)}
    - {metric: 06_generalization.policies.state.success_rate, header: state-driven success}
    - {metric: 06_generalization.policies.state.wide_success_rate, header: state-driven (wide)}
    - {metric: 06_generalization.policies.state.moving_success_rate, header: state-driven (moving)}
    - {metric: "06_generalization.policies.state.conditions.noise/demo.success_rate", header: state-driven (noise)}
    - {metric: "06_generalization.policies.state.conditions.moving+noise/demo.success_rate",
       header: state-driven (moving + noise)}
    - {metric: 06_generalization.policies.stable.success_rate, header: stable success}
    - {metric: 06_generalization.policies.stable.wide_success_rate, header: stable (wide)}
    - {metric: 06_generalization.policies.stable.moving_success_rate, header: stable (moving)}
    - {metric: "06_generalization.policies.stable.conditions.noise/demo.success_rate", header: stable (noise)}
    - {metric: "06_generalization.policies.stable.conditions.moving+noise/demo.success_rate",
       header: stable (moving + noise)}
    - {metric: 06_generalization.sensors.lidar.success_rate, header: success (lidar)}
    - {metric: 06_generalization.sensors.lidar.moving_success_rate, header: "success (moving, lidar)"}
    - {metric: "06_generalization.sensors.lidar.conditions.noise/demo.success_rate", header: "success (noise, lidar)"}
    - {metric: 06_generalization.sensors.lidar.policies.stable.success_rate, header: stable (lidar)}
    - {metric: 06_generalization.sensors.lidar.policies.stable.moving_success_rate, header: "stable (moving, lidar)"}
    - {metric: "06_generalization.sensors.lidar.policies.stable.conditions.noise/demo.success_rate",
       header: "stable (noise, lidar)"}
    - {metric: 06_generalization.pose_error_end, header: "pose error at the goal [m]"}
    - {metric: 06_generalization.grid_success_rate, header: success (free space)}
    - {metric: 06_generalization.policies.state.grid_success_rate, header: state-driven (free space)}
    - {metric: 06_generalization.policies.stable.grid_success_rate, header: stable (free space)}
    - {metric: 06_generalization.grid_reference_success_rate, header: demonstrator (free space)}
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
