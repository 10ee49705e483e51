"""The embodied haptic model: tables 2.1-2.3, eq. 2.2-2.3 training, weights, real-data training."""

import numpy as np
import pytest
import torch
from torch import nn

from howwhy.models.haptic import (
    ActionPredictor,
    Autoencoder,
    EmbodimentMapping,
    HapticConfig,
    HapticData,
    HapticModel,
    train_haptic_model,
)


def linear_shapes(module):
    return [(m.in_features, m.out_features) for m in module.modules() if isinstance(m, nn.Linear)]


def test_autoencoder_is_table_2_1_with_input_size_a_parameter():
    assert linear_shapes(Autoencoder(80)) == [
        (80, 64),
        (64, 16),
        (16, 8),
        (8, 16),
        (16, 64),
        (64, 80),
    ]
    assert linear_shapes(Autoencoder(159))[0] == (159, 64)
    reconstruction, z = Autoencoder(159)(torch.zeros(3, 159))
    assert reconstruction.shape == (3, 159) and z.shape == (3, 8)


def test_embodiment_mapping_is_table_2_2():
    mapping = EmbodimentMapping()
    assert sorted(linear_shapes(mapping)) == sorted([(3, 128), (1, 128), (256, 8)])
    assert mapping(torch.zeros(5, 4)).shape == (5, 8)


def test_action_predictor_is_table_2_3_and_start_is_all_zero():
    predictor = ActionPredictor(actions=13)
    assert sorted(linear_shapes(predictor)) == sorted([(8, 64), (13, 64), (128, 13)])
    hot = predictor.one_hot(torch.tensor([-1, 2]))
    assert hot[0].sum() == 0 and hot[1, 2] == 1 and hot[1].sum() == 1


def test_reconstruction_loss_is_eq_2_2():
    ae = Autoencoder(4)
    s = torch.randn(6, 4)
    reconstruction, _ = ae(s)
    expected = 0.5 * ((reconstruction - s) ** 2).sum(dim=1).mean()  # standardiser is identity
    assert ae.reconstruction_loss(s).item() == pytest.approx(expected.item(), rel=1e-6)


def toy_data(n=240, seed=0):
    """After action 0 the next is 1 or 2 by the sign of latent 0; otherwise current + 1 mod 4.

    (Table 2.3's predictor is additive in embedding and action before the softmax, so the toy
    task keeps the embedding's effect to one action.)"""
    rng = np.random.default_rng(seed)
    latent = rng.normal(size=(n, 3))  # 12 features with 3 degrees of freedom: 8-d embedding fits
    post = latent @ rng.normal(size=(3, 12)) + 0.05 * rng.normal(size=(n, 12))
    action = rng.integers(0, 4, n)
    sign = latent[:, 0] > 0
    following = np.where(action == 0, np.where(sign, 1, 2), (action + 1) % 4)
    # Robot sample i is the equivalent of human sample i and sees four of its features.
    robot_post = post[:60, :4] + 0.05 * rng.normal(size=(60, 4))
    keys = np.arange(n)
    return HapticData(post, action, following, robot_post, action[:60].copy(), keys, keys[:60])


def test_two_step_training_learns_and_reduces_every_loss():
    config = HapticConfig(input_size=12, actions=4, epochs=40, learning_rate=3e-3)
    data = toy_data()
    model, history = train_haptic_model(data, config, seed=0)
    assert history[-1]["reconstruct"] < history[0]["reconstruct"]
    assert history[-1]["prediction"] < 0.6 * history[0]["prediction"]
    probs = model.human_next_action_probabilities(data.human_post, data.human_action)
    assert probs.shape == (240, 4) and np.allclose(probs.sum(axis=1), 1, atol=1e-5)
    assert (probs.argmax(axis=1) == data.human_next).mean() > 0.9
    robot = model.next_action_probabilities(data.robot_post[0], 1)
    assert robot.shape == (4,) and robot.sum() == pytest.approx(1, abs=1e-5)
    # The mapping explains much of the paired human embeddings (eq. 2.3's L_mapping).
    with torch.no_grad():
        z_h = model.autoencoder.encode(torch.tensor(data.human_post[:60], dtype=torch.float32))
        z_r = model.mapping(torch.tensor(data.robot_post, dtype=torch.float32))
    residual = float(((z_r - z_h) ** 2).sum(dim=1).mean())
    assert residual < 0.7 * float(((z_h - z_h.mean(dim=0)) ** 2).sum(dim=1).mean())


def test_training_is_deterministic_given_a_seed():
    config = HapticConfig(input_size=12, actions=4, epochs=2)
    a, _ = train_haptic_model(toy_data(), config, seed=3)
    b, _ = train_haptic_model(toy_data(), config, seed=3)
    for (name, x), (_, y) in zip(a.state_dict().items(), b.state_dict().items(), strict=True):
        assert torch.equal(x, y), name


