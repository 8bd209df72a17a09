"""LearnedReward: batched prediction, and save/load that never runs code from a file."""

from __future__ import annotations

import hashlib
import json
import os
import pickle
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from safetensors.numpy import save as st_save

from s3rr_gym import ArtifactError, LearnedReward, S3RRError, UnsupportedSpaceError
from s3rr_gym.reward.ensemble import MANIFEST_FILE, WEIGHTS_FILE, _manifest_digest

OBS = gym.spaces.Box(-np.inf, np.inf, (5,), np.float32)
ACT = gym.spaces.Box(np.array([-1.0, 0.0]), np.array([1.0, 3.0]), dtype=np.float32)


@pytest.fixture(params=[False, True], ids=["state_only", "use_actions"])
def reward(request, reward_factory):
    return reward_factory(OBS, ACT, use_actions=request.param, seed=9, hidden_sizes=(12, 7), ensemble_size=3)


@pytest.fixture
def batch():
    rng = np.random.default_rng(0)
    return rng.normal(size=(50, 5)), rng.uniform(-1, 1, (50, 2)), rng.normal(size=(50, 5))


def _manual(reward: LearnedReward, x: np.ndarray) -> np.ndarray:
    """The ensemble mean, written out in numpy from the state dict."""
    z = (x - reward.input_mean.numpy()) / reward.input_std.numpy()
    outs = []
    for member in reward.members:
        h = z
        linears = [m for m in member if isinstance(m, th.nn.Linear)]
        for i, lin in enumerate(linears):
            h = h @ lin.weight.detach().numpy().T.astype(np.float64) + lin.bias.detach().numpy()
            if i < len(linears) - 1:
                h = np.maximum(h, 0.0)
        outs.append(h[:, 0])
    return np.mean(outs, axis=0)


def test_predict_is_the_ensemble_mean_on_the_right_inputs(reward, batch):
    obs, acts, next_obs = batch
    x = np.concatenate([obs, acts], 1) if reward.use_actions else next_obs
    got = reward.predict(obs, acts, next_obs)
    assert got.shape == (50,) and got.dtype == np.float64
    np.testing.assert_allclose(got, _manual(reward, x), rtol=1e-4, atol=1e-5)
    # and the numpy predictor used by the wrappers agrees
    np.testing.assert_allclose(reward.numpy_predictor().predict(obs, acts, next_obs), got, rtol=1e-5, atol=1e-6)
    # batched == one by one
    one = np.array([reward.predict(obs[i:i + 1], acts[i:i + 1], next_obs[i:i + 1])[0] for i in range(5)])
    np.testing.assert_allclose(one, got[:5], rtol=1e-6, atol=1e-7)


def test_save_load_round_trip(reward, batch, tmp_path):
    folder = reward.save(tmp_path / "r")
    assert sorted(p.name for p in folder.iterdir()) == sorted([MANIFEST_FILE, WEIGHTS_FILE])
    loaded = LearnedReward.load(folder)
    assert not loaded.training
    np.testing.assert_array_equal(loaded.predict(*batch), reward.predict(*batch))
    a, b = reward.state_dict(), loaded.state_dict()
    assert set(a) == set(b) and all(th.equal(a[k], b[k]) for k in a)
    assert loaded.use_actions == reward.use_actions
    assert loaded.hidden_sizes == (12, 7) and loaded.ensemble_size == 3
    assert loaded.observation_space == OBS and loaded.action_space == ACT
    assert loaded.env_id == "test"
    manifest = json.loads((folder / MANIFEST_FILE).read_text())
    assert manifest["format_version"] == 1
    assert manifest["observation_space"]["shape"] == [5] and manifest["action_space"]["shape"] == [2]
    assert manifest["architecture"]["use_actions"] == reward.use_actions
    assert manifest["weights_sha256"] == hashlib.sha256((folder / WEIGHTS_FILE).read_bytes()).hexdigest()
    # saving again over the folder works and loads the same
    reward.save(folder)
    np.testing.assert_array_equal(LearnedReward.load(folder).predict(*batch), reward.predict(*batch))


def test_load_accepts_a_run_folder(reward, batch, tmp_path):
    reward.save(tmp_path / "run" / "reward")
    np.testing.assert_array_equal(LearnedReward.load(tmp_path / "run").predict(*batch), reward.predict(*batch))


