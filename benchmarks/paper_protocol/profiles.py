"""The protocol's numbers: the paper's tables, the envs, and the budgets of each profile."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from typing import Any, Dict, Mapping, Optional, Tuple

# --------------------------------------------------------------------------------------
# The paper's numbers (S3RR, Tables 1 and 2; v3 envs, mean ± std over 5 trials).

#: The paper's five methods (Table 1 columns with paper numbers).
METHODS = ("demo_reduction", "model_capacity", "weight_sparsity", "noise_noisy_airl", "noise")
#: Variants of the package (no paper numbers): weight_sparsity with one discriminator
#: shared by its five generators (the paper's future work), measured beside its cell.
VARIANTS = ("weight_sparsity_shared",)
#: Every cell: the five methods, the variants and ``auto`` (the package's degrader that
#: picks one without ground truth; no paper numbers). ``auto`` reuses its candidate
#: cells' phase-1 runs.
CELLS = METHODS + VARIANTS + ("auto",)
#: The cells whose runs ``auto`` chooses between (the names of
#: ``s3rr_gym.degraders.auto.DEFAULT_CANDIDATES``, each run as its own cell too).
AUTO_CANDIDATE_CELLS = ("noise", "demo_reduction", "model_capacity", "weight_sparsity")
CELL_TITLES = {
    "demo_reduction": "S3RR demo_reduction",
    "model_capacity": "S3RR model_capacity",
    "weight_sparsity": "S3RR weight_sparsity",
    "weight_sparsity_shared": "S3RR weight_sparsity, shared discriminator",
    "noise_noisy_airl": "SSRR noise (Noisy-AIRL)",
    "noise": "SSRR noise (AIRL)",
    "auto": "auto (no ground truth)",
}
PAPER_TABLE1 = {
    "HalfCheetah-v4": {
        "demo_reduction": (0.936, 0.048), "model_capacity": (0.977, 0.014), "weight_sparsity": (0.996, 0.001),
        "noise_noisy_airl": (0.941, 0.025), "noise": (0.917, 0.017),
    },
    "Ant-v4": {
        "demo_reduction": (0.941, 0.021), "model_capacity": (0.816, 0.109), "weight_sparsity": (0.741, 0.081),
        "noise_noisy_airl": (0.970, 0.006), "noise": (0.615, 0.024),
    },
}
PAPER_TABLE2 = {
    "HalfCheetah-v4": {
        "demos_mean": 803.38, "demos_best": 1246.22, "demo_reduction": 572.82, "model_capacity": 4968.29,
        "weight_sparsity": 8021.58, "noise_noisy_airl": 2853.0,
    },
    "Ant-v4": {
        "demos_mean": 1297.59, "demos_best": 1559.44, "demo_reduction": 955.94, "model_capacity": 943.91,
        "weight_sparsity": 951.52, "noise_noisy_airl": 3944.0,
    },
}


@dataclass(frozen=True)
class EnvSpec:
    """What the protocol needs to know about one env."""

    env_kwargs: Mapping[str, Any]
    """Passed to ``gym.make`` everywhere (Ant: no early termination, as [SSRR])."""
    demo_target: float
    """The paper's demo mean return; the demo checkpoint is the one nearest it."""
    backward_env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    """Env kwargs of the backward-running policy's training env."""
    backward_negate_info: Optional[str] = None
    """Or: train on r - 2 * info[key] (for envs without a forward-weight kwarg)."""
    model_capacity_width: int = 4
    """The paper's hidden width of the model_capacity degrader."""
    sac_kwargs: Mapping[str, Any] = field(default_factory=dict)
    """[SSRR] SAC settings for Table 2 in the paper profile."""


ENV_SPECS = {
    "HalfCheetah-v4": EnvSpec(
        env_kwargs={}, demo_target=803.38, backward_env_kwargs={"forward_reward_weight": -1.0},
        model_capacity_width=4,
    ),
    "Ant-v4": EnvSpec(
        env_kwargs={"terminate_when_unhealthy": False}, demo_target=1297.59,
        backward_negate_info="reward_forward", model_capacity_width=8,
        sac_kwargs={"gamma": 0.98, "tau": 0.01},
    ),
    # no paper numbers; episodes end when the walker falls (the env's default), so
    # phase 1-3 see episodes of different lengths (docs/design.md, "Tasks that end early")
    "Walker2d-v4": EnvSpec(
        env_kwargs={}, demo_target=1000.0, backward_env_kwargs={"forward_reward_weight": -1.0},
        model_capacity_width=8,
    ),
}

