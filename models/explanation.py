"""Explanations: attributed templates with costs, and the HMM over the commander's mental utility.

Section 4.2.3: an explanation m^E fills template slots ("what": fluent consequences, what was
observed, the belief over theta) and has an attribute vector a^E (which slots it uses) and a
cost (its length in words). The commander's mental utility v of explanations is a hidden
Markov chain: transition K(a^E_{t-1}, o_t) = p(v_t | v_{t-1}, a^E_{t-1}, o_t), emission
F(a^E) = p(ss | v_t, a^E) over a satisfaction score ss in 1..5. ``explanation_hmm`` declares
it in numpyro with the discrete state enumerated (funsor), for fitting and as the reference
for the hand-written forward filter in ``howwhy.inference.hmm``.
"""

from __future__ import annotations

import itertools
import re
from dataclasses import dataclass, fields

import jax
import jax.numpy as jnp
import numpy as np
import numpyro
import numpyro.distributions as dist
from jax.nn import log_softmax
from numpyro.contrib.control_flow import scan
from numpyro.ops.indexing import Vindex

# Attribute slots a^E: the four fluent consequences ("what" of the plan), the observation and
# the belief over theta ("what" of the state and mind).
ATTRIBUTES = ("time", "devices", "explored", "resources", "observation", "belief")
N_FLUENT_ATTRIBUTES = 4
# The commander's utility states v (section 4.2.3 leaves their number open).
UTILITY_STATES = ("detail", "brevity", "context")
SCORES = (1, 2, 3, 4, 5)  # satisfaction score ss

PROPOSAL_TEMPLATES = {
    "destination": "Scout {scout}: we can keep moving toward the destination",
    "device": "Scout {scout}: we can investigate the suspicious device near {target}",
    "explore": "Scout {scout}: we can explore the unknown area near {target}",
    "resource": "Scout {scout}: we can collect the resource near {target}",
}
CLAUSE_TEMPLATES = {
    "time": "it {time_verb} about {time_rounds} rounds on the way to the destination",
    "devices": "it investigates about {devices} suspicious devices",
    "explored": "it reveals about {explored} tiles",
    "resources": "it collects about {resources} resources",
    "observation": "we have seen {seen_devices} suspicious devices and {seen_resources} resources",
    "belief": "we think your priorities are {belief_text}",
}
# Slot values of a typical round, to price every attribute form once (the cost of eq. 4.7).
TYPICAL_SLOTS = {
    "time_verb": "saves",
    "time_rounds": 2,
    "devices": "0.5 more",
    "explored": "12 more",
    "resources": "0.5 more",
    "seen_devices": 3,
    "seen_resources": 3,
    "belief_text": "time 25%, devices 25%, explored 25%, resources 25%",
}


def attribute_vector(names) -> np.ndarray:
    """The 0/1 attribute vector a^E of an explanation using the slots ``names``."""
    unknown = [n for n in names if n not in ATTRIBUTES]
    if unknown:
        raise ValueError(f"unknown explanation attribute {unknown[0]!r} (known: {ATTRIBUTES})")
    return np.array([float(a in names) for a in ATTRIBUTES])


def full_forms() -> np.ndarray:
    """Candidates of the explanation group: every fluent slot, with or without each context slot."""
    context = list(itertools.product((0.0, 1.0), repeat=len(ATTRIBUTES) - N_FLUENT_ATTRIBUTES))
    return np.array([[1.0] * N_FLUENT_ATTRIBUTES + list(c) for c in context])


def ritualized_forms() -> np.ndarray:
    """Candidates of the ritualised group (section 4.2.4): every non-empty subset of slots."""
    subsets = itertools.product((0.0, 1.0), repeat=len(ATTRIBUTES))
    return np.array([s for s in subsets if any(s)])


def fill_explanation(subgoal: str, attributes: np.ndarray, slots: dict) -> str:
    """The sentence of one scout's proposal followed by the clauses its attributes select."""
    if subgoal not in PROPOSAL_TEMPLATES:
        raise ValueError(f"unknown sub-goal {subgoal!r} (known: {tuple(PROPOSAL_TEMPLATES)})")
    try:
        text = PROPOSAL_TEMPLATES[subgoal].format(**slots)
        clauses = [
            CLAUSE_TEMPLATES[name].format(**slots)
            for name, used in zip(ATTRIBUTES, attributes, strict=True)
            if used
        ]
    except KeyError as error:
        raise ValueError(f"explanation slot {error.args[0]!r} has no value") from None
    return text + (", because " + "; ".join(clauses) if clauses else "") + "."


