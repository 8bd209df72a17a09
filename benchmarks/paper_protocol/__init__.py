"""The S3RR paper's Table 1 / Table 2 protocol (run it with ``benchmarks/protocol.py``).

Modules, in the order of a run:

* :mod:`.profiles`: the paper's numbers, the envs, the budgets of each profile;
* :mod:`.data`: stage 1, the demos and the held-out set (PPO on the true reward
  through :func:`s3rr_gym.agents.train_ppo`), cached as ``.npz``;
* :mod:`.cells`: stage 2, one Table-1 cell (a fit, saved with :mod:`s3rr_gym.run_folder`,
  and its correlations), and stage 3, a Table-2 policy on a learned reward;
* :mod:`.runner`: the process pool that runs the stages in dependency order and keeps
  ``results.json`` up to date;
* :mod:`.report`: ``results.md``, our numbers beside the paper's.
"""
