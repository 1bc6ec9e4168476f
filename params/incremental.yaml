# Notebook 10 (incremental learning) over five seeds: `lfd sweep params/incremental.yaml` (results/incremental/),
# then `lfd report results/incremental` for the means over seeds. Each run records 13 + 5 demonstrations on task 1,
# grows the model one demonstration at a time in 3 orders against batch refits, and moves the box. Log-likelihoods
# are over the columns that are not an exact function of others (the goal delta repeats the position).
name: incremental
notebooks: [10_incremental]
kernel: lfd
timeout: 3600            # s per cell: the closed-loop cells run a few hundred rollouts
run_name: "{task}-s{seed}"
parameters:
  n_starts: 20           # closed-loop starts per model and map (success in steps of 5 %)
grid:
  task: [task1]
  seed: [0, 1, 2, 3, 4]
report:
  group_by: [task]
  columns:
    - {metric: 10_incremental.n_components, header: K}
    - {metric: 10_incremental.loglik, header: "held-out log-lik (grown) [nats/row]"}
    - {metric: 10_incremental.batch_loglik, header: "held-out log-lik (batch) [nats/row]"}
    - {metric: 10_incremental.loglik_delta_max, header: "max abs Δ log-lik [nats/row]"}
    - {metric: 10_incremental.loglik_rel_max, header: "max abs Δ log-lik / batch"}
    - {metric: 10_incremental.order_spread_loglik, header: "order spread log-lik"}
    - {metric: 10_incremental.rmse, header: "GMR RMSE grown [m]"}
    - {metric: 10_incremental.batch_rmse, header: "GMR RMSE batch [m]"}
    - {metric: 10_incremental.rmse_rel_max, header: "max abs Δ RMSE / batch"}
    - {metric: 10_incremental.order_spread_rmse, header: "order spread RMSE"}
    - {metric: 10_incremental.success, header: success grown}
    - {metric: 10_incremental.batch_success, header: success batch}
    - {metric: 10_incremental.old_model_success_new, header: old model on the new map}
    - {metric: 10_incremental.batch_new_success, header: batch on the new demos}
    - {metric: 10_incremental.final_success_new_1, header: "new map, forgetting off"}
    - {metric: 10_incremental.final_success_old_1, header: "old map, forgetting off"}
    - {metric: 10_incremental.final_success_new_0_001, header: "new map, forgetting 0.001 on novelty"}
    - {metric: 10_incremental.final_success_old_0_001, header: "old map, forgetting 0.001 on novelty"}
