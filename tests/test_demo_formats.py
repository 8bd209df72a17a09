"""Demo formats in: s3rr-gym .npz, imitation's flat .npz and folder, Minari; broken files."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import os
import sys
import warnings
import zipfile

import gymnasium as gym
import numpy as np
import pytest
from imitation.data.types import Trajectory, TrajectoryWithRew

from s3rr_gym import InvalidDemonstrationsError, as_trajectories
from s3rr_gym.demos.formats import load_demos, load_npz, save_npz


def _episodes(n=3, seed=0, obs_dim=3, act_dim=2, rews=True):
    """Episodes of different lengths with distinct values (so a mix-up shows)."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        T = 4 + 3 * i
        ep = {"obs": rng.normal(size=(T + 1, obs_dim)).astype(np.float32),
              "acts": rng.normal(size=(T, act_dim)).astype(np.float32)}
        if rews:
            ep["rews"] = rng.normal(size=T).astype(np.float32)
        out.append(ep)
    return out


def _same(trajs, episodes):
    assert len(trajs) == len(episodes)
    for t, ep in zip(trajs, episodes):
        np.testing.assert_array_equal(t.obs, ep["obs"])
        np.testing.assert_array_equal(t.acts, ep["acts"])
        if "rews" in ep:
            assert isinstance(t, TrajectoryWithRew)
            np.testing.assert_array_equal(t.rews, ep["rews"])


# -- the s3rr-gym layout ---------------------------------------------------------------------
def test_npz_roundtrip_keeps_every_episode_in_order(tmp_path):
    eps = _episodes()
    trajs = as_trajectories(eps)
    trajs[1] = TrajectoryWithRew(obs=trajs[1].obs, acts=trajs[1].acts, infos=None, terminal=False,
                                 rews=trajs[1].rews)
    path = save_npz(tmp_path / "demos", trajs, returns=[1.0, 2.0, 3.0])
    assert path.name == "demos.npz"
    with np.load(path) as f:  # the documented key layout
        assert {"obs_0", "acts_0", "rews_0", "terminal_0", "obs_2", "returns"} <= set(f.files)
    back = load_demos(path)
    _same(back, eps)
    assert [t.terminal for t in back] == [True, False, True]
    # str paths go through as_trajectories too
    _same(as_trajectories(str(path)), eps)


def test_npz_without_rewards_gives_plain_trajectories(tmp_path):
    eps = _episodes(rews=False)
    np.savez(tmp_path / "d.npz", **{f"{k}_{i}": ep[k] for i, ep in enumerate(eps) for k in ep})
    back = load_npz(tmp_path / "d.npz")
    assert all(type(t) is Trajectory for t in back)
    _same(back, eps)


def test_run_dataset_npz_is_a_valid_trajectory_file(tmp_path):
    # a run folder's dataset.npz adds eta / source / returns next to the episodes
    eps = _episodes(2)
    arrays = {f"{k}_{i}": ep[k] for i, ep in enumerate(eps) for k in ep}
    arrays.update(eta=np.array([0.0, 1.0]), source=np.array(["noise", "noise"]),
                  reference_return=np.array([1.0, 0.0]))
    np.savez_compressed(tmp_path / "dataset.npz", **arrays)
    _same(load_demos(tmp_path / "dataset.npz"), eps)


# -- imitation's formats ------------------------------------------------------------------------
def test_imitation_flat_npz_is_split_into_episodes(tmp_path):
    eps = _episodes()
    lengths = [len(e["acts"]) for e in eps]
    np.savez(
        tmp_path / "flat.npz",
        obs=np.concatenate([e["obs"] for e in eps]), acts=np.concatenate([e["acts"] for e in eps]),
        rews=np.concatenate([e["rews"] for e in eps]), indices=np.cumsum(lengths)[:-1],
        terminal=np.array([True, False, True]),
    )
    back = load_demos(tmp_path / "flat.npz")
    _same(back, eps)
    assert [t.terminal for t in back] == [True, False, True]


def test_imitation_trajectory_folder(tmp_path):
    from imitation.data import serialize

    eps = _episodes()
    serialize.save(tmp_path / "trajs", as_trajectories(eps))
    _same(load_demos(tmp_path / "trajs"), eps)