# How a reader recovers the number a fluent clause states: the clause's pattern, the slot
# holding the number, and the word that makes it negative ("costs" rounds, "fewer" devices).
_CLAUSE_NUMBER = {
    "time": (r"it (saves|costs) about (\d+(?:\.\d+)?) rounds", "costs"),
    "devices": (r"it investigates about (\d+(?:\.\d+)?) (more|fewer) suspicious devices", "fewer"),
    "explored": (r"it reveals about (\d+(?:\.\d+)?) (more|fewer) tiles", "fewer"),
    "resources": (r"it collects about (\d+(?:\.\d+)?) (more|fewer) resources", "fewer"),
}


def read_fluent_clauses(text: str) -> dict[str, tuple[float, float]]:
    """What an explanation's fluent clauses state, as a reader takes it from the words.

    Returns ``{fluent attribute: (amount, resolution)}`` for every fluent clause in ``text``:
    the signed amount in the clause's own unit (rounds saved, devices, tiles, resources more)
    and the resolution of its wording (1 for "about 2", 0.1 for "about 0.4"), the precision the
    text carries. The inverse of ``fill_explanation`` on the ``CLAUSE_TEMPLATES`` clauses.
    """
    stated = {}
    for name, (pattern, negative) in _CLAUSE_NUMBER.items():
        match = re.search(pattern, text)
        if match is None:
            continue
        words = match.groups()
        number = words[1] if name == "time" else words[0]
        sign = -1.0 if negative in words else 1.0
        decimals = len(number.split(".")[1]) if "." in number else 0
        stated[name] = (sign * float(number), 10.0**-decimals)
    return stated


def explanation_cost(attributes: np.ndarray, slots: dict) -> float:
    """cost(m^E) of eq. 4.7: the number of words the attribute clauses add."""
    text = fill_explanation("destination", attributes, {"scout": 1, "target": "", **slots})
    base = fill_explanation("destination", np.zeros(len(ATTRIBUTES)), {"scout": 1, "target": ""})
    return float(len(text.split()) - len(base.split()))


@dataclass(frozen=True)
class UtilityHMM:
    """Parameters of the mental-utility HMM (arrays as nested lists in JSON).

    ``initial`` (V,) p(v_1); ``transition`` (V, V) base p(v_t | v_{t-1}); ``drift`` (2, V)
    log-weights by which the transition features x = (share of slots used by a^E_{t-1},
    common-mind level o_t) tilt the next state; ``weights`` (V, A) and ``bias`` (V,) the
    ordered-logistic predictor of ss per state; ``cutpoints`` (4,) increasing.
    """

    initial: np.ndarray
    transition: np.ndarray
    drift: np.ndarray
    weights: np.ndarray
    bias: np.ndarray
    cutpoints: np.ndarray

    def __post_init__(self):
        v, a = len(UTILITY_STATES), len(ATTRIBUTES)
        shapes = {
            "initial": (v,),
            "transition": (v, v),
            "drift": (2, v),
            "weights": (v, a),
            "bias": (v,),
            "cutpoints": (len(SCORES) - 1,),
        }
        for name, shape in shapes.items():
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != shape:
                raise ValueError(f"UtilityHMM.{name}: shape {value.shape}, expected {shape}")
            object.__setattr__(self, name, value)
        for name, value in (("initial", self.initial), ("transition", self.transition)):
            if np.any(value < 0) or not np.allclose(value.sum(-1), 1.0, atol=1e-5):
                raise ValueError(f"UtilityHMM.{name}: rows must be probabilities, got {value}")
        if np.any(np.diff(self.cutpoints) <= 0):
            raise ValueError(f"UtilityHMM.cutpoints must increase, got {self.cutpoints}")

    def as_dict(self) -> dict:
        return {f.name: np.asarray(getattr(self, f.name)).tolist() for f in fields(self)}


# The scouts' prior guess of the commander's utility HMM before any fitting (a choice): sticky
# states; "detail" likes every slot, "brevity" dislikes each slot, "context" likes the
# observation and belief slots; no drift.
DEFAULT_EXPLAINER = UtilityHMM(
    initial=[1 / 3, 1 / 3, 1 / 3],
    transition=[[0.8, 0.1, 0.1], [0.1, 0.8, 0.1], [0.1, 0.1, 0.8]],
    drift=np.zeros((2, 3)),
    weights=[[0.5] * 6, [-0.5] * 6, [0.1, 0.1, 0.1, 0.1, 1.0, 1.0]],
    bias=[0.0, 2.0, 0.0],
    cutpoints=[-1.5, -0.5, 0.5, 1.5],
)


def transition_features(previous_attributes, common_mind):
    """x(a^E_{t-1}, o_t): the share of slots the previous explanation used, and o_t."""
    share = jnp.sum(previous_attributes, axis=-1) / len(ATTRIBUTES)
    return jnp.stack([share, common_mind], axis=-1)


def log_transition(params, previous_attributes, common_mind):
    """log K(a^E_{t-1}, o_t): (..., V, V), rows v_{t-1}, columns v_t."""
    return _log_transition(
        jnp.asarray(params.transition), jnp.asarray(params.drift), previous_attributes, common_mind
    )