def test_check_spaces_refuses_unsupported(reward):
    with pytest.raises(UnsupportedSpaceError, match="Discrete"):
        reward.check_spaces(OBS, gym.spaces.Discrete(2))
    with pytest.raises(UnsupportedSpaceError, match="Dict"):
        LearnedReward(gym.spaces.Dict({"a": OBS}), ACT)


# ------------------------------------------------------------------------------ tampering

MARKER_NAME = "pwned-marker"


class _Evil:
    """Unpickling this creates a marker file: proof that code from the artifact ran."""

    def __init__(self, path: str):
        self.path = path

    def __reduce__(self):
        return (open, (self.path, "w"))


def _evil_pickle(marker: Path) -> bytes:
    return pickle.dumps({"weights": _Evil(str(marker))})


def _rehash(folder: Path) -> None:
    """What an attacker who controls both files does: make the manifest's hashes match."""
    m = json.loads((folder / MANIFEST_FILE).read_text())
    m["weights_sha256"] = hashlib.sha256((folder / WEIGHTS_FILE).read_bytes()).hexdigest()
    m["manifest_sha256"] = _manifest_digest(m)
    (folder / MANIFEST_FILE).write_text(json.dumps(m))


def _edit_manifest(folder: Path, edit, *, forge: bool = True) -> None:
    """Edit the manifest; ``forge`` also recomputes its own digest (so the deeper
    checks, not the digest, must catch the edit)."""
    m = json.loads((folder / MANIFEST_FILE).read_text())
    edit(m)
    if forge and "manifest_sha256" in m:
        m["manifest_sha256"] = _manifest_digest(m)
    (folder / MANIFEST_FILE).write_text(json.dumps(m))


def test_manifest_edit_without_forged_digest_is_refused(saved):
    _edit_manifest(saved, lambda m: m.update(env_id="Other-v0"), forge=False)
    _refused(saved, "edited after saving")


@pytest.fixture
def saved(reward_factory, tmp_path):
    reward = reward_factory(OBS, ACT, seed=1, hidden_sizes=(6,), ensemble_size=2)
    return reward.save(tmp_path / "saved")


def _refused(folder: Path, match: str) -> ArtifactError:
    with pytest.raises(ArtifactError, match=match) as info:
        LearnedReward.load(folder)
    assert isinstance(info.value, S3RRError) and isinstance(info.value, ValueError)
    return info.value


@pytest.mark.parametrize("offset", [0, 9, -1, "middle"])
def test_changed_weight_bytes_are_refused(saved, offset):
    path = saved / WEIGHTS_FILE
    data = bytearray(path.read_bytes())
    i = len(data) // 2 if offset == "middle" else offset
    data[i] ^= 0x01
    path.write_bytes(bytes(data))
    _refused(saved, "SHA-256")


def test_truncated_or_empty_weights_are_refused(saved):
    path = saved / WEIGHTS_FILE
    path.write_bytes(path.read_bytes()[:-7])
    _refused(saved, "SHA-256")
    path.write_bytes(b"")
    _refused(saved, "SHA-256")
    _rehash(saved)  # even with a matching hash, an empty file is not a saved reward
    _refused(saved, "not a valid saved reward")


@pytest.mark.parametrize("rehash", [False, True], ids=["hash_kept", "hash_forged"])
@pytest.mark.parametrize("which", ["weights", "manifest"])
def test_swapped_in_pickle_is_refused_and_never_run(saved, tmp_path, rehash, which):
    marker = tmp_path / MARKER_NAME
    blob = _evil_pickle(marker)
    # the fixture really is malicious: unpickling it creates the marker
    probe = tmp_path / "probe-marker"
    pickle.loads(_evil_pickle(probe))
    assert probe.exists()
    if which == "weights":
        (saved / WEIGHTS_FILE).write_bytes(blob)
        if rehash:
            _rehash(saved)
        _refused(saved, "SHA-256" if not rehash else "not a valid saved reward")
    else:
        (saved / MANIFEST_FILE).write_bytes(blob)
        _refused(saved, "not valid JSON")
    assert not marker.exists()


def test_torch_save_pickle_is_refused_and_never_run(saved, tmp_path):
    marker = tmp_path / MARKER_NAME
    th.save({"members.0.0.weight": th.zeros(6, 5), "evil": _Evil(str(marker))}, saved / WEIGHTS_FILE)
    _rehash(saved)
    _refused(saved, "not a valid saved reward")
    assert not marker.exists()


