# Notebook 07 (the LASA handwriting dataset, time-driven GMR per shape) over K and seeds:
# `lfd sweep params/lasa.yaml` (results/lasa/), then `lfd report results/lasa`. Each run fits all 30 shapes
# (7 demos each, 200 samples per processed demo) and reports the medians over the 26 single-pattern shapes.
name: lasa
notebooks: [07_lasa]
kernel: lfd
timeout: 900             # s per cell: the first cell fits 30 shapes
run_name: "lasa-K{lasa_k}-s{seed}"
grid:
  lasa_k: [4, 6, 8, 10, 12]
  seed: [0, 1, 2]
report:
  group_by: [lasa_k]
  columns:
    - {metric: 07_lasa.median_rmse, header: "median RMSE [mm]"}
    - {metric: 07_lasa.median_swept_area, header: "median swept area [mm²]"}
    - {metric: 07_lasa.median_dtw, header: "median DTW [mm/point]"}
  plots:
    - {metric: 07_lasa.median_rmse, x: lasa_k, ylabel: "median position RMSE [mm]", file: rmse_vs_k.png}