def test_imitation_folder_is_read_without_serialize_or_jsonpickle(tmp_path, monkeypatch):
    # imitation's serialize.load decodes the infos column with jsonpickle (which can run code
    # from the file); the package reads the array columns itself and never decodes infos
    import jsonpickle
    from imitation.data import serialize

    eps = _episodes()
    trajs = [dataclasses.replace(t, infos=np.array([{"k": i}] * len(t.acts))) for i, t in enumerate(as_trajectories(eps))]
    serialize.save(tmp_path / "trajs", trajs)

    def refuse(*args, **kwargs):
        raise AssertionError("must not be called")

    monkeypatch.setattr(serialize, "load", refuse)
    monkeypatch.setattr(jsonpickle, "decode", refuse)
    back = load_demos(tmp_path / "trajs")
    _same(back, eps)
    assert all(t.infos is None for t in back)


# -- broken files --------------------------------------------------------------------------------
def _bad(path, *fragments):
    with pytest.raises(InvalidDemonstrationsError) as info:
        as_trajectories(str(path))
    msg = str(info.value)
    for frag in fragments:
        assert frag in msg, msg
    return msg


def test_missing_file_names_the_path(tmp_path):
    _bad(tmp_path / "nope.npz", "nope.npz", "does not exist")


def test_truncated_npz(tmp_path):
    save_npz(tmp_path / "ok.npz", _episodes())
    (tmp_path / "cut.npz").write_bytes((tmp_path / "ok.npz").read_bytes()[:150])
    _bad(tmp_path / "cut.npz", "cut.npz", "damaged")


def test_damaged_member_inside_a_valid_zip(tmp_path):
    eps = _episodes()
    arrays = {f"{k}_{i}": ep[k] for i, ep in enumerate(eps) for k in ep}
    with zipfile.ZipFile(tmp_path / "d.npz", "w") as z:  # an npz is a zip of .npy files
        for k, v in arrays.items():
            z.writestr(k + ".npy", b"\x93NUMPY garbage that is no array header" if k == "acts_1" else _npy(v))
    _bad(tmp_path / "d.npz", "d.npz")


def _npy(a):
    import io

    buf = io.BytesIO()
    np.save(buf, a)
    return buf.getvalue()


def test_not_an_npz_at_all(tmp_path):
    (tmp_path / "junk.npz").write_bytes(b"these are not the demos you are looking for" * 10)
    _bad(tmp_path / "junk.npz", "junk.npz")
    np.save(tmp_path / "single.npy", np.zeros((3, 2)))
    _bad(tmp_path / "single.npy", "single array")


def test_missing_acts_and_gaps_are_named(tmp_path):
    eps = _episodes()
    arrays = {f"{k}_{i}": ep[k] for i, ep in enumerate(eps) for k in ep}
    del arrays["acts_1"]
    np.savez(tmp_path / "noacts.npz", **arrays)
    _bad(tmp_path / "noacts.npz", "acts_1")
    arrays = {f"{k}_{i}": ep[k] for i, ep in enumerate(eps) for k in ep if i != 1}
    np.savez(tmp_path / "gap.npz", **arrays)
    _bad(tmp_path / "gap.npz", "obs_1", "without gaps")
    arrays = {f"{k}_{i}": ep[k] for i, ep in enumerate(eps) for k in ep}
    del arrays["rews_2"]
    np.savez(tmp_path / "somerews.npz", **arrays)
    _bad(tmp_path / "somerews.npz", "episode 2", "all or none")


def test_wrong_lengths_name_the_episode(tmp_path):
    eps = _episodes()
    eps[2]["obs"] = eps[2]["obs"][:-1]  # T observations instead of T + 1
    save = {f"{k}_{i}": ep[k] for i, ep in enumerate(eps) for k in ep}
    np.savez(tmp_path / "len.npz", **save)
    _bad(tmp_path / "len.npz", "episode 2", "len(obs) == len(acts) + 1")


def test_object_arrays_are_refused_not_unpickled(tmp_path):
    eps = _episodes()
    ragged = np.empty(len(eps), dtype=object)
    ragged[:] = [e["obs"] for e in eps]
    np.savez(tmp_path / "obj0.npz", obs_0=ragged, acts_0=eps[0]["acts"])
    _bad(tmp_path / "obj0.npz", "pickled", "obs_0")
    acts = np.empty(len(eps), dtype=object)
    acts[:] = [e["acts"] for e in eps]
    np.savez(tmp_path / "obj.npz", obs=ragged, acts=acts)
    _bad(tmp_path / "obj.npz", "per-episode keys")


def test_npz_without_episode_keys(tmp_path):
    np.savez(tmp_path / "other.npz", weights=np.zeros(3))
    _bad(tmp_path / "other.npz", "obs_0", "weights")


