"""The gymnasium environments: checker, spaces, rollouts equal to the Rust
simulator's, autoreset and the model Jacobians."""

import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import ccrl
from conftest import REPO

SHIPPED = ["car_following_ccac_90", "car_following_drag_90", "pendulum_90", "two_tanks_ccac_pi_90",
           "car_following_linear_90"]


def shipped(name: str) -> ccrl.Experiment:
    return ccrl.Experiment.load(str(REPO / "experiments" / f"{name}.ron"))


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_plant_passes_the_gymnasium_checker(name):
    experiment = shipped(name)
    env = ccrl.make_env(experiment, horizon=10, seed=1)
    assert env.observation_space.shape == (experiment.state_dim,)
    assert env.action_space.shape == (experiment.action_dim,)
    assert env.observation_space.dtype == np.float64 and env.action_space.dtype == np.float64
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        check_env(env, skip_render_check=True)


def test_a_linear_gaussian_plant_from_ron_text():
    system = """LinearGaussian((a: [[1.0, 0.1], [0.0, 1.0]], b: [[0.0], [0.1]], d: [[0.0], [0.1]],
        reward: (state: [0.0, 0.0]), constraint: (c: [1.0, 0.0], d: 1.0),
        action_low: [-1.0], action_high: [1.0]))"""
    env = ccrl.make_env(system, horizon=5, seed=0, initial="Fixed(state: [0.0, 0.0])")
    obs, info = env.reset(seed=0)
    np.testing.assert_array_equal(obs, [0.0, 0.0])
    assert info["h"] == -1.0
    obs, reward, terminated, truncated, info = env.step(np.array([1.0]))
    assert obs[0] == 0.0 and info["cost"] == 0.0 and not terminated and not truncated
    np.testing.assert_array_equal(env.action_space.low, [-1.0])
    with pytest.raises(ccrl.CcrlError, match="a system alone needs an initial distribution"):
        ccrl.make_env(system, horizon=5)
    with pytest.raises(ccrl.CcrlError, match=r"^system:1:"):
        ccrl.make_env("NoSuchPlant(())", horizon=5, initial="Fixed(state: [0.0])")


def test_vector_rollouts_of_a_policy_are_the_evaluators_trajectories(run, tiny):
    """With evaluation's streams, the first episode of each copy is the
    trajectory `evaluate` simulates: same safe count, same returns."""
    policy = ccrl.load_policy(run.path)
    evaluation = ccrl.evaluate(policy, trajectories=300)

    env = ccrl.make_vector_env(tiny, 300, noise="eval_safety")
    obs, info = env.reset()
    safe = np.ones(300, dtype=bool)
    for t in range(tiny.horizon):
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        safe &= info["cost"] == 0.0
    assert truncated.all() and not terminated.any()
    assert safe.sum() == 300 - evaluation.eval_failures

    env = ccrl.make_vector_env(tiny, evaluation.reward_trajectories, horizon=evaluation.reward_steps,
                               noise="eval_reward")
    obs, _ = env.reset()
    returns, discount = np.zeros(evaluation.reward_trajectories), 1.0
    for t in range(evaluation.reward_steps):
        obs, reward, *_ = env.step(policy(obs))
        returns += discount * reward
        discount *= tiny.gamma
    assert abs(returns.mean() - evaluation.discounted_reward) <= 1e-9 * abs(evaluation.discounted_reward)


def test_one_env_equals_the_first_copy_of_a_vector_env(tiny):
    single = ccrl.make_env(tiny, seed=5)
    vector = ccrl.make_vector_env(tiny, 1, seed=5)
    obs, _ = single.reset(seed=5)
    vobs, _ = vector.reset(seed=5)
    np.testing.assert_array_equal(obs, vobs[0])
    for a in np.linspace(-4, 3, 10):
        obs, reward, *_ = single.step(np.array([a]))
        vobs, vreward, *_ = vector.step(np.array([[a]]))
        np.testing.assert_array_equal(obs, vobs[0])
        assert reward == vreward[0]


def test_a_step_follows_the_model(tiny):
    env = ccrl.make_env(tiny, seed=2)
    obs, _ = env.reset(seed=2)
    action = np.array([1.5])
    model = env.model_jacobians(obs, action)
    nxt, reward, _, _, info = env.step(action)
    # The noise moves only the gap (car-following: D = [0, 0, T]).
    np.testing.assert_array_equal(nxt[:2], model["next"][:2])
    assert reward == model["reward"]
    assert info["h"] == 2.0 - nxt[2]


def test_vector_env_autoresets_at_the_next_step(tiny):
    env = ccrl.make_vector_env(tiny, 8, horizon=3, seed=0)
    assert env.metadata["autoreset_mode"].value == "NextStep"
    first, _ = env.reset(seed=0)
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(np.zeros((8, 1)))
    assert truncated.all()
    obs, reward, terminated, truncated, info = env.step(np.zeros((8, 1)))
    assert not truncated.any() and np.all(reward == 0.0)
    assert np.all((obs >= [4, 5, 5]) & (obs <= [6, 7, 7])), "fresh initial states"
    assert not np.array_equal(obs, first)
    again, _ = env.reset(seed=0)
    np.testing.assert_array_equal(again, first)


def test_single_env_refuses_to_step_past_its_horizon(tiny):
    env = ccrl.make_env(tiny, horizon=2, seed=0)
    with pytest.raises(ccrl.CcrlError, match="call reset"):
        env.step(np.zeros(1))
    env.reset()
    env.step(np.zeros(1))
    *_, truncated, _ = env.step(np.zeros(1))
    assert truncated
    with pytest.raises(ccrl.CcrlError, match="call reset"):
        env.step(np.zeros(1))


def test_jacobians_match_finite_differences_on_a_nonlinear_plant():
    env = ccrl.make_env(shipped("pendulum_90"), seed=0)
    s, a = np.array([0.3, -0.2]), np.array([0.4])
    model = env.model_jacobians(s, a)
    eps = 1e-6
    for j in range(2):
        e = np.zeros(2)
        e[j] = eps
        diff = (env.model_jacobians(s + e, a)["next"] - env.model_jacobians(s - e, a)["next"]) / (2 * eps)
        np.testing.assert_allclose(model["df_ds"][:, j], diff, atol=1e-7)
        dh = (env.model_jacobians(s + e, a)["h"] - env.model_jacobians(s - e, a)["h"]) / (2 * eps)
        assert abs(model["dh_ds"][j] - dh) <= 1e-7
    diff = (env.model_jacobians(s, a + eps)["next"] - env.model_jacobians(s, a - eps)["next"]) / (2 * eps)
    np.testing.assert_allclose(model["df_da"][:, 0], diff, atol=1e-7)
    assert model["df_ds"].shape == (2, 2) and model["df_da"].shape == (2, 1) and model["dh_ds"].shape == (2,)
