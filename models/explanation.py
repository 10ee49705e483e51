"""Explanations: structured messages, their wording and cost, and the mental-utility HMM.

Section 4.2.3: an explanation m^E (``Explanation``, structured data: a ``Proposal`` and the
"what" clauses: fluent consequences, what was observed, the belief over theta) has an attribute
vector a^E (which slots it fills) and a cost (eq. 4.7, its length, ``explanation_cost``);
``render`` is its only wording, and readers (the synthetic commanders) read the structure.
The commander's mental utility v of explanations is a hidden Markov chain: transition
K(a^E_{t-1}, o_t) = p(v_t | v_{t-1}, a^E_{t-1}, o_t), emission F(a^E) = p(ss | v_t, a^E) over
a satisfaction score ss in 1..5. ``explanation_hmm`` declares
it in numpyro with the discrete state enumerated (funsor), for fitting and as the reference
for the hand-written forward filter in ``howwhy.inference.hmm``.
"""

from __future__ import annotations

import itertools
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

# What a proposal heads for, as the map shows it: the destination (drawn "D"), a device or a
# resource in the square the map marks with the scout's number, or the unknown area near it.
HEADINGS = ("destination", "device", "resource", "frontier")
# The unit of each fluent clause's amount, singular and plural ("more"/"fewer" amounts).
UNITS = {
    "time": ("round", "rounds"),
    "devices": ("suspicious device", "suspicious devices"),
    "explored": ("tile", "tiles"),
    "resources": ("resource", "resources"),
}
# cost(m^E) of eq. 4.7, a pre-defined function of the attribute vector a^E: the words each
# clause takes at a typical round (``TYPICAL_EXPLANATION``), plus one for "because" when any
# clause is given. The dissertation leaves cost(.) open and the spec calls it the length;
# these are the word counts the earlier word-counting cost gave, and a test checks them
# against ``render(TYPICAL_EXPLANATION)``, so a change of wording is seen, not silently priced.
CLAUSE_WORDS = {"time": 11, "devices": 7, "explored": 6, "resources": 6, "observation": 9,
                "belief": 13}  # fmt: skip
CONNECTIVE_WORDS = 1


def attribute_vector(names) -> np.ndarray:
    """Build the 0/1 attribute vector a^E of an explanation using the slots ``names``.

    Parameters
    ----------
    names : iterable of str
        Slots of ``ATTRIBUTES``.

    Returns
    -------
    numpy.ndarray
        a^E, shape (len(ATTRIBUTES),).

    Raises
    ------
    ValueError
        Naming the first slot that is not in ``ATTRIBUTES``.
    """
    unknown = [n for n in names if n not in ATTRIBUTES]
    if unknown:
        raise ValueError(f"unknown explanation attribute {unknown[0]!r} (known: {ATTRIBUTES})")
    return np.array([float(a in names) for a in ATTRIBUTES])


def full_forms() -> np.ndarray:
    """List the explanation group's candidates: every fluent slot, with or without each context.

    Returns
    -------
    numpy.ndarray
        One attribute vector a^E per row.
    """
    context = list(itertools.product((0.0, 1.0), repeat=len(ATTRIBUTES) - N_FLUENT_ATTRIBUTES))
    return np.array([[1.0] * N_FLUENT_ATTRIBUTES + list(c) for c in context])


def ritualized_forms() -> np.ndarray:
    """List the ritualised group's candidates (section 4.2.4): every non-empty subset of slots.

    Returns
    -------
    numpy.ndarray
        One attribute vector a^E per row.
    """
    subsets = itertools.product((0.0, 1.0), repeat=len(ATTRIBUTES))
    return np.array([s for s in subsets if any(s)])