def test_weights_round_trip_and_bad_files(tmp_path):
    config = HapticConfig(input_size=12, actions=4, epochs=1, action_names=("a", "b", "c", "d"))
    model, _ = train_haptic_model(toy_data(), config, seed=0)
    path = tmp_path / "haptic.pt"
    model.save(path)
    loaded = HapticModel.load(path)
    assert loaded.config == config
    x = toy_data().robot_post[:5]
    np.testing.assert_allclose(
        loaded.next_action_probabilities(x, [0, 1, 2, 3, -1]),
        model.next_action_probabilities(x, [0, 1, 2, 3, -1]),
    )
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="junk.pt: not a haptic model weights file"):
        HapticModel.load(tmp_path / "junk.pt")
    with pytest.raises(FileNotFoundError, match="absent.pt: no such haptic model weights file"):
        HapticModel.load(tmp_path / "absent.pt")  # said to be missing, not "not a weights file"


def test_bad_training_data_is_named():
    config = HapticConfig(input_size=12, actions=4, epochs=1)
    data = toy_data()
    data.human_next[7] = 9
    with pytest.raises(ValueError, match=r"human_next\[7\] = 9"):
        train_haptic_model(data, config)
    with pytest.raises(ValueError, match="expected \\(n, 80\\)"):
        train_haptic_model(toy_data(), HapticConfig(epochs=1, actions=4))
    data = toy_data()
    data.robot_action[:] = 3
    data.human_action[data.human_action == 3] = 0
    data.human_next[:] = 0
    with pytest.raises(ValueError, match="no human post-condition of the same action"):
        train_haptic_model(data, config)
    with pytest.raises(ValueError, match="action names"):
        HapticConfig(actions=3, action_names=("a", "b"))


def test_training_on_the_real_openbottle_data_beats_the_majority_baseline():
    from howwhy.studies.bottle.haptic_training import evaluate_real_haptic

    result = evaluate_real_haptic(seed=0, epochs=15, learning_rate=1e-3)
    total = result["human_train"] + result["human_test"]
    assert total > 500 and result["human_test"] == pytest.approx(0.2 * total, abs=1)
    assert result["next_action_accuracy"] > result["baselines"]["majority_class"] + 0.2
    assert result["reconstruction_error"] < result["reconstruction_error_train_mean"]


def test_zero_epochs_is_refused_not_an_untrained_model():
    with pytest.raises(ValueError, match="epochs must be at least 1 to train, got 0"):
        train_haptic_model(toy_data(), HapticConfig(input_size=12, actions=4, epochs=0))
    HapticConfig(epochs=0)  # a config (of saved weights) may still say 0


def toy_with_robot_next(seed=0):
    data = toy_data(seed=seed)
    data.robot_next = data.human_next[:60].copy()
    return data


def test_early_stopping_keeps_the_best_held_out_epoch():
    from howwhy.models.haptic import held_out_losses

    # lr far too high for the toy task: the held-out loss turns up, training must stop
    config = HapticConfig(input_size=12, actions=4, epochs=200, learning_rate=3e-2, patience=5)
    model, history = train_haptic_model(
        toy_with_robot_next(0), config, seed=0, validation=toy_with_robot_next(1)
    )
    assert len(history) < 200  # it stopped early
    for term in ("reconstruct", "mapping", "prediction_human", "prediction_robot", "planning"):
        assert f"validation_{term}" in history[0]
    [kept] = [row for row in history if row.get("kept")]
    best = min(row["validation_prediction"] for row in history)
    assert kept["validation_prediction"] == best
    assert len(history) == kept["epoch"] + config.patience
    # the returned weights are the kept epoch's, not the last epoch's
    held = held_out_losses(model, toy_with_robot_next(1), config)
    assert held["prediction"] == pytest.approx(best, rel=1e-5)
    with pytest.raises(ValueError, match="needs a validation set"):
        train_haptic_model(toy_data(), config, seed=0)


def test_prediction_loss_human_drops_the_mapping_path_term():
    data = toy_with_robot_next()
    both = HapticConfig(input_size=12, actions=4, epochs=15, learning_rate=3e-3)
    human = HapticConfig(**{**vars(both), "prediction_loss": "human"})
    _, with_path = train_haptic_model(data, both, seed=0)
    model, without = train_haptic_model(data, human, seed=0)
    assert all(r["prediction"] == pytest.approx(r["prediction_human"]) for r in without)
    assert all(
        r["prediction"] == pytest.approx(r["prediction_human"] + r["prediction_robot"])
        for r in with_path
    )
    # only the mapping-path term teaches the robot path to predict: without it, it stays worse
    assert without[-1]["prediction_robot"] > with_path[-1]["prediction_robot"]
    with pytest.raises(ValueError, match="prediction_loss 'robot' not one of both, human"):
        HapticConfig(prediction_loss="robot")


def test_weights_travel_as_bytes():
    config = HapticConfig(input_size=12, actions=4, epochs=1)
    model, _ = train_haptic_model(toy_data(), config, seed=0)
    copy = HapticModel.from_bytes(model.to_bytes())
    x = toy_data().robot_post[:3]
    np.testing.assert_array_equal(
        copy.next_action_log_probabilities(x, [0, 1, 2]),
        model.next_action_log_probabilities(x, [0, 1, 2]),
    )
    with pytest.raises(ValueError, match="unit weights: not a haptic model weights file"):
        HapticModel.from_bytes(b"junk", "unit weights")
