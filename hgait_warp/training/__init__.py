"""Training: the hierarchical PPO runner, its run folder, and the controller it produces.

``learners`` builds a spec's two PPO learners, ``runner`` runs them at their rates with the curriculum
(``rollout_stats`` sums what each rollout logs),
``train`` owns the run folder, checkpoints and signals, ``checkpoint``/``run_lock`` the files,
``logger`` the display and logs, ``distributed`` the multi-GPU glue, ``export``/``onnx_export``/
``controller_file`` the deployable controller, ``rsl_rl_env`` the rsl_rl VecEnv.
"""
