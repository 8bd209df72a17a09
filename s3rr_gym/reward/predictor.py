"""The fast numpy predictor of a learned reward, for per-step use in the wrappers.

:meth:`s3rr_gym.reward.LearnedReward.numpy_predictor` builds one from the current
weights; it reads them through :class:`RewardWeights`, so this module does not
depend on the ensemble's module.
"""

from __future__ import annotations

from typing import Any, Callable, Protocol, Sequence

import numpy as np
import torch as th
from torch import nn

from s3rr_gym.errors import SpaceMismatchError


class RewardWeights(Protocol):
    """What :class:`NumpyRewardPredictor` reads from a reward (a ``LearnedReward``)."""

    use_actions: bool
    in_size: int
    negative_slope: float
    input_mean: th.Tensor
    input_std: th.Tensor
    members: Sequence[nn.Sequential]
    inputs: Callable[[Any, Any, Any], np.ndarray]


class _SingleThreadedBlas:
    """Run numpy's OpenBLAS on one thread for the duration of a small product.

    A wrapper's batch (a few envs × 256 units) is far too small to split across
    threads, and when the other cores are busy (the RL update, other envs) OpenBLAS's
    threads wait on each other: with one core busy, a batch of 8 rewards took about
    three times as long with 2 BLAS threads as with 1. The previous thread count is
    restored on exit, so nothing outlasts the call. A BLAS other than OpenBLAS (or
    none found) is left alone.
    """

    def __init__(self) -> None:
        self._ready = False
        self._get = self._set = None

    def _find(self) -> None:
        self._ready = True
        try:
            import ctypes

            from threadpoolctl import threadpool_info
        except ImportError:
            return
        for lib in threadpool_info():
            if lib.get("internal_api") != "openblas" or "numpy" not in str(lib.get("filepath", "")):
                continue
            try:
                dll = ctypes.CDLL(lib["filepath"])
            except OSError:
                return
            for prefix in ("openblas", "scipy_openblas"):
                for suffix in ("", "64_"):
                    get = getattr(dll, f"{prefix}_get_num_threads{suffix}", None)
                    set_ = getattr(dll, f"{prefix}_set_num_threads{suffix}", None)
                    if get is not None and set_ is not None:
                        self._get, self._set = get, set_
                        return

    def __enter__(self) -> None:
        if not self._ready:
            self._find()
        if self._set is not None:
            self._old = self._get()
            if self._old != 1:
                self._set(1)

    def __exit__(self, *exc: Any) -> None:
        if self._set is not None and self._old != 1:
            self._set(self._old)


_single_threaded_blas = _SingleThreadedBlas()


#: Weights below this magnitude are zeroed in the numpy predictor (see regression.TINY).
_TINY = 1e-20


def _batch1_kernel(x1, first, stacked, w_last, hidden, views):
    """The batch-1 forward pass as a closure over preallocated arrays.

    Per call: one copy of the input (cast to float32 into ``x1``), one product per
    layer (the middle ones a single batched ``matmul`` over the members), one in-place
    ReLU per hidden layer (against a zero array) and the final dot; the arrays and functions are bound as
    locals, so no attribute is looked up per step.
    """
    dot, maximum, matmul = np.dot, np.maximum, np.matmul
    x_in = x1[:-1]
    h0 = hidden[0]
    h_last = hidden[-1]
    # ReLU against a preallocated zero array: half the cost of a scalar 0 (whose
    # conversion and broadcast dominate a 771-element maximum)
    zeros = [np.zeros_like(h) for h in hidden]
    zero0 = zeros[0]
    middle = [(views[i], w, views[i + 1], hidden[i + 1], zeros[i + 1]) for i, w in enumerate(stacked)]

    if len(middle) == 1:  # the default 2 hidden layers: unrolled
        v_in, w_mid, v_out, h_out, zero_out = middle[0]

        def one(x):
            try:
                x_in[...] = x
            except ValueError:
                x_in[...] = np.ravel(x)
            dot(x1, first, out=h0)
            maximum(h0, zero0, out=h0)
            matmul(v_in, w_mid, out=v_out)
            maximum(h_out, zero_out, out=h_out)
            return float(dot(h_last, w_last))
    else:  # 3 or more hidden layers: the loop (and a plain ravel of the input) is cheap beside them

        def one(x):
            x_in[...] = np.ravel(x)
            dot(x1, first, out=h0)
            maximum(h0, zero0, out=h0)
            for v_in, w_mid, v_out, h_out, zero_out in middle:
                matmul(v_in, w_mid, out=v_out)
                maximum(h_out, zero_out, out=h_out)
            return float(dot(h_last, w_last))

    return one


