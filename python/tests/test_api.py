"""Round trips of the API, and results equal to the CLI's."""

import json
import subprocess

import numpy as np
import pytest

import ccrl
from conftest import REPO, TINY


def test_an_experiment_round_trips_through_its_ron_text(tiny):
    again = ccrl.Experiment.from_str(tiny.to_ron())
    assert again == tiny
    assert (tiny.name, tiny.seed, tiny.horizon, tiny.state_dim, tiny.action_dim) == ("tiny", 7, 20, 3, 1)
    assert tiny.with_seed(3).seed == 3 and tiny.with_seed(3) != tiny
    loaded = ccrl.Experiment.load(str(REPO / "experiments" / "car_following_ccac_90.ron"))
    assert loaded.name == "car_following_ccac_90" and loaded.algorithm == "CCAC"


def test_train_writes_the_run_folder_of_the_cli(run, tiny):
    for name in ["summary.json", "metrics.csv", "policy.json", "experiment.ron", "outcomes.csv", "learning_curves.png"]:
        assert (run.path / name).is_file(), name
    assert run.experiment == tiny
    summary = run.summary
    assert summary["iterations"] == 4 and summary["eval_trajectories"] == 400
    metrics = run.metrics
    iterations = np.asarray(metrics["iteration"])
    assert np.array_equal(iterations, np.arange(4))
    assert np.asarray(metrics["safe_probability"]).shape == (4,)


def test_train_refuses_a_finished_run_unless_forced(run, tiny):
    with pytest.raises(ccrl.CcrlError, match="already holds a finished run"):
        ccrl.train(tiny, out=run.path, progress=False)


def test_a_policy_answers_one_observation_and_a_batch_alike(run):
    policy = ccrl.load_policy(run.path)
    states = np.random.default_rng(0).uniform([4, 5, 5], [6, 7, 7], size=(64, 3))
    batch = policy(states)
    assert batch.shape == (64, 1) and batch.dtype == np.float64
    one = np.stack([policy(s) for s in states])
    assert one.shape == (64, 1)
    np.testing.assert_allclose(batch, one, rtol=0, atol=1e-12)
    assert np.all((batch >= -4.0) & (batch <= 3.0))
    big = policy(np.repeat(states, 200, axis=0))
    np.testing.assert_array_equal(big[::200], batch)


def test_a_batch_in_single_precision_is_close_to_double(run):
    policy = ccrl.load_policy(run.path)
    states = np.random.default_rng(1).uniform([4, 5, 5], [6, 7, 7], size=(5000, 3))
    double, single = policy(states), policy(states, precision="f32")
    # Single-precision passes: about 1e-7 relative per operation; the
    # actions span a range of 7.
    np.testing.assert_allclose(single, double, rtol=0, atol=1e-4)
    assert np.max(np.abs(single - double)) > 0, "the f32 path must not be the f64 one"
    with pytest.raises(ValueError, match="precision"):
        policy(states, precision="f16")


def test_evaluate_of_a_loaded_policy_equals_cli_eval(run, cli, copy_of):
    folder = copy_of(run)
    out = subprocess.run([cli, "eval", str(folder), "--trajectories", "300"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    expected = json.loads(out.stdout)
    got = ccrl.evaluate(ccrl.load_policy(folder), trajectories=300)
    for field in ["safe_probability", "eval_trajectories", "eval_failures", "eval_horizon",
                  "discounted_reward", "discounted_reward_std_error", "reward_steps", "reward_trajectories", "seed"]:
        assert getattr(got, field) == expected[field], field
    assert list(got.safe_probability_ci) == expected["safe_probability_ci"]
    assert got.to_dict()["eval_failures"] == expected["eval_failures"]


def test_a_callable_gets_the_same_evidence_on_the_same_streams(run, tiny):
    policy = ccrl.load_policy(run.path)
    own = ccrl.evaluate(policy, tiny)
    wrapped = ccrl.evaluate(lambda states: policy(states), tiny)
    assert wrapped.to_dict() == own.to_dict()
    other_seed = ccrl.evaluate(lambda states: policy(states), tiny, seed=8)
    assert other_seed.discounted_reward != own.discounted_reward


def test_a_numpy_policy_is_evaluated_and_its_actions_clipped(tiny):
    brake = ccrl.evaluate(lambda s: np.full(len(s), -4.0), tiny, trajectories=200)
    clipped = ccrl.evaluate(lambda s: np.full((len(s), 1), -100.0), tiny, trajectories=200)
    assert brake.to_dict() == clipped.to_dict()
    assert brake.safe_probability == 1.0 and brake.eval_failures == 0
    floor_it = ccrl.evaluate(lambda s: np.full((len(s), 1), 3.0), tiny, trajectories=200)
    assert floor_it.safe_probability < 0.9 < brake.safe_probability
    low, high = floor_it.safe_probability_ci
    assert low <= floor_it.safe_probability <= high


def test_errors_carry_the_cli_message_and_position(cli, tmp_path):
    bad = tmp_path / "bad.ron"
    bad.write_text(TINY.replace("trajectories: 128", "trajectories: -128"))
    out = subprocess.run([cli, "run", str(bad), "--out", str(tmp_path / "o")], capture_output=True, text=True)
    assert out.returncode == 2
    message = out.stderr.strip().removeprefix("error: ")
    with pytest.raises(ccrl.CcrlError) as err:
        ccrl.Experiment.load(str(bad))
    assert str(err.value) == message
    assert message.startswith(f"{bad}:7:36: ")
    invalid = TINY.replace("trajectories: 400", "trajectories: 0")
    with pytest.raises(ccrl.CcrlError, match="evaluation.trajectories: must be at least 1"):
        ccrl.Experiment.from_str(invalid)
    with pytest.raises(FileNotFoundError, match="cannot read"):
        ccrl.Experiment.load(str(tmp_path / "missing.ron"))