def test_weights_of_another_architecture_are_refused(saved, reward_factory, tmp_path):
    other = reward_factory(OBS, ACT, seed=1, hidden_sizes=(8,), ensemble_size=2).save(tmp_path / "other")
    (saved / WEIGHTS_FILE).write_bytes((other / WEIGHTS_FILE).read_bytes())
    _refused(saved, "SHA-256")
    _rehash(saved)
    _refused(saved, "do not match the manifest's architecture")


def test_extra_or_missing_tensors_are_refused(saved):
    from safetensors.numpy import load as st_load

    tensors = st_load((saved / WEIGHTS_FILE).read_bytes())
    extra = dict(tensors, injected=np.zeros(3, np.float32))
    (saved / WEIGHTS_FILE).write_bytes(st_save(extra))
    _rehash(saved)
    _refused(saved, "do not match the manifest's architecture")
    missing = {k: v for k, v in tensors.items() if k != "input_std"}
    (saved / WEIGHTS_FILE).write_bytes(st_save(missing))
    _rehash(saved)
    _refused(saved, "do not match the manifest's architecture")


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda m: m.update(format_version=2), "format_version 2"),
        (lambda m: m.update(format_version="1"), "format_version '1'"),
        (lambda m: m.pop("format_version"), "format_version None"),
        (lambda m: m.update(format="something.else"), "not an s3rr_gym reward manifest"),
        (lambda m: m["architecture"].update(hidden_sizes=[7]), "architecture"),
        (lambda m: m["architecture"].update(hidden_sizes=[6, 6]), "architecture"),
        (lambda m: m["architecture"].update(ensemble_size=3), "architecture"),
        (lambda m: m["architecture"].update(ensemble_size=1), "architecture"),
        (lambda m: m["architecture"].update(use_actions=True), "architecture"),
        (lambda m: m["architecture"].update(activation="tanh"), "activation"),
        (lambda m: m["architecture"].update(negative_slope=0.1), "a 'relu' reward has no negative_slope"),
        (lambda m: m["architecture"].update(activation="leaky_relu"), "negative_slope must be a finite number"),
        (lambda m: m["architecture"].update(activation="leaky_relu", negative_slope=0.0), "must be above 0"),
        (lambda m: m["architecture"].update(activation="leaky_relu", negative_slope=1.5), "negative_slope must be"),
        (lambda m: m["architecture"].update(activation="leaky_relu", negative_slope="0.1"), "negative_slope must be"),
        (lambda m: m["architecture"].update(activation="leaky_relu", negative_slope=10**400), "401 digits"),
        (lambda m: m["architecture"].update(activation="leaky_relu", negative_slope=0.1, hidden_sizes=[]),
         "needs hidden layers"),
        (lambda m: m["architecture"].update(negative_slop=0.1), "unknown key"),
        (lambda m: m["architecture"].update(hidden_sizes=["six"]), "not a valid saved reward"),
        (lambda m: m["architecture"].pop("hidden_sizes"), "not a valid saved reward"),
        (lambda m: m.pop("architecture"), "not a valid saved reward"),
        (lambda m: m["observation_space"].update(shape=[6]), "observation_space shape"),
        (lambda m: m["action_space"].update(shape=[1, 2]), "action_space shape"),
        (lambda m: m.pop("weights_sha256"), "SHA-256"),
        (lambda m: m.update(weights_sha256="0" * 64), "SHA-256"),
    ],
)
def test_edited_manifest_is_refused(saved, edit, match):
    _edit_manifest(saved, edit)
    _refused(saved, match)


@pytest.mark.parametrize("content", [b"", b"{not json", b"[1, 2, 3]", b"\xff\xfe\x00binary", b'"just a string"'])
def test_garbage_manifest_is_refused(saved, content):
    (saved / MANIFEST_FILE).write_bytes(content)
    _refused(saved, "JSON|manifest")


@pytest.mark.parametrize("remove", [MANIFEST_FILE, WEIGHTS_FILE])
def test_missing_files_are_refused(saved, remove):
    os.remove(saved / remove)
    _refused(saved, f"{remove} is missing")


def test_missing_folder_is_refused(tmp_path):
    _refused(tmp_path / "nothing-here", "is missing")
    (tmp_path / "empty").mkdir()
    _refused(tmp_path / "empty", "is missing")


def test_a_manifest_number_past_pythons_digit_limit_is_refused_as_a_bad_file(saved):
    text = (saved / MANIFEST_FILE).read_text()
    assert '"ensemble_size": 2' in text
    (saved / MANIFEST_FILE).write_text(text.replace('"ensemble_size": 2', '"ensemble_size": ' + "9" * 5000, 1))
    _refused(saved, "not valid JSON")