class NumpyRewardPredictor:
    """A numpy copy of a :class:`LearnedReward`'s weights for per-step use.

    torch's per-call overhead dominates a small MLP at batch 1 (more than the MuJoCo
    step itself; docs/design.md section 5); the same maths in numpy float32 costs far
    less (the wrappers' overhead per step: ``benchmarks/results/overhead.json``). The input standardisation is folded
    into the first layer, the members' first layers are fused into one matrix and
    their last layers into one vector (the ensemble mean is linear); only the middle
    layers run per member. Batch 1 (one env step) takes a path with preallocated
    buffers.
    """

    def __init__(self, reward: RewardWeights):
        self.use_actions = reward.use_actions
        self.negative_slope = float(getattr(reward, "negative_slope", 0.0))  # 0: ReLU
        self.inputs = reward.inputs
        mean = reward.input_mean.detach().cpu().numpy().astype(np.float64)
        std = reward.input_std.detach().cpu().numpy().astype(np.float64)
        layers = [[m for m in member if isinstance(m, nn.Linear)] for member in reward.members]
        m_count = len(layers)
        self.n_members = m_count
        self.in_size = reward.in_size

        def w(layer):
            return layer.weight.detach().cpu().numpy().astype(np.float64).T

        def b(layer):
            return layer.bias.detach().cpu().numpy().astype(np.float64)

        # (x - m)/s @ W + b  =  x @ (W/s) + (b - (m/s) @ W)
        self.linear = len(layers[0]) == 1
        if self.linear:
            # no hidden layer: the first layer is the last, with no ReLU, and the
            # ensemble mean of linear maps is one linear map
            w_mean = np.mean([w(ls[0])[:, 0] for ls in layers], axis=0)
            self.w_lin = (w_mean / std).astype(np.float32)
            self.b_lin = float(np.mean([b(ls[0])[0] for ls in layers]) - (mean / std) @ w_mean)
            self.widths, self.middle = [], []
            return
        w0 = np.concatenate([w(ls[0]) for ls in layers], axis=1)
        b0 = np.concatenate([b(ls[0]) for ls in layers])
        self.w0 = np.ascontiguousarray(w0 / std[:, None], dtype=np.float32)
        self.b0 = (b0 - (mean / std) @ w0).astype(np.float32)
        self.widths = [ls[0].out_features for ls in layers[:1]] + [
            layers[0][i].out_features for i in range(1, len(layers[0]) - 1)
        ]
        # middle layers: per member, kept as (W, b) pairs
        self.middle = [
            [(np.ascontiguousarray(w(ls[i]), dtype=np.float32), b(ls[i]).astype(np.float32)) for ls in layers]
            for i in range(1, len(layers[0]) - 1)
        ]
        # last layer: mean_m (h_m . v_m + c_m) = h_flat . (v_flat / M) + mean(c)
        self.w_last = (np.concatenate([w(ls[-1])[:, 0] for ls in layers]) / m_count).astype(np.float32)
        self.b_last = float(np.mean([b(ls[-1])[0] for ls in layers]))
        # numpy has no flush-to-zero mode: a subnormal weight (a reward regressed before
        # phase 3 zeroed them) makes every product it enters far slower on x86
        for a in [self.w0, self.b0, self.w_last] + [t for layer in self.middle for pair in layer for t in pair]:
            a[np.abs(a) < _TINY] = 0.0
        self._build_stacked(m_count)
        if self.negative_slope:
            # leaky units: one row takes the small-batch path (the batch-1 kernel's in-place
            # ReLU against zeros is for ReLU nets, the default); slower per step
            self._one = self._one_stacked
            self.batch1_weights = None
        else:
            self._build_single(m_count)

    def _build_single(self, m_count: int) -> None:
        """Batch-1 form: the ensemble stacked, every bias folded into its matrix.

        The input gets a trailing 1 and each member's hidden block a unit that is
        always 1 (zero weights, bias 1, unchanged by ReLU), so a layer is one native
        product and one in-place ReLU: at batch 1 per-call overhead, not arithmetic,
        dominates once the weights are streamed. The first layer is one
        ``(in + 1, M * (w + 1))`` matrix; each middle layer is the members' matrices
        stacked into one ``(M, w_in + 1, w_out + 1)`` array, multiplied in one batched
        ``matmul``; the last layer is one dot with the members' last weights over M
        (their biases ride on the constant units). Measured against one native product
        over the same weights in ``benchmarks/overhead.py`` (``batch1_floor``).
        """
        d = self.w0.shape[0]
        x1 = np.ones(d + 1, dtype=np.float32)
        first = np.zeros((d + 1, m_count * (self.widths[0] + 1)), dtype=np.float32)
        width = self.widths[0]
        for m in range(m_count):
            cols = slice(m * (width + 1), m * (width + 1) + width)
            first[:d, cols] = self.w0[:, m * width:(m + 1) * width]
            first[d, cols] = self.b0[m * width:(m + 1) * width]
            first[d, m * (width + 1) + width] = 1.0
        stacked = []
        for layer_i in range(1, len(self.widths)):
            width_in, width = self.widths[layer_i - 1], self.widths[layer_i]
            w = np.zeros((m_count, width_in + 1, width + 1), dtype=np.float32)
            for m, (wm, bm) in enumerate(self.middle[layer_i - 1]):
                w[m, :width_in, :width] = wm
                w[m, width_in, :width] = bm
                w[m, width_in, width] = 1.0
            stacked.append(w)
        last_width = self.widths[-1]
        w_last = np.zeros(m_count * (last_width + 1), dtype=np.float32)
        for m in range(m_count):
            w_last[m * (last_width + 1):m * (last_width + 1) + last_width] = (
                self.w_last[m * last_width:(m + 1) * last_width]
            )
        # the constant units carry the mean of the last biases
        w_last[last_width::last_width + 1] = self.b_last / m_count
        # one flat buffer per hidden layer, and its (M, 1, w + 1) view for the batched product
        hidden = [np.empty(m_count * (w + 1), dtype=np.float32) for w in self.widths]
        views = [h.reshape(m_count, 1, -1) for h in hidden]
        self._first1, self._stacked1, self._w_last1 = first, stacked, w_last
        self._x1, self._h1 = x1, hidden
        self.batch1_weights = first.size + sum(w.size for w in stacked) + w_last.size
        self._one = _batch1_kernel(x1, first, stacked, w_last, hidden, views)

    def _build_stacked(self, m_count: int) -> None:
        """Small-batch form (the vec wrapper's 2-256 rows): every layer of all members as
        one batched ``matmul`` over ``(M, rows, width)`` activations, so a call costs a
        few numpy calls whatever the ensemble size (not one product per member)."""
        d, w0 = self.w0.shape[0], self.widths[0]
        self._s_w0 = np.ascontiguousarray(self.w0.reshape(d, m_count, w0).transpose(1, 0, 2))
        self._s_b0 = self.b0.reshape(m_count, 1, w0).copy()
        self._s_mid = [(np.stack([wm for wm, _ in layer]), np.stack([bm for _, bm in layer])[:, None, :])
                       for layer in self.middle]
        self._s_last = (self.w_last.reshape(m_count, self.widths[-1], 1)).copy()

    def _act(self, h: np.ndarray) -> None:
        """The hidden units' activation, in place: ReLU, or leaky ReLU (max(h, slope h))."""
        np.maximum(h, h * self.negative_slope if self.negative_slope else 0.0, out=h)

    def _one_stacked(self, x: np.ndarray) -> float:
        return float(self._stacked(np.asarray(x, dtype=np.float32).reshape(1, self.in_size))[0])

    def _stacked(self, x: np.ndarray) -> np.ndarray:
        h = np.matmul(x, self._s_w0)  # (M, n, w): x broadcast over the members
        h += self._s_b0
        self._act(h)
        for wm, bm in self._s_mid:
            h = np.matmul(h, wm)
            h += bm
            self._act(h)
        r = np.matmul(h, self._s_last)  # (M, n, 1); the last weights are already over M
        return r.sum(axis=0, dtype=np.float64)[:, 0] + self.b_last

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Ensemble-mean reward ``(n,)`` (float64) of raw input rows ``x``."""
        x = np.asarray(x, dtype=np.float32)
        if x.ndim != 2 or x.shape[1] != self.in_size:
            raise SpaceMismatchError(
                f"the reward's input rows have width {self.in_size}, got an array of shape {x.shape}; "
                "build them with .inputs(obs, acts, next_obs)"
            )
        if self.linear:
            return (x @ self.w_lin).astype(np.float64) + self.b_lin
        if len(x) == 1:
            return np.array([self._one(x[0])])
        if len(x) > 256:  # large batches (offline scoring) may use every BLAS thread
            return self._batch(x)
        with _single_threaded_blas:
            return self._stacked(x)

    def _batch(self, x: np.ndarray) -> np.ndarray:
        h = x @ self.w0
        h += self.b0
        self._act(h)
        for li, layer in enumerate(self.middle):
            width_in, width_out = self.widths[li], self.widths[li + 1]
            nxt = np.empty((len(x), self.n_members * width_out), dtype=np.float32)
            for m, (wm, bm) in enumerate(layer):
                out = h[:, m * width_in:(m + 1) * width_in] @ wm
                out += bm
                nxt[:, m * width_out:(m + 1) * width_out] = out
            self._act(nxt)
            h = nxt
        return (h @ self.w_last).astype(np.float64) + self.b_last

    def single(self, x: np.ndarray) -> float:
        """The reward of one raw input row (``in_size`` values, any float dtype), as a float.

        The per-step path of :class:`~s3rr_gym.wrappers.LearnedRewardWrapper`: no checks
        beyond numpy's own (a row of the wrong size raises ``ValueError``).
        """
        if self.linear:
            return float(np.dot(np.asarray(x, dtype=np.float32).ravel(), self.w_lin)) + self.b_lin
        return self._one(x)

    def batch1(self) -> Callable[[np.ndarray], float]:
        """The fastest callable for one raw input row: ``f(row) -> float``, as
        :meth:`single` without its Python frame (what the wrapper calls each step)."""
        return self.single if self.linear else self._one

    def predict(self, obs: Any, acts: Any, next_obs: Any) -> np.ndarray:
        return self(self.inputs(obs, acts, next_obs))
