"""``surg-envs collect``: Minari datasets of every env's reference controller, their metadata, and replay."""

import json

import gymnasium as gym

import numpy as np
import pytest

pytest.importorskip("minari")
pytest.importorskip("jax")

import minari  # noqa: E402

from agents.datasets import collect, reference_policy_factory, replay_errors, surg_envs_metadata  # noqa: E402
from surg_envs.app.cli import main  # noqa: E402
from surg_envs.registration import ENVS  # noqa: E402

SHORT = {"horizon_s": 0.3}


@pytest.fixture(autouse=True)
def minari_dir(tmp_path, monkeypatch):
    """Minari's data path goes to the test's temporary directory, never the user's home."""
    path = tmp_path / "minari"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(path))
    return path


@pytest.mark.parametrize("row", ENVS, ids=[e.id for e in ENVS])
def test_collect_records_a_replayable_dataset_with_metadata(row, minari_dir, capsys):
    policy = row.reference_policy or "zero"
    ds_id = f"test/{row.id.split('/')[-1].split('-')[0].lower()}-v0"
    code = main(["collect", "--env", row.id, "--policy", policy, "--episodes", "2", "--seed", "7",
                 "--env-kwargs", json.dumps(SHORT), "--dataset-id", ds_id])
    out = capsys.readouterr()
    assert code == 0, out.err
    assert "[collect 2/2]" in out.err and "left" in out.err  # per-episode progress with time left
    assert (minari_dir / ds_id).is_dir()
    ds = minari.load_dataset(ds_id)
    assert ds.total_episodes == 2 and ds.spec.env_spec.id == row.id
    # the row's registered kwargs and the user's, as the dataset's JSON stores them (tuples come back as lists)
    full = json.loads(json.dumps({**gym.spec(row.id).kwargs, **SHORT}))
    assert ds.spec.env_spec.kwargs == full
    meta = surg_envs_metadata(ds)
    assert meta["policy"]["name"] == policy and isinstance(meta["policy"]["params"], dict)
    assert meta["seeds"] == [7, 8] and meta["env_kwargs"] == SHORT
    assert [int(m["seed"]) for m in ds.storage.get_episode_metadata([0, 1])] == [7, 8]  # episode i: seed S+i
    assert meta["versions"]["gymnasium"] and meta["versions"]["minari"] and meta["versions"]["mujoco"]
    assert ds.storage.metadata["algorithm_name"] == policy
    ep = next(ds.iterate_episodes([0]))
    n = len(ep.actions)
    assert ep.observations.shape == (n + 1,) + ds.observation_space.shape
    assert ep.rewards.shape == ep.terminations.shape == ep.truncations.shape == (n,)
    assert ep.truncations[-1] or ep.terminations[-1]
    assert "termination_reason" in ep.infos and "sim_unstable" in ep.infos
    assert len(ep.infos["sim_unstable"]) == n + 1  # reset info and every step
    env = ds.recover_environment()
    assert env.spec.id == row.id and env.spec.kwargs == full
    env.close()
    assert replay_errors(ds) == [0.0, 0.0]


def test_replay_detects_a_different_seed(minari_dir):
    """The replay check can fail: the recorded seed matters (TrocarTeleop draws depth and stiffness)."""
    env_id = "SurgEnvs/TrocarTeleop-v0"
    ds = collect(env_id, reference_policy_factory("hybrid_ls"), "test/seed-v0", episodes=1, seed=3,
                 env_kwargs=SHORT, policy_name="hybrid_ls", progress=False)
    assert replay_errors(ds) == [0.0]
    orig = ds.storage.get_episode_metadata

    def wrong_seed(indices):
        return [dict(m, seed=m["seed"] + 1) for m in orig(indices)]

    ds.storage.get_episode_metadata = wrong_seed
    assert replay_errors(ds)[0] > 1e-6


def test_collect_errors_are_one_line(minari_dir, capsys):
    args = ["collect", "--env", "SurgEnvs/TrocarTeleop-v0", "--policy", "zero", "--episodes", "1",
            "--env-kwargs", json.dumps(SHORT)]
    assert main(args + ["--dataset-id", "no-version"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "NAMESPACE/NAME-vK" in err
    assert main(args + ["--dataset-id", "test/zero-v0", "--quiet"]) == 0
    capsys.readouterr()
    assert main(args + ["--dataset-id", "test/zero-v0", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--overwrite" in err
    assert main(args + ["--dataset-id", "test/zero-v0", "--quiet", "--overwrite"]) == 0
    assert main(["collect", "--env", "SurgEnvs/TrocarTeleop-v0", "--policy", "zero", "--dataset-id", "test/x-v0",
                 "--env-kwargs", '{"horizn_s": 1}']) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "horizn_s" in err and "horizon_s" in err


def test_collected_actions_are_what_the_env_received(minari_dir):
    """Actions are cast to the action space's dtype before they are applied, so replay is exact."""
    ds = collect("SurgEnvs/BeatingHeart-v0", reference_policy_factory("random"), "test/rand-v0", episodes=1,
                 env_kwargs=SHORT, policy_name="random", progress=False)
    ep = next(ds.iterate_episodes())
    assert ep.actions.dtype == ds.action_space.dtype
    assert np.all(np.abs(ep.actions) <= 1.0)
    assert replay_errors(ds) == [0.0]