@dataclass(frozen=True)
class Proposal:
    """One scout's proposed sub-goal and where it leads on the commander's map.

    Attributes
    ----------
    scout : int
        The scout, 1-based.
    subgoal : str
        One of the scouts' sub-goals.
    heading : str
        One of ``HEADINGS``: what the map shows where the scout would go (a device sub-goal
        with no device in sight heads for the frontier).
    target : tuple of (int, int) or None
        The [row, col] square the map marks with the scout's number, or None (the
        destination, or the unknown area around the scout itself).

    Raises
    ------
    ValueError
        When ``heading`` is unknown, or ``target`` does not fit it.
    """

    scout: int
    subgoal: str
    heading: str
    target: tuple[int, int] | None = None

    def __post_init__(self):
        """Refuse an unknown heading or a target that does not fit it."""
        if self.heading not in HEADINGS:
            raise ValueError(f"unknown proposal heading {self.heading!r} (known: {HEADINGS})")
        if self.heading == "destination" and self.target is not None:
            raise ValueError(f"scout {self.scout}: the destination is not a marked square")
        if self.heading in ("device", "resource") and self.target is None:
            raise ValueError(f"scout {self.scout}: a {self.heading} heading needs its square")


@dataclass(frozen=True)
class FluentClause:
    """A "what" clause of the plan: the proposal's consequence for one fluent.

    Attributes
    ----------
    fluent : str
        A key of ``UNITS``.
    amount : float
        The signed change in the clause's unit (``UNITS``: rounds saved, devices
        investigated, tiles revealed, resources collected more), as stated: rounded to
        ``decimals``.
    decimals : int
        The precision the clause carries (``resolution``).

    Raises
    ------
    ValueError
        When ``fluent`` is unknown.
    """

    fluent: str
    amount: float
    decimals: int

    def __post_init__(self):
        """Refuse an unknown fluent; round the amount to the clause's precision."""
        if self.fluent not in UNITS:
            raise ValueError(f"unknown fluent clause {self.fluent!r} (known: {tuple(UNITS)})")
        object.__setattr__(self, "amount", round(float(self.amount), self.decimals) + 0.0)

    @property
    def resolution(self) -> float:
        """The last digit the clause states (1 for "about 2", 0.1 for "about 0.4")."""
        return 10.0**-self.decimals


@dataclass(frozen=True)
class Explanation:
    """An explanation m^E (section 4.2.3): a proposal and the clauses its attributes select.

    A clause whose amount is zero stays in the message (the reader takes its absence from
    the words as "about none", which the page's instructions say) but is not worded.
    ``render`` gives the words.

    Attributes
    ----------
    proposal : Proposal
        What the scout proposes.
    fluents : tuple of FluentClause
        The fluent clauses, in ``ATTRIBUTES`` order.
    observation : tuple of (int, int) or None
        The (devices, resources) the scouts have seen; None: not said.
    belief : tuple of float or None
        thetabar; None: not said.

    Raises
    ------
    ValueError
        When the fluent clauses repeat or are out of order.
    """

    proposal: Proposal
    fluents: tuple[FluentClause, ...] = ()
    observation: tuple[int, int] | None = None
    belief: tuple[float, ...] | None = None

    def __post_init__(self):
        """Refuse fluent clauses that repeat or are out of ``ATTRIBUTES`` order."""
        names = [c.fluent for c in self.fluents]
        if names != [a for a in ATTRIBUTES[:N_FLUENT_ATTRIBUTES] if a in names]:
            raise ValueError(f"fluent clauses must be distinct and in {ATTRIBUTES} order: {names}")

    @property
    def attributes(self) -> np.ndarray:
        """a^E: the 0/1 vector of the slots this explanation fills."""
        used = [c.fluent for c in self.fluents]
        used += [name for name in ("observation", "belief") if getattr(self, name) is not None]
        return attribute_vector(used)

    def stated(self) -> dict[str, tuple[float, float]]:
        """Return what a reader is told of every fluent clause.

        Returns
        -------
        dict of str to tuple of (float, float)
            ``{fluent: (amount, resolution)}``.
        """
        return {c.fluent: (c.amount, c.resolution) for c in self.fluents}


def _count(number: float, decimals: int, unit: tuple[str, str], comparison: str = "") -> str:
    """Word a count: "1 tile", "12 more tiles", "0.5 fewer resources".

    The noun agrees with the printed number (singular for a whole 1 only).
    """
    printed = f"{abs(number):.{decimals}f}"
    return f"{printed} {comparison}{unit[0] if printed == '1' else unit[1]}"