def log_emission(params, attributes):
    """log F(a^E) = log p(ss | v, a^E): (..., V, S) by an ordered logistic per state."""
    return _log_emission(
        jnp.asarray(params.weights),
        jnp.asarray(params.bias),
        jnp.asarray(params.cutpoints),
        attributes,
    )


@jax.jit
def _log_transition(transition, drift, previous_attributes, common_mind):
    tilt = transition_features(previous_attributes, common_mind) @ drift  # (..., V)
    return log_softmax(jnp.log(transition) + tilt[..., None, :], axis=-1)


@jax.jit
def _log_emission(weights, bias, cutpoints, attributes):
    predictor = attributes @ weights.T + bias  # (..., V)
    return dist.OrderedLogistic(predictor[..., None], cutpoints).log_prob(jnp.arange(len(SCORES)))


def utility_prior():
    """Priors of the HMM parameters for fitting: sticky Dirichlet rows, normal weights."""
    v, a = len(UTILITY_STATES), len(ATTRIBUTES)
    cut_base = numpyro.sample("cut_base", dist.Normal(-1.5, 1.0))
    cut_gaps = numpyro.sample(
        "cut_gaps", dist.LogNormal(0.0, 0.5).expand([len(SCORES) - 2]).to_event(1)
    )
    return UtilityHMMArrays(
        initial=numpyro.sample("initial", dist.Dirichlet(jnp.ones(v))),
        transition=numpyro.sample(
            "transition", dist.Dirichlet(jnp.ones((v, v)) + 3 * jnp.eye(v)).to_event(1)
        ),
        drift=numpyro.sample("drift", dist.Normal(0.0, 1.0).expand([2, v]).to_event(2)),
        weights=numpyro.sample("weights", dist.Normal(0.0, 1.0).expand([v, a]).to_event(2)),
        bias=numpyro.sample("bias", dist.Normal(0.0, 2.0).expand([v]).to_event(1)),
        cutpoints=jnp.concatenate([cut_base[None], cut_base + jnp.cumsum(cut_gaps)]),
    )


@dataclass
class UtilityHMMArrays:
    """UtilityHMM's fields as traced jax arrays (no validation), for use inside models."""

    @staticmethod
    def shape() -> tuple[int, int]:
        """(number of utility states V, number of attribute slots A)."""
        return len(UTILITY_STATES), len(ATTRIBUTES)

    initial: jnp.ndarray
    transition: jnp.ndarray
    drift: jnp.ndarray
    weights: jnp.ndarray
    bias: jnp.ndarray
    cutpoints: jnp.ndarray


def explanation_hmm(attributes, common_mind, scores, lengths, params=None):
    """Sequences of (a^E_t, o_t, ss_t) with the utility state v_t enumerated (eq. 4.9-4.10).

    ``attributes`` (N, T, A), ``common_mind`` (N, T) o_t, ``scores`` (N, T) ss - 1 in 0..4,
    ``lengths`` (N,) valid steps per sequence. ``params`` fixed (a UtilityHMM) or None to
    sample them from ``utility_prior``. Run it under ``numpyro.contrib.funsor`` enumeration
    (as NUTS/SVI with TraceEnum_ELBO do) to sum v out.
    """
    n, t_max, _ = attributes.shape
    params = utility_prior() if params is None else params
    log_f = log_emission(params, attributes)  # (N, T, V, S)
    previous = jnp.concatenate([jnp.zeros_like(attributes[:, :1]), attributes[:, :-1]], axis=1)
    log_k = log_transition(params, previous, common_mind)  # (N, T, V, V)
    initial = jnp.asarray(params.initial)
    rows = jnp.arange(n)[:, None]

    def step(previous_state, xs):
        t, log_k_t, log_f_t, score_t = xs
        with numpyro.plate("sequences", n, dim=-2):
            probs = jnp.where(t == 0, initial, jnp.exp(Vindex(log_k_t)[rows, previous_state]))
            state = numpyro.sample(
                "utility", dist.Categorical(probs), infer={"enumerate": "parallel"}
            )
            # Only the scores are masked past a sequence's end: a masked latent site would
            # count every state with probability 1 and inflate the marginal by V per step.
            with numpyro.handlers.mask(mask=(t < lengths)[:, None]):
                numpyro.sample(
                    "score",
                    dist.Categorical(logits=Vindex(log_f_t)[rows, state]),
                    obs=score_t[:, None],
                )
        return state, None

    xs = (jnp.arange(t_max), jnp.swapaxes(log_k, 0, 1), jnp.swapaxes(log_f, 0, 1), scores.T)
    scan(step, jnp.zeros((n, 1), dtype=jnp.int32), xs)
