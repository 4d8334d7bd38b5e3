"""Bad input is a clear Python exception, never a crash."""

import numpy as np
import pytest

import ccrl


@pytest.fixture
def policy(run):
    return ccrl.load_policy(run.path)


def test_policy_inputs_are_checked(policy):
    with pytest.raises(TypeError, match="expected dtype float64, got float32"):
        policy(np.zeros(3, dtype=np.float32))
    with pytest.raises(TypeError, match="got list"):
        policy([5.0, 6.0, 6.0])
    with pytest.raises(ValueError, match=r"expected shape \(3,\) or \(B, 3\), got \(2, 4\)"):
        policy(np.zeros((2, 4)))
    with pytest.raises(ValueError, match=r"got \(2, 3, 1\)"):
        policy(np.zeros((2, 3, 1)))
    with pytest.raises(ValueError, match="NaN at row 1, column 2 is not finite"):
        policy(np.array([[5.0, 6.0, 6.0], [5.0, 6.0, np.nan]]))
    np.testing.assert_array_equal(policy(np.zeros((5, 3))[:, :]), policy(np.zeros((3, 5)).T[:, :]))


def test_env_actions_are_checked_and_clipped(tiny):
    env = ccrl.make_env(tiny, seed=0)
    env.reset(seed=0)
    with pytest.raises(TypeError, match="action: expected dtype float64, got int64"):
        env.step(np.array([1]))
    with pytest.raises(ValueError, match=r"action: expected shape \(1,\) or \(1, 1\), got \(2,\)"):
        env.step(np.zeros(2))
    with pytest.raises(ValueError, match="not finite"):
        env.step(np.array([np.nan]))
    vec = ccrl.make_vector_env(tiny, 4, seed=0)
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"expected shape \(4, 1\), got \(3, 1\)"):
        vec.step(np.zeros((3, 1)))
    with pytest.raises(ValueError, match="one int"):
        vec.reset(seed=[1, 2])


def test_out_of_bounds_actions_are_clipped_and_reported(tiny):
    a, b = ccrl.make_env(tiny, seed=0), ccrl.make_env(tiny, seed=0)
    a.reset(seed=0)
    b.reset(seed=0)
    obs_a, reward_a, *_, info_a = a.step(np.array([50.0]))
    obs_b, reward_b, *_, info_b = b.step(np.array([3.0]))
    assert info_a["action_clipped"] and not info_b["action_clipped"]
    np.testing.assert_array_equal(obs_a, obs_b)


def test_missing_run_folders_and_bad_arguments(tiny, tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        ccrl.load_policy(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="experiment.ron"):
        ccrl.load_policy(tmp_path / "empty")
    with pytest.raises(FileNotFoundError):
        ccrl.Run(tmp_path / "nothing")
    with pytest.raises(TypeError, match="a ccrl.Policy or a callable"):
        ccrl.evaluate(42, tiny)
    with pytest.raises(ccrl.CcrlError, match="needs an experiment"):
        ccrl.evaluate(lambda s: s[:, :1])
    with pytest.raises(ccrl.CcrlError, match="num_envs"):
        ccrl.make_vector_env(tiny, 0)
    with pytest.raises(TypeError, match="ccrl.Experiment or a system"):
        ccrl.make_env(3.5)


def test_a_failing_callable_raises_its_own_error(tiny):
    def broken(states):
        raise RuntimeError("my policy broke")

    with pytest.raises(RuntimeError, match="my policy broke"):
        ccrl.evaluate(broken, tiny, trajectories=100)
    with pytest.raises(ValueError, match=r"policy output: expected shape \(100, 1\)"):
        ccrl.evaluate(lambda s: np.zeros((len(s), 2)), tiny, trajectories=100)
    with pytest.raises(ValueError, match="not finite"):
        ccrl.evaluate(lambda s: np.full(len(s), np.nan), tiny, trajectories=100)
