# Notebook 09 over both families (issue 11): `lfd sweep params/new_layouts.yaml` (results/new_layouts/).
# 10 training layouts x 2 demonstrations per family; the closed loop on 20 new layouts x 2 starts, beside the
# world-frame GMM and the demonstrator; the learning curve on 10 new layouts. The issue's full evaluation
# (100 new layouts x 5 starts, with the GMM retrained per layout) is `lfd rollout --task FAMILY --layouts 100`,
# see the README.
name: new_layouts
notebooks: [09_new_layouts]
kernel: lfd
timeout: 3600
run_name: "{family}-s{seed}"
parameters:
  n_layouts: 10
  n_per_layout: 2
  n_samples: 100
  tp_components: auto
  test_seed: 1
  n_test_layouts: 20
  layout_starts: 2
  relearn: "off"
  curve_layouts: [2, 5, 10]
  curve_test_layouts: 10
grid:
  family: [task2_family, task1_family]
  seed: [0]
report:
  group_by: [family]
  columns:
    - {metric: 09_new_layouts.n_components, header: K}
    - {metric: 09_new_layouts.success_rate, header: success (TP-GMM)}
    - {metric: 09_new_layouts.collisions, header: collisions (TP-GMM)}
    - {metric: 09_new_layouts.world_success_rate, header: success (world-frame GMM)}
    - {metric: 09_new_layouts.demonstrator_success_rate, header: success (demonstrator)}
    - {metric: 09_new_layouts.min_clearance, header: "min clearance [m]"}
    - {metric: 09_new_layouts.path_ratio, header: path / demonstrator's}
