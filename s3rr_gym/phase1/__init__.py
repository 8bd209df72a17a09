"""Phase 1: degraded policies and their rollouts, run as units of work.

A fit's phase 1 reads in one direction, bottom to top:

* :mod:`~s3rr_gym.phase1.dataset`: what phase 1 makes, the degraded trajectories
  (``DegradedTrajectory``, ``DegradationDataset``) and their file, ``dataset.npz``;
* :mod:`~s3rr_gym.phase1.airl`, :mod:`~s3rr_gym.phase1.noisy_airl`: one AIRL run
  (imitation + SB3 PPO), and SSRR's noisy-generator variant;
  :mod:`~s3rr_gym.phase1.airl_round` (the fast round) and
  :mod:`~s3rr_gym.phase1.vec_env` (the generator's vectorised env) under them;
* :mod:`~s3rr_gym.phase1.rollouts`: full-episode rollouts of a policy;
* :mod:`~s3rr_gym.phase1.levels`: the plain data of a degradation (``LevelSpec``,
  ``LevelResult``, ``DegradationContext``, ``DegradationOutput``) and
  :class:`~s3rr_gym.phase1.levels.LevelWork`, what :mod:`~s3rr_gym.phase1.degradation`
  needs from a degrader;
* :mod:`~s3rr_gym.phase1.serialize`: a unit's output as plain data (``pack`` / ``unpack``);
* :mod:`~s3rr_gym.phase1.checkpoint`: what identifies a fit's phase-1 arguments, and the
  on-disk checkpoint of finished units;
* :mod:`~s3rr_gym.phase1.executors`: running units in this process, in worker
  processes or on Ray;
* :mod:`~s3rr_gym.phase1.degradation`: :func:`~s3rr_gym.phase1.degradation.run_degradation`,
  which ties them together (``Degrader.degrade`` calls it).

The degraders themselves (:mod:`s3rr_gym.degraders`) sit on top of this package;
nothing here imports them.
"""