# --------------------------------------------------------------------------------------
# Profiles: every budget of a run, printed and recorded with the results.


@dataclass(frozen=True)
class Profile:
    """All budgets of one protocol run (plain values, recorded in results.json)."""

    name: str
    envs: Tuple[str, ...]
    seeds: Tuple[int, ...]
    episode_steps: Optional[int]
    """Episode length cap (``None``: the env's own, 1000 for MuJoCo)."""
    # 1. demos
    n_demos: int
    teacher_seed: int
    teacher_max_steps: int
    teacher_checkpoint_every: int
    teacher_eval_episodes: int
    teacher_stop_factor: float
    """Stop the demo run once a checkpoint's mean return reaches factor × target."""
    # 2. held-out set
    heldout_seed: int
    heldout_steps: int
    heldout_checkpoints: int
    """Evenly spaced over the held-out run, including its untrained start (step 0)."""
    heldout_episodes: int
    random_episodes: int
    backward_steps: int
    backward_checkpoints: int
    backward_episodes: int
    # 3. fits
    airl: Mapping[str, Any]
    """Overrides of AIRLConfig (``ppo``: overrides of PPOConfig)."""
    rollouts_per_level: int
    regression: Mapping[str, Any]
    """Overrides of RegressionConfig."""
    noise_levels: Optional[Tuple[float, ...]]
    """ε levels of both noise cells (``None``: the package default)."""
    degrader_kwargs: Mapping[str, Mapping[str, Any]]
    """Extra constructor kwargs per cell."""
    cells: Tuple[str, ...]
    # 4. policy learning
    policy_algo: str
    policy_steps: Mapping[str, int]
    policy_cells: Any
    """An int k: the k cells of best held-out r (best seed each); or "all"."""
    policy_eval_episodes: int
    # 5. a second pass
    second_pass_seeds: Tuple[int, ...] = ()
    """Seeds run, after every ``seeds`` cell of an env, for its best methods."""
    second_pass_cells: int = 0
    """How many of the five methods (by mean held-out Pearson) the second pass runs;
    ``auto`` joins it when all its candidate cells do (it then costs no AIRL run)."""
    target_wall_s: Optional[float] = None
    """The wall time the profile is sized for (``--dry-run`` warns when the estimate exceeds it)."""
    ppo: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    """Per env: overrides of :func:`s3rr_gym.agents.ppo_hyperparams` for every true-reward
    PPO run of that env (demo run, held-out run, backward run) and Table 2's PPO (empty: the
    package's rl-zoo settings; left out of the record then, so older results keep their key)."""

    def to_dict(self) -> Dict[str, Any]:
        d = json.loads(json.dumps(dataclasses.asdict(self)))
        if not d.get("ppo"):
            d.pop("ppo", None)  # the key results written before the field existed were filed under
        return d

    def ppo_for(self, env_id: str) -> Optional[Dict[str, Any]]:
        """The PPO overrides of ``env_id``'s true-reward and Table 2 runs (``None``: none)."""
        got = self.ppo.get(env_id)
        return dict(got) if got else None


