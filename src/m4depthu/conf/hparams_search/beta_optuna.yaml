# @package _global_
# python train.py hparams_search=beta_optuna        (needs the sweeper: pip install -e ".[optuna]")
# Optuna's TPE sampler chooses loss.beta, the weight of the uncertainty loss's log term, to minimise
# what train.py returns: the best value of the monitored validation metric
# (callbacks.model_checkpoint.monitor; lower is better). Every trial is a job of the multirun,
# outputs/<task>/multiruns/<time>/<n>_loss.beta=<value>/; the best trial is written to
# optimization_results.yaml in the multirun folder. Fewer trials: hydra.sweeper.n_trials=8.
defaults:
  - override /hydra/sweeper: optuna

hydra:
  mode: MULTIRUN  # no -m needed
  sweeper:
    direction: minimize
    study_name: beta
    storage: null  # in memory; e.g. sqlite:///beta.db to resume a study
    n_trials: 20
    n_jobs: 1
    sampler:
      _target_: optuna.samplers.TPESampler
      seed: ${seed}
      n_startup_trials: 6  # random trials before TPE models the results
    params:
      # the reference code's 0.05 and the paper's 0.02 lie inside; log scale: a factor counts, not a difference
      loss.beta: tag(log, interval(0.005, 0.5))
  # optuna 2.10 imports alembic, whose plugins announce themselves at INFO on Hydra's own log
  hydra_logging:
    loggers:
      alembic:
        level: WARNING