def _proposal_text(p: Proposal) -> str:
    if p.heading == "destination":
        return f"Scout {p.scout}: we can keep moving toward the destination"
    place = f"square {p.scout} on the map" if p.target is not None else f"scout {p.scout}"
    if p.heading == "device":
        return f"Scout {p.scout}: we can investigate the suspicious device in {place}"
    if p.heading == "resource":
        return f"Scout {p.scout}: we can collect the resource in {place}"
    near = "near" if p.target is not None else "around"
    looking = {"device": "look for a suspicious device in", "resource": "look for a resource in"}
    action = looking.get(p.subgoal, "explore")
    return f"Scout {p.scout}: we can {action} the unknown area {near} {place}"


def _fluent_text(clause: FluentClause) -> str | None:
    """Word one fluent clause, or return None for an amount of zero (nothing to say)."""
    if clause.amount == 0:
        return None
    unit = UNITS[clause.fluent]
    if clause.fluent == "time":
        verb = "saves" if clause.amount > 0 else "costs"
        counted = _count(clause.amount, clause.decimals, unit)
        return f"it {verb} about {counted} on the way to the destination"
    verb = {"devices": "investigates", "explored": "reveals", "resources": "collects"}
    more = "more " if clause.amount > 0 else "fewer "
    return f"it {verb[clause.fluent]} about {_count(clause.amount, clause.decimals, unit, more)}"


def _observation_text(devices: int, resources: int) -> str:
    seen = [
        _count(n, 0, unit)
        for n, unit in ((devices, UNITS["devices"]), (resources, UNITS["resources"]))
        if n > 0
    ]
    if not seen:
        return "we have not seen any suspicious devices or resources yet"
    return "we have seen " + " and ".join(seen)


def render(explanation: Explanation) -> str:
    """Word an explanation: its proposal, then ", because" and its clauses.

    Parameters
    ----------
    explanation : Explanation
        The structured message.

    Returns
    -------
    str
        One sentence.
    """
    clauses = [_fluent_text(c) for c in explanation.fluents]
    if explanation.observation is not None:
        clauses.append(_observation_text(*explanation.observation))
    if explanation.belief is not None:
        weights = zip(ATTRIBUTES[:N_FLUENT_ATTRIBUTES], explanation.belief, strict=True)
        clauses.append(
            "we think your priorities are " + ", ".join(f"{n} {100 * w:.0f}%" for n, w in weights)
        )
    said = [c for c in clauses if c is not None]
    text = _proposal_text(explanation.proposal)
    return text + (", because " + "; ".join(said) if said else "") + "."


def explanation_cost(attributes: np.ndarray) -> float:
    """Return cost(m^E) of eq. 4.7 for the attribute vector a^E (``CLAUSE_WORDS``).

    Parameters
    ----------
    attributes : numpy.ndarray
        a^E, shape (len(ATTRIBUTES),).

    Returns
    -------
    float
        The explanation's length in words.
    """
    attributes = np.asarray(attributes, dtype=float)
    words = np.array([CLAUSE_WORDS[a] for a in ATTRIBUTES], dtype=float)
    return float(attributes @ words + CONNECTIVE_WORDS * attributes.any())


# A typical round (what ``CLAUSE_WORDS`` counts): 2 rounds saved, half a device and a resource
# and 12 tiles more, 3 devices and 3 resources seen, an even belief.
TYPICAL_EXPLANATION = Explanation(
    Proposal(1, "destination", "destination"),
    (
        FluentClause("time", 2, 0),
        FluentClause("devices", 0.5, 1),
        FluentClause("explored", 12, 0),
        FluentClause("resources", 0.5, 1),
    ),
    observation=(3, 3),
    belief=(0.25, 0.25, 0.25, 0.25),
)