def test_bad_imitation_flat_layout(tmp_path):
    eps = _episodes()
    np.savez(tmp_path / "flat.npz", obs=np.concatenate([e["obs"] for e in eps])[:-1],
             acts=np.concatenate([e["acts"] for e in eps]), indices=np.array([4, 11]))
    _bad(tmp_path / "flat.npz", "len(obs) == len(acts) + episodes")


def test_damaged_imitation_folder_and_unknown_folder(tmp_path):
    (tmp_path / "trajs").mkdir()
    (tmp_path / "trajs" / "dataset_info.json").write_text("{ not json")
    _bad(tmp_path / "trajs", "imitation trajectory folder")
    (tmp_path / "empty").mkdir()
    _bad(tmp_path / "empty", "neither a Minari dataset")


# -- Minari ------------------------------------------------------------------------------------------
@pytest.fixture
def minari_dataset(tmp_path, monkeypatch):
    """A 3-episode Pendulum dataset recorded with Minari's own DataCollector, kept
    under tmp_path; returns (dataset id, the episodes as the env produced them)."""
    for module, install in (("minari", "pip install 's3rr-gym[minari]'"), ("jax", "pip install 'minari[create]'")):
        if importlib.util.find_spec(module) is None:
            if os.environ.get("S3RR_REQUIRE_MINARI", "") not in ("", "0"):  # CI's modern lane
                pytest.fail(f"{module} is not installed but S3RR_REQUIRE_MINARI is set ({install})")
            pytest.skip(f"recording a Minari dataset needs {module}: {install}")
    from minari import DataCollector

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    env = DataCollector(gym.make("Pendulum-v1", max_episode_steps=15), record_infos=False)
    rng = np.random.default_rng(0)
    truth = []
    for ep in range(3):
        o, _ = env.reset(seed=ep)
        obs, acts, rews = [o], [], []
        while True:
            a = rng.uniform(-2, 2, size=(1,)).astype(np.float32)
            o, r, term, trunc, _ = env.step(a)
            obs.append(o)
            acts.append(a)
            rews.append(r)
            if term or trunc:
                break
        truth.append({"obs": np.array(obs, np.float32), "acts": np.array(acts, np.float32),
                      "rews": np.array(rews, np.float32)})
    with warnings.catch_warnings():  # minari asks for author, code link, ... metadata
        warnings.simplefilter("ignore", UserWarning)
        env.create_dataset(dataset_id="s3rrtest/pendulum-v0", algorithm_name="random")
    env.close()
    return "s3rrtest/pendulum-v0", truth, tmp_path / "minari" / "s3rrtest" / "pendulum-v0"


def test_minari_dataset_by_id_folder_and_object(minari_dataset):
    import minari

    dataset_id, truth, folder = minari_dataset
    for source in (f"minari:{dataset_id}", dataset_id, folder, minari.load_dataset(dataset_id)):
        trajs = as_trajectories(source)
        assert all(isinstance(t, TrajectoryWithRew) for t in trajs)
        for t, ep in zip(trajs, truth):
            np.testing.assert_allclose(t.obs, ep["obs"], rtol=1e-6)
            np.testing.assert_allclose(t.acts, ep["acts"], rtol=1e-6)
            np.testing.assert_allclose(t.rews, ep["rews"], rtol=1e-6)
        assert len(trajs) == len(truth)
        assert not any(t.terminal for t in trajs)  # time-limit truncations, not terminations


def test_damaged_and_unknown_minari_datasets(minari_dataset, tmp_path):
    dataset_id, _, folder = minari_dataset
    with pytest.raises(InvalidDemonstrationsError, match="no local Minari dataset"):
        as_trajectories("minari:s3rrtest/absent-v0")
    (folder / "data" / "main_data.hdf5").write_bytes(b"not an hdf5 file")
    with pytest.raises(InvalidDemonstrationsError, match="Minari"):
        as_trajectories(f"minari:{dataset_id}")
    meta = folder / "data" / "metadata.json"
    meta.write_text(json.dumps({"nonsense": True}))
    with pytest.raises(InvalidDemonstrationsError, match="Minari"):
        as_trajectories(folder)


def test_minari_without_the_extra_says_how_to_install(monkeypatch):
    from s3rr_gym.errors import MissingDependencyError

    monkeypatch.setitem(sys.modules, "minari", None)  # import minari -> ImportError
    with pytest.raises(MissingDependencyError, match=r"s3rr-gym\[minari\]"):
        as_trajectories("minari:some/dataset-v0")
