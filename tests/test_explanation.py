"""Explanation HMM: the jitted forward filter against the enumerated numpyro model; eq. 4.7."""

import jax.numpy as jnp
import numpy as np
import pytest
from numpyro.contrib.funsor import enum, log_density

from howwhy.inference.hmm import ExplanationChooser, fit_utility_hmm, forward_filter
from howwhy.models.explanation import (
    ATTRIBUTES,
    CLAUSE_WORDS,
    DEFAULT_EXPLAINER,
    SCORES,
    TYPICAL_EXPLANATION,
    Explanation,
    FluentClause,
    Proposal,
    UtilityHMM,
    attribute_vector,
    explanation_cost,
    explanation_hmm,
    full_forms,
    log_emission,
    log_transition,
    render,
    ritualized_forms,
)

RNG = np.random.default_rng(0)
PARAMS = UtilityHMM(
    initial=[0.5, 0.3, 0.2],
    transition=np.full((3, 3), 0.1) + 0.7 * np.eye(3),
    drift=RNG.normal(size=(2, 3)),
    weights=RNG.normal(size=(3, 6)),
    bias=RNG.normal(size=3),
    cutpoints=[-2.0, -0.5, 0.5, 2.0],
)


def random_sequences(n=4, t=7, seed=1):
    rng = np.random.default_rng(seed)
    attributes = rng.integers(0, 2, (n, t, len(ATTRIBUTES))).astype(float)
    return attributes, rng.random((n, t)), rng.integers(0, 5, (n, t))


def test_forward_filter_marginal_matches_the_enumerated_numpyro_model():
    attributes, common_mind, scores = random_sequences()
    lengths = np.array([7, 5, 3, 1])
    _, log_z = forward_filter(PARAMS, attributes, common_mind, scores, lengths)
    model = enum(explanation_hmm, first_available_dim=-3)
    data = tuple(jnp.asarray(x) for x in (attributes, common_mind, scores, lengths))
    reference, _ = log_density(model, data, {"params": PARAMS}, {})
    np.testing.assert_allclose(log_z.sum(), float(reference), rtol=1e-5)


def test_forward_filter_matches_brute_force_enumeration():
    attributes, common_mind, scores = random_sequences(n=1, t=4, seed=2)
    _, log_z = forward_filter(PARAMS, attributes, common_mind, scores)
    log_f = np.asarray(log_emission(PARAMS, attributes[0]))
    previous = np.vstack([np.zeros((1, 6)), attributes[0, :-1]])
    log_k = np.asarray(log_transition(PARAMS, previous, common_mind[0]))
    total = 0.0
    for path in np.ndindex(3, 3, 3, 3):
        lp = np.log(PARAMS.initial[path[0]]) + log_f[0, path[0], scores[0, 0]]
        for t in range(1, 4):
            lp += log_k[t, path[t - 1], path[t]] + log_f[t, path[t], scores[0, t]]
        total += np.exp(lp)
    np.testing.assert_allclose(log_z[0], np.log(total), rtol=1e-5)


def test_chooser_expected_scores_follow_eq_4_8_and_its_filter_matches():
    forms = full_forms()
    costs = [explanation_cost(a) for a in forms]
    chooser = ExplanationChooser(PARAMS, forms, costs, cost_weight=0.0)
    attributes, common_mind, scores = [], [], []
    for t, score in enumerate([4, 2, 5]):
        index = chooser.choose(0.1 * t)
        expected = chooser.expected_scores(0.1 * t)
        predicted = chooser.predicted_state(0.1 * t)
        p_score = np.exp(np.asarray(log_emission(PARAMS, forms[index])))
        assert expected[index] == pytest.approx(predicted @ p_score @ np.array(SCORES), rel=1e-5)
        assert index == int(np.argmax(expected))
        chooser.observe(index, score, 0.1 * t)
        attributes.append(forms[index])
        common_mind.append(0.1 * t)
        scores.append(score - 1)
    alphas, _ = forward_filter(
        PARAMS, np.array([attributes]), np.array([common_mind]), np.array([scores])
    )
    np.testing.assert_allclose(chooser.alpha, alphas[0, -1], rtol=1e-5)


def test_a_large_cost_weight_picks_the_shortest_form():
    forms = ritualized_forms()
    costs = np.array([explanation_cost(a) for a in forms])
    chooser = ExplanationChooser(DEFAULT_EXPLAINER, forms, costs, cost_weight=100.0)
    assert costs[chooser.choose(0.0)] == costs.min()
    with pytest.raises(ValueError, match="satisfaction score"):
        chooser.observe(0, 9, 0.0)