TOY = Profile(
    name="toy", envs=("HalfCheetah-v4",), seeds=(0,), episode_steps=100,
    n_demos=10, teacher_seed=1000, teacher_max_steps=2048, teacher_checkpoint_every=1024,
    teacher_eval_episodes=2, teacher_stop_factor=1.3,
    heldout_seed=2000, heldout_steps=2048, heldout_checkpoints=3, heldout_episodes=2, random_episodes=2,
    backward_steps=1024, backward_checkpoints=1, backward_episodes=2,
    airl=dict(total_timesteps=1280, n_envs=2, demo_batch_size=128, n_disc_updates_per_round=2,
              reward_hid_sizes=(16,), potential_hid_sizes=(16,),
              ppo=dict(n_steps=128, batch_size=64, n_epochs=1, net_arch=(16, 16))),
    rollouts_per_level=2,
    regression=dict(hidden_sizes=(16, 16), ensemble_size=1, iterations=20, n_snippets=200,
                    snippet_min_length=10, snippet_max_length=60),
    noise_levels=(0.0, 0.33, 0.66, 1.0), degrader_kwargs={}, cells=CELLS,
    policy_algo="ppo", policy_steps={"HalfCheetah-v4": 1024, "Ant-v4": 1024}, policy_cells=2,
    policy_eval_episodes=2,
    second_pass_seeds=(1,), second_pass_cells=1,  # exercises the standard profile's second pass
)

QUICK = Profile(
    name="quick", envs=("HalfCheetah-v4",), seeds=(0,), episode_steps=None,
    n_demos=10, teacher_seed=1000, teacher_max_steps=100_000, teacher_checkpoint_every=5_000,
    teacher_eval_episodes=3, teacher_stop_factor=1.3,
    heldout_seed=2000, heldout_steps=100_000, heldout_checkpoints=11, heldout_episodes=2, random_episodes=4,
    backward_steps=30_000, backward_checkpoints=2, backward_episodes=3,
    # 30 AIRL rounds of the default 16 envs x 256 steps (about 30 s a run with the fast round);
    # the committed quick_fast results ran at the default 245,760 via --airl-timesteps
    airl=dict(total_timesteps=122_880),
    rollouts_per_level=5,
    # SSRR's net and loss; 400 iterations of one member instead of the package's 3 x 500
    regression=dict(hidden_sizes=(256, 256), ensemble_size=1, iterations=400),
    noise_levels=None, degrader_kwargs={}, cells=CELLS,
    policy_algo="ppo", policy_steps={"HalfCheetah-v4": 60_000, "Ant-v4": 60_000}, policy_cells=2,
    policy_eval_episodes=5,
)

PAPER = Profile(
    name="paper", envs=("HalfCheetah-v4", "Ant-v4"), seeds=(0, 1, 2, 3, 4), episode_steps=None,
    n_demos=10, teacher_seed=1000, teacher_max_steps=1_000_000, teacher_checkpoint_every=10_000,
    teacher_eval_episodes=5, teacher_stop_factor=1.3,
    heldout_seed=2000, heldout_steps=1_000_000, heldout_checkpoints=21, heldout_episodes=3, random_episodes=5,
    backward_steps=300_000, backward_checkpoints=3, backward_episodes=3,
    airl=dict(total_timesteps=1_000_000),
    rollouts_per_level=5,
    regression=dict(iterations=3000),  # SSRR's: 2x256, ensemble of 3, 3000 iterations (the package: 500), 5000 snippets
    noise_levels=tuple(round(0.05 * i, 2) for i in range(21)),  # the S3RR paper: 21 levels in [0, 1]
    degrader_kwargs={}, cells=CELLS,
    policy_algo="sac", policy_steps={"HalfCheetah-v4": 1_000_000, "Ant-v4": 2_000_000}, policy_cells="all",
    policy_eval_episodes=10,
)

# Every cell of three envs over three seeds, Table 2 for every cell (issue 16). Phase 3 runs
# the package's defaults (3 members x 500 iterations). The results folders
# standard_cross_order* were fitted at one member of 500 iterations (their budgets record
# it); standard_default* are the same cells refitted at the defaults from their phase-1
# checkpoints (--resume reruns a cell whose phase-2/3 settings changed). The S3RR cells run
# the package's defaults (the fine-tune procedure); weight_sparsity_shared keeps the paper's
# procedure.
STANDARD = Profile(
    name="standard", envs=("HalfCheetah-v4", "Ant-v4", "Walker2d-v4"), seeds=(0, 1, 2), episode_steps=None,
    # demos: HalfCheetah stops early (quick: ~50k steps); Ant takes what 300k steps reach
    n_demos=10, teacher_seed=1000, teacher_max_steps=300_000, teacher_checkpoint_every=10_000,
    teacher_eval_episodes=3, teacher_stop_factor=1.3,
    # held-out run as long as Table 2's policies: its checkpoint nearest them is the true-reward
    # baseline "at the same steps", and it runs past the demos (HalfCheetah ~2,000)
    heldout_seed=2000, heldout_steps=200_000, heldout_checkpoints=11, heldout_episodes=2, random_episodes=4,
    backward_steps=50_000, backward_checkpoints=2, backward_episodes=3,
    airl=dict(),  # AIRLConfig() defaults
    rollouts_per_level=5,
    regression=dict(),  # RegressionConfig() defaults
    noise_levels=None, degrader_kwargs={"weight_sparsity_shared": {"procedure": "scratch"}}, cells=CELLS,
    policy_algo="ppo", policy_steps={"HalfCheetah-v4": 200_000, "Ant-v4": 200_000, "Walker2d-v4": 200_000},
    policy_cells="all", policy_eval_episodes=5,
)