@dataclass(frozen=True)
class UtilityHMM:
    """Parameters of the mental-utility HMM (arrays as nested lists in JSON).

    Attributes
    ----------
    initial : numpy.ndarray
        p(v_1), shape (V,).
    transition : numpy.ndarray
        The base p(v_t | v_{t-1}), shape (V, V).
    drift : numpy.ndarray
        Log-weights by which the transition features x = (share of slots used by a^E_{t-1},
        common-mind level o_t) tilt the next state, shape (2, V).
    weights : numpy.ndarray
        The ordered-logistic predictor of ss per state, shape (V, A).
    bias : numpy.ndarray
        Its bias per state, shape (V,).
    cutpoints : numpy.ndarray
        The ordered logistic's cutpoints, increasing, shape (4,).

    Raises
    ------
    ValueError
        Naming the field, when a shape is wrong, a row is not a probability vector or the
        cutpoints do not increase.
    """

    initial: np.ndarray
    transition: np.ndarray
    drift: np.ndarray
    weights: np.ndarray
    bias: np.ndarray
    cutpoints: np.ndarray

    def __post_init__(self):
        """Store each field as a float array, or refuse it (see the class's Raises)."""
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
        """Return the parameters as nested lists, for JSON.

        Returns
        -------
        dict of str to list
            One entry per field.
        """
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
    """Compute x(a^E_{t-1}, o_t): the share of slots the previous explanation used, and o_t.

    Parameters
    ----------
    previous_attributes : array_like
        a^E_{t-1}, shape (..., A).
    common_mind : array_like
        o_t, shape (...).

    Returns
    -------
    jax.Array
        x, shape (..., 2).
    """
    share = jnp.sum(previous_attributes, axis=-1) / len(ATTRIBUTES)
    return jnp.stack([share, common_mind], axis=-1)


def log_transition(params, previous_attributes, common_mind):
    """Compute log K(a^E_{t-1}, o_t), the transition's log probabilities.

    Parameters
    ----------
    params : UtilityHMM or UtilityHMMArrays
        The HMM's parameters.
    previous_attributes : array_like
        a^E_{t-1}, shape (..., A).
    common_mind : array_like
        o_t, shape (...).

    Returns
    -------
    jax.Array
        Shape (..., V, V), rows v_{t-1}, columns v_t.
    """
    return _log_transition(
        jnp.asarray(params.transition), jnp.asarray(params.drift), previous_attributes, common_mind
    )


def log_emission(params, attributes):
    """Compute log F(a^E) = log p(ss | v, a^E) by an ordered logistic per state.

    Parameters
    ----------
    params : UtilityHMM or UtilityHMMArrays
        The HMM's parameters.
    attributes : array_like
        a^E, shape (..., A).

    Returns
    -------
    jax.Array
        Shape (..., V, S).
    """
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
    """Sample the HMM parameters from their priors: sticky Dirichlet rows, normal weights.

    Call it inside a numpyro model (it declares the parameters' sample sites) to fit them.

    Returns
    -------
    UtilityHMMArrays
        The sampled parameters.
    """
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
        """Return (number of utility states V, number of attribute slots A)."""
        return len(UTILITY_STATES), len(ATTRIBUTES)

    initial: jnp.ndarray
    transition: jnp.ndarray
    drift: jnp.ndarray
    weights: jnp.ndarray
    bias: jnp.ndarray
    cutpoints: jnp.ndarray


def explanation_hmm(attributes, common_mind, scores, lengths, params=None):
    """Declare sequences of (a^E_t, o_t, ss_t) with the utility state v_t enumerated (eq. 4.9-4.10).

    Run it under ``numpyro.contrib.funsor`` enumeration (as NUTS/SVI with TraceEnum_ELBO do)
    to sum v out.

    Parameters
    ----------
    attributes : jax.Array
        a^E_t, shape (N, T, A).
    common_mind : jax.Array
        o_t, shape (N, T).
    scores : jax.Array
        ss - 1 in 0..4, shape (N, T).
    lengths : jax.Array
        The valid steps per sequence, shape (N,).
    params : UtilityHMM, optional
        Fixed parameters; None: sample them from ``utility_prior``.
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