def test_an_explanation_is_structured_and_rendered_once():
    place = Proposal(2, "device", "device", (3, 4))
    clauses = (FluentClause("devices", 0.54, 1), FluentClause("explored", -1.2, 0))
    explanation = Explanation(place, clauses, belief=(0.1, 0.2, 0.3, 0.4))
    assert explanation.stated() == {"devices": (0.5, 0.1), "explored": (-1.0, 1.0)}
    assert (
        explanation.attributes.tolist()
        == attribute_vector(["devices", "explored", "belief"]).tolist()
    )
    assert render(explanation) == (
        "Scout 2: we can investigate the suspicious device in square 2 on the map, because it"
        " investigates about 0.5 more suspicious devices; it reveals about 1 fewer tile; we"
        " think your priorities are time 10%, devices 20%, explored 30%, resources 40%."
    )
    # a zero amount stays in the message (read as "about none") but is not worded
    quiet = Explanation(place, (FluentClause("time", 0.4, 0),), observation=(0, 1))
    assert quiet.stated() == {"time": (0.0, 1.0)}
    assert render(quiet).endswith("on the map, because we have seen 1 resource.")
    with pytest.raises(ValueError, match="heading 'north'"):
        Proposal(1, "device", "north")
    with pytest.raises(ValueError, match="needs its square"):
        Proposal(1, "device", "device")
    with pytest.raises(ValueError, match="in .* order"):
        Explanation(place, clauses[::-1])
    with pytest.raises(ValueError, match="attribute 'colour'"):
        attribute_vector(["colour"])
    assert len(ritualized_forms()) == 2 ** len(ATTRIBUTES) - 1
    assert np.all(full_forms()[:, :4] == 1)


def test_the_cost_of_eq_4_7_is_each_clauses_words_at_a_typical_round():
    """cost(a^E) is defined on the attributes; at the typical round it is the words the
    clauses add to the proposal (the earlier word-counting cost, values unchanged)."""
    bare = Explanation(TYPICAL_EXPLANATION.proposal)
    for form in ritualized_forms():
        used = [a for a, u in zip(ATTRIBUTES, form, strict=True) if u]
        typical = Explanation(
            bare.proposal,
            tuple(c for c in TYPICAL_EXPLANATION.fluents if c.fluent in used),
            TYPICAL_EXPLANATION.observation if "observation" in used else None,
            TYPICAL_EXPLANATION.belief if "belief" in used else None,
        )
        words = len(render(typical).split()) - len(render(bare).split())
        assert explanation_cost(form) == words
    assert explanation_cost(attribute_vector(["time"])) == CLAUSE_WORDS["time"] + 1
    assert explanation_cost(np.zeros(len(ATTRIBUTES))) == 0.0


def test_bad_parameters_are_refused_with_the_field_name():
    values = PARAMS.as_dict()
    values["transition"] = [[0.5, 0.5, 0.5]] * 3
    with pytest.raises(ValueError, match="transition"):
        UtilityHMM(**values)
    values = PARAMS.as_dict()
    values["cutpoints"] = [0, 0, 1, 2]
    with pytest.raises(ValueError, match="cutpoints"):
        UtilityHMM(**values)


@pytest.mark.slow
def test_fit_raises_the_likelihood_over_the_prior_guess():
    attributes, common_mind, scores = random_sequences(n=12, t=10, seed=3)
    lengths = np.full(12, 10)
    fitted, _ = fit_utility_hmm(attributes, common_mind, scores, lengths, steps=800)
    fit_ll = forward_filter(fitted, attributes, common_mind, scores)[1].sum()
    prior_ll = forward_filter(DEFAULT_EXPLAINER, attributes, common_mind, scores)[1].sum()
    assert fit_ll > prior_ll


def test_the_filtered_model_has_the_density_of_the_enumerated_one():
    from numpyro.infer.util import log_density as plain_log_density

    from howwhy.inference.hmm import marginal_explanation_hmm

    attributes, common_mind, scores = random_sequences(n=3, t=5, seed=4)
    data = tuple(jnp.asarray(x) for x in (attributes, common_mind, scores, np.array([5, 4, 2])))
    sites = {
        "initial": jnp.array([0.2, 0.5, 0.3]),
        "transition": jnp.asarray(PARAMS.transition),
        "drift": jnp.asarray(PARAMS.drift),
        "weights": jnp.asarray(PARAMS.weights),
        "bias": jnp.asarray(PARAMS.bias),
        "cut_base": jnp.asarray(-1.0),
        "cut_gaps": jnp.array([0.5, 1.0, 0.7]),
    }
    enumerated, _ = log_density(enum(explanation_hmm, first_available_dim=-3), data, {}, sites)
    filtered, _ = plain_log_density(marginal_explanation_hmm, data, {}, sites)
    np.testing.assert_allclose(float(filtered), float(enumerated), rtol=1e-5)


@pytest.mark.slow
def test_the_enumerated_fit_runs_and_beats_the_prior_guess():
    attributes, common_mind, scores = random_sequences(n=6, t=6, seed=5)
    lengths = np.full(6, 6)
    fitted, _ = fit_utility_hmm(
        attributes, common_mind, scores, lengths, steps=300, enumerate_states=True
    )
    fit_ll = forward_filter(fitted, attributes, common_mind, scores)[1].sum()
    prior_ll = forward_filter(DEFAULT_EXPLAINER, attributes, common_mind, scores)[1].sum()
    assert fit_ll > prior_ll
