"""Phase 2: the degradation-performance curve.

:mod:`~s3rr_gym.phase2.curve` fits how the demos' performance falls with the noise
level eta, from phase 1's levels and their returns under the reference reward: the
sigmoid of [SSRR] eq. (3) by default (``CurveConfig``), with the checks that say when
the levels do not fall with eta and the fit falls back to a straight line. It is
numbers in, numbers out (config and errors only), so ``degrader="auto"`` can judge its
candidates with the curve this phase would fit.
"""