#: SB3's PPO defaults (64x64 tanh, 3e-4, 10 epochs of batch 64), but 512 steps on each of 4 envs,
#: with VecNormalize (observations and reward). On Walker2d-v4 the rl-zoo HalfCheetah settings the package uses for every
#: MuJoCo env gave a demonstrator that lunges and falls after ~170 steps; the demo runs'
#: curves of both are in benchmarks/results/standard_finetune and standard_walker
#: (results.json: envs.Walker2d-v4.demos.curve), and these run several times faster here.
FAST_PPO: Mapping[str, Any] = {
    "n_envs": 4, "n_steps": 512, "batch_size": 64, "gamma": 0.99, "learning_rate": 3e-4, "ent_coef": 0.0,
    "clip_range": 0.2, "n_epochs": 10, "gae_lambda": 0.95, "max_grad_norm": 0.5, "vf_coef": 0.5,
    "policy_kwargs": {"log_std_init": 0.0, "ortho_init": True, "activation_fn": "tanh",
                      "net_arch": {"pi": [64, 64], "vf": [64, 64]}},
}

# Walker2d-v4 with a demonstrator that walks (issue 16): the standard profile's budgets, but
# every true-reward PPO run of the env and Table 2's PPO use FAST_PPO, and the held-out run
# goes on to 300k steps (past the demos; its checkpoint nearest 200k is Table 2's baseline).
STANDARD_WALKER = dataclasses.replace(
    STANDARD, name="standard_walker", envs=("Walker2d-v4",), heldout_steps=300_000, heldout_checkpoints=16,
    policy_steps={"Walker2d-v4": 200_000}, ppo={"Walker2d-v4": FAST_PPO},
)

PROFILES = {p.name: p for p in (TOY, QUICK, STANDARD, PAPER, STANDARD_WALKER)}



# --------------------------------------------------------------------------------------
# Small helpers.


def resolved_airl(profile: Profile) -> Dict[str, Any]:
    """The AIRLConfig every fit of ``profile`` uses, as plain data: the profile's
    overrides on the installed package's defaults (so a profile with ``airl={}`` follows
    ``AIRLConfig()``, and its budget key changes when those defaults do)."""
    from s3rr_gym import AIRLConfig, PPOConfig

    airl = dict(profile.airl)
    cfg = AIRLConfig(ppo=PPOConfig(**airl.pop("ppo", {})), **airl)
    return json.loads(json.dumps(dataclasses.asdict(cfg), default=str))


def profile_record(profile: Profile) -> Dict[str, Any]:
    """The profile's budgets plus the resolved AIRL settings (what results.json records)."""
    return {**profile.to_dict(), "airl_resolved": resolved_airl(profile)}


def budget_key(obj: Any) -> str:
    """A short, stable digest of plain settings (names caches and result sets)."""
    return hashlib.sha1(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:12]


def env_kwargs_for(env_id: str, profile: Profile, extra: Optional[Mapping[str, Any]] = None) -> Dict[str, Any]:
    # The episode cap (profile.episode_steps) is not an env kwarg: imitation's
    # make_vec_env passes max_episode_steps itself, so gym.make would get it twice.
    kwargs = dict(ENV_SPECS[env_id].env_kwargs)
    kwargs.update(extra or {})
    return kwargs
