"""Shared machinery of the degraders that train one AIRL run per level.

``demo_reduction``, ``model_capacity`` and ``weight_sparsity`` differ only in what they
change in a level's AIRL run (the demos it sees, its network sizes, its optimiser).
:class:`MultiRunDegrader` runs such a level (AIRL, then stochastic rollouts of its
policy) and picks the reference reward that scores every level.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
from imitation.data.types import Trajectory

from s3rr_gym.degraders.base import AIRL_BASE_KEY, AIRL_SALT, DegradationContext, Degrader, LevelResult, LevelSpec
from s3rr_gym.errors import ConfigError
from s3rr_gym.phase1.airl import AIRLRun, Generator, ReferenceReward, train_airl_shared
from s3rr_gym.phase1.levels import DegradationOutput
from s3rr_gym.phase1.rollouts import random_episodes

ReferenceFn = Callable[[Sequence[LevelResult]], Union[ReferenceReward, Tuple[ReferenceReward, str]]]
ReferenceOption = Union[str, ReferenceReward, ReferenceFn]
"""``"lowest_eta"``, a fixed :class:`~s3rr_gym.phase1.airl.ReferenceReward`, or a callable
``fn(level_results) -> ReferenceReward | (ReferenceReward, description)``."""

#: Salt of the seed every level's fine-tuning run shares (common random numbers).
_FINETUNE_SALT = 2
#: ``"finetune"``: one base AIRL run, then each level continues it under its degradation;
#: ``"scratch"``: the paper's, one fresh AIRL run per level.
PROCEDURES = ("finetune", "scratch")
#: With ``procedure="finetune"`` and no ``finetune_timesteps``: each level continues the
#: base run for this share of ``AIRLConfig.total_timesteps`` (whole rounds, at least one).
DEFAULT_FINETUNE_SHARE = 0.25
#: With ``random_level=True``: the degrader's own levels map to η × this, and a level of
#: uniform-random actions takes η = 1.
RANDOM_LEVEL_SQUEEZE = 0.8
#: Salt of the rollout seeds of a level's crossed copies (``cross_noise``), + the ε's index.
_CROSS_SALT = 100
#: ``cross_noise=True``: the ε of the crossed copies (benchmarks/degradation_design.py's).
DEFAULT_CROSS_NOISE = (0.3, 0.55, 0.9)


#: ``cross_order``: how the levels' η are set once they are crossed with noise.
CROSS_ORDERS = ("auto", "reference", "formula")
#: ``cross_order="auto"``: the reference reward orders the levels when it agrees with the
#: order they have by construction on at least this share of the pairs that have one.
#: Set on 18 fits of benchmarks/results/degradation_design/cross_noise_*.json, where the
#: agreement fell in two groups; benchmarks/results/cross_order_guard.json checks it on
#: every stored crossed design (docs/degraders.md).
CROSS_ORDER_MIN_AGREEMENT = 0.75


def crossed_eta(eta: float, epsilon: float) -> float:
    """η of a level's policy played ε-greedy: ``1 − (1 − η)(1 − ε)``, the chance that a
    step is degraded if the level's degradation and the noise were independent coins.

    Example:
        >>> round(crossed_eta(0.2, 0.5), 3)
        0.6
    """
    return round(1.0 - (1.0 - float(eta)) * (1.0 - float(epsilon)), 12)  # 0.3, not 0.30000000000000004


def check_cross_noise(value: Any) -> Tuple[float, ...]:
    """A ``cross_noise=`` option: ``()``/``False`` (off), ``True`` (:data:`DEFAULT_CROSS_NOISE`)
    or distinct ε in (0, 1), returned sorted."""
    if value is False or value is None:
        return ()
    if value is True:
        return DEFAULT_CROSS_NOISE
    accepted = "True, False, or a list of distinct numbers in (0, 1), e.g. [0.3, 0.55, 0.9]"
    if isinstance(value, (str, bytes, Mapping)):
        raise ConfigError(f"cross_noise must be {accepted}; got {value!r}")
    try:
        eps = tuple(value)
    except TypeError as exc:
        raise ConfigError(f"cross_noise must be {accepted}; got {value!r}") from exc
    if any(isinstance(e, (bool, np.bool_)) or not isinstance(e, (int, float, np.integer, np.floating)) for e in eps):
        raise ConfigError(f"cross_noise must be {accepted}; got {value!r}")
    eps = tuple(float(e) for e in eps)
    if any(not 0.0 < e < 1.0 for e in eps) or len(set(eps)) != len(eps):
        raise ConfigError(f"cross_noise must be {accepted} (0 is the level itself, 1 the random level); got {value!r}")
    return tuple(sorted(eps))


def construction_rank(level: LevelResult) -> Tuple[float, float]:
    """Where a level sits on the two axes of a crossed degradation: the η of the trained
    level its policy comes from, and the ε it is played at (a uniform-random level is
    (1, 1), below every other)."""
    stats = level.stats or {}
    if level.spec.params.get("random_actions") or stats.get("random_actions"):
        return 1.0, 1.0
    if "crossed_from_eta" in stats:
        return float(stats["crossed_from_eta"]), float(stats.get("epsilon", 0.0))
    return float(level.spec.eta), 0.0


def construction_agreement(levels: Sequence[LevelResult], means: Sequence[float]) -> Optional[float]:
    """The share of the level pairs ordered by construction (one level is no more
    degraded than the other on both axes of :func:`construction_rank`, and less on one)
    whose mean reference returns ``means`` put the less degraded level higher; ``None``
    when no pair is ordered.

    Example:
        >>> a = LevelResult(LevelSpec(0.0), ())
        >>> b = LevelResult(LevelSpec(0.5), (), None, {"crossed_from_eta": 0.0, "epsilon": 0.5})
        >>> c = LevelResult(LevelSpec(0.4), ())
        >>> construction_agreement([a, b, c], [3.0, 1.0, 2.0])  # a>b, a>c right; b, c unordered
        1.0
    """
    ranks = [construction_rank(lv) for lv in levels]
    ordered = right = 0
    for i, (ri, mi) in enumerate(zip(ranks, means)):
        for rj, mj in zip(ranks[i + 1:], means[i + 1:]):
            if ri == rj:
                continue
            if ri[0] <= rj[0] and ri[1] <= rj[1]:
                ordered, right = ordered + 1, right + (mi > mj)
            elif rj[0] <= ri[0] and rj[1] <= ri[1]:
                ordered, right = ordered + 1, right + (mj > mi)
    return right / ordered if ordered else None


def order_by_reference(levels: Sequence[LevelResult], means: Sequence[float]) -> Tuple[LevelResult, ...]:
    """The same set of η handed out again by mean reference return: the highest gets the
    lowest η. Each level keeps its params; a moved level's ``stats["eta_by_construction"]``
    is the η it had."""
    etas = sorted(lv.spec.eta for lv in levels)
    # equal means keep the order they were built in (their own eta), then list order
    by_ref = sorted(range(len(levels)), key=lambda i: (-float(means[i]), levels[i].spec.eta, i))
    out = list(levels)
    for eta, i in zip(etas, by_ref):
        lv = levels[i]
        if eta != lv.spec.eta:
            out[i] = dataclasses.replace(lv, spec=LevelSpec(eta=eta, params=dict(lv.spec.params)),
                                         stats={**dict(lv.stats or {}), "eta_by_construction": lv.spec.eta})
    return tuple(out)


def check_reference(reference: Any) -> ReferenceOption:
    """Validate a ``reference=`` option of a degrader."""
    if isinstance(reference, str):
        if reference != "lowest_eta":
            raise ConfigError(
                f"reference must be 'lowest_eta', a ReferenceReward or a callable, got {reference!r}"
            )
        return reference
    if isinstance(reference, ReferenceReward) or callable(reference):
        return reference
    raise ConfigError(
        f"reference must be 'lowest_eta', a ReferenceReward or a callable, got "
        f"{type(reference).__name__}"
    )


def pick_reference(
    reference: ReferenceOption, results: Sequence[LevelResult], default: Callable[[], Tuple[ReferenceReward, str]]
) -> Tuple[ReferenceReward, str]:
    """Apply a ``reference=`` option; ``default()`` is the ``"lowest_eta"`` choice."""
    if isinstance(reference, str):
        return default()
    if isinstance(reference, ReferenceReward):
        return reference, "given ReferenceReward"
    out = reference(results)
    if isinstance(out, tuple):
        ref, source = out
    else:
        ref, source = out, f"callable {getattr(reference, '__name__', type(reference).__name__)}"
    if not isinstance(ref, ReferenceReward):
        raise ConfigError(
            f"the reference callable must return a ReferenceReward, got {type(ref).__name__}"
        )
    return ref, str(source)


def distinct_positive_ints(name: str, value: Any, noun: str) -> Tuple[int, ...]:
    """A level schedule of at least two distinct positive ints, largest first.

    Raises:
        ConfigError: not a sequence, a non-positive or non-int entry, or fewer than two
            distinct values (the message names ``name`` and ``noun``).
    """
    try:
        values = tuple(value)
    except TypeError as exc:
        raise ConfigError(f"{name} must be a sequence of positive ints, got {value!r}") from exc
    if not values or any(not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1 for v in values):
        raise ConfigError(f"{name} must be positive ints, got {value!r}")
    if len(values) < 2 or len(set(values)) != len(values):
        raise ConfigError(f"{name} must hold at least 2 distinct {noun}, got {value!r}")
    return tuple(sorted((int(v) for v in values), reverse=True))


def rank_etas(n: int) -> List[float]:
    """η = i / (n − 1) for i = 0 … n − 1 (the paper's equally spaced levels)."""
    return [i / (n - 1) for i in range(n)]


class MultiRunDegrader(Degrader):
    """Base of the degraders that train one AIRL run per level.

    A subclass implements :meth:`levels` (each spec's params hold an ``"index"``) and
    :meth:`level_airl`, which says how the level's AIRL run differs from the default.
    Every level's AIRL run starts from the same seed, so the levels differ by their
    degradation only (common random numbers); the rollouts of level ``index`` use
    ``ctx.level_seed(index)``.

    Reference reward: by default the state-only g(s) of the lowest-η level's AIRL run
    scores every level, so returns are comparable across levels (docs/design.md, Phase 1).

    With ``shared_discriminator=True`` the levels' generators train together against one
    discriminator (:func:`~s3rr_gym.phase1.airl.train_airl_shared`, the S3RR paper's
    future work) in one shared step, and each level rolls out its own generator; every
    level's reference reward is then that one discriminator's g(s). Only what a level
    changes in its *generator* carries over (its policy's sizes, its optimiser): the
    shared discriminator has the config's sizes, and a degrader whose levels see
    different demos (demo_reduction) cannot share one.

    Args:
        reference: ``"lowest_eta"`` (default), a fixed
            :class:`~s3rr_gym.phase1.airl.ReferenceReward`, or a callable
            ``fn(level_results) -> ReferenceReward`` (or ``(reward, description)``).
        random_level: add a level of uniform-random actions at η = 1 (no AIRL run; its
            rollouts only) and map the degrader's own levels to η × 0.8
            (:data:`RANDOM_LEVEL_SQUEEZE`). The S3RR levels show no behaviour as bad as
            random, and rewards learned from them scored held-out random-action episodes
            highest; see docs/design.md.
        shared_discriminator: train the levels' generators against one discriminator.
        disc_updates: with a shared discriminator, ``"split"`` (the config's
            discriminator updates a round spread over the generators) or ``"each"``
            (that many per generator, as K separate runs do).
        procedure: ``"scratch"`` (the paper's: one fresh AIRL run per level) or
            ``"finetune"``: one base AIRL run on every demo at the config's settings (the
            shared step), then every level *continues* that run (its generator and its
            discriminator) for ``finetune_timesteps`` under the level's degradation, all
            levels from the same seed. The levels then differ by their degradation only,
            not by AIRL's run-to-run noise, and the base run's g(s) scores every level.
        finetune_timesteps: generator steps of each level's continuation (default:
            :data:`DEFAULT_FINETUNE_SHARE` of ``AIRLConfig.total_timesteps``).
        cross_noise: S3RR levels crossed with noise injection, a second axis: each
            level's policy is also played ε-greedy (uniform random actions with
            probability ε) at each of these ε, ``rollouts_per_level`` episodes each, as
            sublevels at η = :func:`crossed_eta` (no AIRL run; rollouts only; a level
            at η = 1 and the random level are not crossed). ``True``
            takes :data:`DEFAULT_CROSS_NOISE` and leaves out a copy whose η another
            level has (``params["cross_skipped"]``); a list of ε refuses such a copy;
            ``()`` is off (this class's default; the three S3RR degraders default to
            ``True``). Measured in ``benchmarks/results/degradation_design/``
            (docs/degraders.md): with ``cross_order="auto"`` it lifts the levels that stop
            at a policy standing still (Ant-v4) and leaves them as they are where g
            cannot order them (HalfCheetah-v4).
        cross_order: how the levels get their η once the reference reward scores
            them (no effect with ``cross_noise`` off). ``"formula"``: each crossed level
            keeps :func:`crossed_eta`, which prices a step of noise like a step of the
            degradation. ``"reference"``: the same set of η handed out again to every
            level (own, crossed and random alike) in the order of the levels' mean
            reference return (:func:`order_by_reference`). ``"auto"``
            (default): ``"reference"`` when the reference reward agrees with the order
            the levels have by construction (less degradation and less noise scores
            higher) on at least :data:`CROSS_ORDER_MIN_AGREEMENT` of the pairs
            (:func:`construction_agreement`); else nothing can place the crossed copies
            against the degrader's own levels, so they are left out (``"own"``: the
            levels of ``cross_noise=False``). The fit's
            ``diagnostics["execution"]["level_order"]`` says which and why.
            It reorders after phase 1's units, so a checkpoint resumes under any value.

    Example:
        >>> from s3rr_gym.degraders import get
        >>> deg = get("model_capacity", reference="lowest_eta")
        >>> isinstance(deg, MultiRunDegrader)
        True
    """

    #: Keyword arguments of :meth:`level_airl` a shared discriminator can honour.
    GENERATOR_KWARGS = ("policy_net_arch", "policy_kwargs", "learner_hook")
    #: Ones it leaves to the shared discriminator (the config's sizes).
    DISCRIMINATOR_KWARGS = ("reward_hid_sizes", "potential_hid_sizes")

    def __init__(self, *, reference: ReferenceOption = "lowest_eta", shared_discriminator: bool = False,
                 disc_updates: str = "split", random_level: bool = False, procedure: str = "scratch",
                 finetune_timesteps: Optional[int] = None, cross_noise: Any = (), cross_order: str = "auto"):
        self._reference = check_reference(reference)
        self._cross = check_cross_noise(cross_noise)
        if not isinstance(cross_order, str) or cross_order not in CROSS_ORDERS:
            raise ConfigError(f"cross_order must be one of {CROSS_ORDERS}, got {cross_order!r}")
        if cross_order != "auto" and not self._cross:
            raise ConfigError(f"cross_order={cross_order!r} orders the levels crossed with noise; "
                              "it needs cross_noise=True (or a list of epsilon)")
        self._cross_order = cross_order
        # True (the default ε) leaves out a crossed copy of another level's η; a list refuses it
        self._cross_strict = cross_noise is not True
        if procedure not in PROCEDURES:
            raise ConfigError(f"procedure must be one of {PROCEDURES}, got {procedure!r}")
        if procedure == "finetune" and shared_discriminator:
            raise ConfigError("procedure='finetune' continues one base run per level; it cannot be combined "
                              "with shared_discriminator=True (use procedure='scratch')")
        if finetune_timesteps is not None and (
                not isinstance(finetune_timesteps, (int, np.integer)) or isinstance(finetune_timesteps, bool)
                or not 1 <= finetune_timesteps <= 100_000_000):
            raise ConfigError(f"finetune_timesteps must be an int in [1, 1e8] or None, got {finetune_timesteps!r}")
        self._procedure = procedure
        self._finetune_timesteps = None if finetune_timesteps is None else int(finetune_timesteps)
        if not isinstance(random_level, bool):
            raise ConfigError(f"random_level must be a bool, got {random_level!r}")
        self._random_level = random_level
        if not isinstance(shared_discriminator, bool):
            raise ConfigError(f"shared_discriminator must be a bool, got {shared_discriminator!r}")
        if disc_updates not in ("split", "each"):
            raise ConfigError(f"disc_updates must be 'split' or 'each', got {disc_updates!r}")
        self._shared = shared_discriminator
        self._disc_updates = disc_updates

    def with_random_level(self, specs: Sequence[LevelSpec]) -> List[LevelSpec]:
        """``specs`` as they are, or (``random_level=True``) squeezed to η × 0.8 with a
        uniform-random level at η = 1 after them (subclasses' :meth:`levels` end with it).

        With ``cross_noise=True`` (the default ε) a crossed copy whose η equals another
        level's, or an earlier copy's, is left out: its ε is listed in that level's
        ``params["cross_skipped"]`` (so it shows in the fit's per-level diagnostics).

        Raises:
            ConfigError: with ``cross_noise`` given as a list of ε, a crossed copy's η
                equals another level's (their trajectories would merge silently); the
                message names both.
        """
        out = list(specs)
        if self._random_level:
            out = [LevelSpec(eta=s.eta * RANDOM_LEVEL_SQUEEZE, params=dict(s.params)) for s in specs]
            out.append(LevelSpec(eta=1.0, params={"index": len(out), "random_actions": True}))
        if self._cross:
            seen: Dict[float, str] = {round(s.eta, 9): f"level eta={s.eta:g}" for s in out}
            for i, s in enumerate(out):
                if s.params.get("random_actions") or s.eta >= 1.0:  # eta cannot grow: not crossed
                    continue
                skipped = []
                for e in self._cross:
                    eta, what = round(crossed_eta(s.eta, e), 9), f"level eta={s.eta:g} crossed with epsilon={e:g}"
                    if eta in seen:
                        if self._cross_strict:
                            raise ConfigError(f"degrader {self.name!r}: {what} has eta {eta:g}, as {seen[eta]} has; "
                                              "pick other cross_noise values")
                        skipped.append(e)
                        continue
                    seen[eta] = what
                if skipped:
                    out[i] = LevelSpec(eta=s.eta, params={**dict(s.params), "cross_skipped": skipped})
        return out

    @property
    def cross_noise(self) -> Tuple[float, ...]:
        """The ε of each level's crossed copies (empty: off)."""
        return self._cross

    @property
    def cross_order(self) -> str:
        """``"auto"``, ``"reference"`` or ``"formula"`` (see the class docstring)."""
        return self._cross_order

    def order_levels(
        self, levels: Sequence[LevelResult], reference: ReferenceReward,
        means: Optional[Sequence[float]] = None,
    ) -> Tuple[Tuple[LevelResult, ...], Dict[str, Any]]:
        """With ``cross_noise`` on: the levels' η as ``cross_order`` says, and the record
        of the choice (the agreement of the reference reward with the levels' order by
        construction, the threshold, the order used); otherwise the levels as they are.
        ``means``: each level's mean reference return as the dataset will score it (a
        composite passes its children's, padded over all its levels); default: scored here."""
        levels = tuple(levels)
        if not self._cross or len(levels) < 2:
            return levels, {}
        if means is None:
            means = DegradationOutput(levels, reference, "").reference_return_means()
        agreement = construction_agreement(levels, means)
        info: Dict[str, Any] = {"cross_order": self._cross_order, "agreement": agreement,
                                "min_agreement": CROSS_ORDER_MIN_AGREEMENT}
        if self._cross_order == "reference":
            used, why = "reference", "cross_order='reference'"
        elif self._cross_order == "formula":
            used, why = "formula", "cross_order='formula'"
        elif agreement is not None and agreement >= CROSS_ORDER_MIN_AGREEMENT:
            used = "reference"
            why = (f"the reference reward orders {agreement:.2f} of the level pairs ordered by construction "
                   f"as they are (>= {CROSS_ORDER_MIN_AGREEMENT:g})")
        else:
            used = "own"
            shown = "no pair" if agreement is None else f"{agreement:.2f}"
            why = (f"the reference reward orders {shown} of the level pairs ordered by construction as they are "
                   f"(< {CROSS_ORDER_MIN_AGREEMENT:g}), so it cannot place the crossed copies: they are left out "
                   "and the degrader's own levels stay")
        info.update(used=used, reason=why)
        if used == "reference":
            levels = order_by_reference(levels, means)
            info["moved"] = sum(1 for lv in levels if "eta_by_construction" in (lv.stats or {}))
        elif used == "own":
            kept = tuple(lv for lv in levels if "crossed_from_eta" not in (lv.stats or {}))
            info["left_out"] = len(levels) - len(kept)
            levels = kept
        return levels, info

    @property
    def procedure(self) -> str:
        """``"scratch"`` or ``"finetune"`` (see the class docstring)."""
        return self._procedure

    @property
    def has_shared_step(self) -> bool:
        """True with a shared discriminator (the joint AIRL run) or the fine-tune
        procedure (the base run) as the shared step."""
        return self._shared or self._procedure == "finetune"

    def airl_cost(self, demos: Sequence[Trajectory], ctx: DegradationContext) -> Optional[float]:
        n = len([s for s in self.levels(demos) if not s.params.get("random_actions")])
        if self._procedure == "finetune":  # the base run, then a share of it per level
            return 1.0 + n * self.finetune_steps(ctx) / ctx.airl.total_timesteps
        return float(n)  # a run per level (or one generator per level against one discriminator)

    def shared_step_key(self) -> Optional[str]:
        # the fine-tune procedure's base run is plain AIRL on every demo: noise's run
        return AIRL_BASE_KEY if self._procedure == "finetune" else None

    def finetune_steps(self, ctx: DegradationContext) -> int:
        """Generator steps of each level's continuation, in whole AIRL rounds."""
        per = ctx.airl.round_timesteps
        steps = self._finetune_timesteps
        if steps is None:
            steps = int(ctx.airl.total_timesteps * DEFAULT_FINETUNE_SHARE)
        return max(1, steps // per) * per

    def prepare(self, demos: Sequence[Trajectory], ctx: DegradationContext) -> Any:
        """With a shared discriminator: train every level's generator against it
        (a tuple of :class:`~s3rr_gym.phase1.airl.AIRLRun`, one per level in
        :meth:`levels` order); with the fine-tune procedure: the base AIRL run on every
        demo; otherwise nothing."""
        if self._procedure == "finetune":
            return self.train_airl(demos, ctx, f"{self.name}: base AIRL", seed=ctx.level_seed(0, salt=AIRL_SALT))
        if not self._shared:
            return None
        specs = [s for s in self.levels(demos) if not s.params.get("random_actions")]
        generators = []
        for spec in specs:
            level_demos, kwargs = self.level_airl(spec, demos, ctx)
            level_demos = list(level_demos)
            if len(level_demos) != len(demos) or not all(a is b for a, b in zip(level_demos, demos)):
                raise ConfigError(
                    f"degrader {self.name!r}: level eta={spec.eta:g} trains on other demos than the rest, so its "
                    "levels cannot share one discriminator; use shared_discriminator=False"
                )
            unknown = sorted(set(kwargs) - set(self.GENERATOR_KWARGS) - set(self.DISCRIMINATOR_KWARGS))
            if unknown:
                raise ConfigError(
                    f"degrader {self.name!r}: a shared discriminator cannot honour level_airl's {unknown}; "
                    "use shared_discriminator=False"
                )
            generators.append(Generator(**{k: kwargs[k] for k in self.GENERATOR_KWARGS if k in kwargs}))
        cb = None
        if ctx.progress is not None:
            label = f"{self.name}: AIRL, {len(specs)} generators, one discriminator"
            cb = lambda done, total: ctx.progress(label, done, total)  # noqa: E731
        runs = train_airl_shared(
            demos, ctx.env_id, ctx.airl, generators, seed=ctx.level_seed(0, salt=AIRL_SALT),
            env_kwargs=ctx.env_kwargs, disc_updates=self._disc_updates, round_callback=cb,
        )
        return tuple(runs)

    def level_airl(
        self, spec: LevelSpec, demos: Sequence[Trajectory], ctx: DegradationContext
    ) -> Tuple[Sequence[Trajectory], Dict[str, Any]]:
        """The demos of this level's AIRL run and extra ``train_airl`` keyword arguments."""
        return demos, {}

    def finetune_airl(
        self, spec: LevelSpec, demos: Sequence[Trajectory], ctx: DegradationContext, base: AIRLRun
    ) -> Tuple[Sequence[Trajectory], Dict[str, Any]]:
        """Like :meth:`level_airl`, for a level that continues ``base`` (the fine-tune
        procedure); the default is :meth:`level_airl`'s. A subclass whose levels change
        network sizes returns an ``init_policy`` that maps the base's weights."""
        return self.level_airl(spec, demos, ctx)

    def level_stats(self, spec: LevelSpec, run: AIRLRun) -> Dict[str, Any]:
        """Extra plain statistics of a finished level (e.g. the actor's sparsity)."""
        return {}

    def run_level(
        self, spec: LevelSpec, demos: Sequence[Trajectory], ctx: DegradationContext, shared: Any
    ) -> LevelResult:
        index = int(spec.params["index"])
        airl_seed = ctx.level_seed(0, salt=AIRL_SALT)
        if spec.params.get("random_actions"):
            return self._random_actions_level(spec, ctx)
        if self._procedure == "finetune":
            if not isinstance(shared, AIRLRun):
                raise ConfigError(f"degrader {self.name!r}: no base AIRL run to fine-tune level index {index}")
            level_demos, kwargs = self.finetune_airl(spec, demos, ctx, shared)
            airl_seed = ctx.level_seed(0, salt=_FINETUNE_SALT)
            run = self.train_airl(
                level_demos, ctx, f"{self.name}: fine-tune eta={spec.eta:g}", seed=airl_seed,
                init_from=shared, total_timesteps=self.finetune_steps(ctx), **kwargs,
            )
        elif self._shared:
            if not isinstance(shared, tuple) or not 0 <= index < len(shared):
                raise ConfigError(f"degrader {self.name!r}: no shared AIRL run for level index {index}")
            run = shared[index]
        else:
            level_demos, kwargs = self.level_airl(spec, demos, ctx)
            run = self.train_airl(
                level_demos, ctx, f"{self.name}: AIRL eta={spec.eta:g}", seed=airl_seed, **kwargs
            )
        rollout_seed = ctx.level_seed(index)
        trajs = self.rollouts(run, ctx, rollout_seed)
        stats: Dict[str, Any] = {
            "true_return_mean": float(np.mean([float(np.sum(t.rews)) for t in trajs])),
            "airl_seed": airl_seed,
            "rollout_seed": rollout_seed,
        }
        stats.update(self.level_stats(spec, run))
        return LevelResult(spec, trajs, run, stats, sublevels=self.crossed_levels(spec, run, ctx))

    def crossed_levels(self, spec: LevelSpec, run: AIRLRun, ctx: DegradationContext) -> Tuple[LevelResult, ...]:
        """``cross_noise``'s sublevels of the trained level ``spec`` (its policy ``run``):
        one per ε, ``rollouts_per_level`` ε-greedy episodes at η = :func:`crossed_eta`
        (none for a level at η = 1, or with ``cross_noise`` off)."""
        index = int(spec.params["index"])
        crossed = []
        skipped = spec.params.get("cross_skipped", ())
        for j, eps in enumerate(self._cross if spec.eta < 1.0 else ()):
            if eps in skipped:  # its eta is another level's (with_random_level); j keeps the others' seeds
                continue
            seed = ctx.level_seed(index, salt=_CROSS_SALT + j)
            ctrajs = self.rollouts(run, ctx, seed, epsilon=eps)
            crossed.append(LevelResult(
                LevelSpec(eta=crossed_eta(spec.eta, eps), params={"index": index, "epsilon": eps}), ctrajs, None,
                {"true_return_mean": float(np.mean([float(np.sum(t.rews)) for t in ctrajs])),
                 "rollout_seed": seed, "epsilon": eps, "crossed_from_eta": spec.eta},
            ))
        return tuple(crossed)

    def _random_actions_level(self, spec: LevelSpec, ctx: DegradationContext) -> LevelResult:
        seed = ctx.level_seed(int(spec.params["index"]))
        trajs = tuple(random_episodes(ctx.rollout_env_fn(), ctx.rollout.rollouts_per_level, seed=seed,
                                      max_episode_steps=ctx.rollout.max_episode_steps))
        return LevelResult(spec, trajs, None, {
            "true_return_mean": float(np.mean([float(np.sum(t.rews)) for t in trajs])),
            "rollout_seed": seed, "random_actions": True,
        })

    def reference_reward(
        self, results: Sequence[LevelResult], shared: Any
    ) -> Tuple[ReferenceReward, str]:
        def default() -> Tuple[ReferenceReward, str]:
            if self._procedure == "finetune" and isinstance(shared, AIRLRun):
                return shared.reference_reward, "the base AIRL run (before the levels' fine-tuning)"
            ref, source = Degrader.reference_reward(self, results, None)
            return ref, (f"{source} (the shared discriminator of {len(shared)} generators)" if self._shared else source)

        return pick_reference(self._reference, results, default)

    def _multi_run_config(self) -> Mapping[str, Any]:
        """The settings every multi-run degrader shares (reference, shared discriminator,
        random level), for the subclasses' :meth:`config`."""
        out: Dict[str, Any] = {"reference": self._reference if isinstance(self._reference, str)
                               else f"custom ({type(self._reference).__name__})"}
        if self._shared:  # absent when off, so earlier fits' settings (and checkpoints) still match
            out.update({"shared_discriminator": True, "disc_updates": self._disc_updates})
        if self._random_level:
            out["random_level"] = True
        if self._procedure != "scratch":  # absent for the paper's, so earlier checkpoints still match
            out.update({"procedure": self._procedure, "finetune_timesteps": self._finetune_timesteps})
        if self._cross:  # absent when off, as above
            out["cross_noise"] = list(self._cross)
            out["cross_order"] = self._cross_order
        return out

    def fingerprint_config(self) -> Dict[str, Any]:
        # cross_order only reorders after the units ran (order_levels): a checkpoint resumes under any value
        return {k: v for k, v in self.config().items() if k != "cross_order"}
