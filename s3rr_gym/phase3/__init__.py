"""Phase 3: the reward regression.

:mod:`~s3rr_gym.phase3.regression` trains the ensemble of reward nets
(:class:`~s3rr_gym.reward.LearnedReward`) so that the learned return of snippets of
phase 1's trajectories matches the return phase 2's curve gives their level (eq. (4)
of the S3RR paper), with the survival offset for tasks that end early.
"""
