# Notebook 08 (stable dynamical systems on the LASA handwriting set), the LASA table of docs/notes/lasa-benchmark.md:
# `lfd sweep params/lasa_stability.yaml` (results/lasa_stability/), then `lfd report results/lasa_stability`.
# One run: all 30 shapes, 7 demonstrations and 100 random starts each, every method judged by one rule
# (lasa_benchmark.HORIZON, REACH_TOLERANCE, WORKSPACE_MARGIN) and every field integrated by the same plain RK4 at
# the same step; CLF-DM's projecting integrator is a row apart. The run folder's lasa_table.md is the table.
name: lasa_stability
notebooks: [08_lasa_stability]
kernel: lfd
timeout: 14400           # s per cell: the benchmark's cell fits and integrates 7 methods on 30 shapes
run_name: "lasa-stability-s{seed}"
parameters:
  methods: [time_gmr, state_gmr, gmr, seds, lpv, clf_dm, dmp]
grid:
  seed: [0]
report:
  columns:
    - {metric: 08_lasa_stability.summary.clf_dm.median_swept_area, header: "CLF-DM median swept area [mm²]"}
    - {metric: 08_lasa_stability.summary.state_gmr.median_swept_area, header: "state GMR median swept area [mm²]"}
    - {metric: 08_lasa_stability.summary.clf_dm.median_area_ratio, header: "CLF-DM / state GMR area (median per shape)"}
    - {metric: 08_lasa_stability.all_shapes.clf_dm.min_random_unprojected,
       header: "CLF-DM random starts home, plain RK4 (worst shape)"}
    - {metric: 08_lasa_stability.all_shapes.clf_dm.shapes_all_reach, header: "CLF-DM shapes all home, plain RK4"}
    - {metric: 08_lasa_stability.all_shapes.clf_dm_projected.mean_pulled_steps,
       header: "projected: steps pulled"}
    - {metric: 08_lasa_stability.all_shapes.seds.shapes_all_reach, header: "SEDS shapes all home"}
    - {metric: 08_lasa_stability.all_shapes.lpv.shapes_all_reach, header: "LPV-DS shapes all home"}
