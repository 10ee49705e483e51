"""The robot's three planners of chapter 2: symbolic (eq. 2.6), haptic (eq. 2.1), GEP (eq. 2.7).

Each planner is a small stateful object with one call per step (the ``Planner``
Protocol; ``howwhy.inference.planner_names.PLANNERS`` lists them, ``make_planner``
builds one by name)::

    decision = planner.choose(executed, condition, rng)

``executed`` is the tuple of actions done so far, ``condition`` the robot's 4-d post-condition of
the last action ([opening, squeeze, tangential, axial]; the rest reading before the first
action). The ``Decision`` holds the chosen action (``None`` = stop) and the distribution it
was chosen from, which the explanation panels draw. Planners know nothing of the simulator, and
load nothing: the caller passes the grammar and the trained haptic model to ``make_planner``.

- ``SymbolicPlanner``: a_{t+1} ~ p(. | a_{0:t}, G) from the Earley-Stolcke parser (eq. 2.6);
  "<end>" stops.
- ``HapticPlanner``: a_{t+1} ~ p(. | f_t, a_t) from the embodied haptic model (eq. 2.1); it
  has no notion of ending, so the episode's action limit or success ends it.
- ``GEPPlanner``: the generalized Earley parser online (eq. 2.7): each step's matrix row is
  the haptic softmax, executed rows become one-hot, and the robot takes the argmax of
  p(a_{t+1} | a_{0:t}, f_t, G); "<end>" stops (chosen only once the grammar allows nothing else,
  since the haptic model gives "<end>" no mass). The product g(k | a_{0:t}) q_k is formed in
  log space, in float64, from the haptic model's log-softmax: a sharp model's tiny row entries
  stay positive instead of rounding to 0. When every grammatical action's haptic probability is
  below ``haptic_floor`` the haptic row carries no usable evidence: the step takes the grammar's
  law alone and says so in ``GEPPlanner.notes`` (the episode record's ``planner_notes``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from howwhy.inference.earley import EarleyParser
from howwhy.inference.gep_online import OnlinePlanner
from howwhy.inference.planner_names import PLANNERS
from howwhy.inference.prefix_tree import PrefixTree
from howwhy.models.grammar import END, Grammar

if TYPE_CHECKING:  # the planners only call the model: importing torch here would slow the CLI
    from howwhy.models.haptic import HapticModel


HAPTIC_FLOOR = 1e-12  # below this for every grammatical action, GEP falls back to the grammar


@dataclass
class Decision:
    """One step's choice and what it was chosen from.

    Attributes
    ----------
    action : str or None
        The chosen action; None: the planner stops.
    distribution : dict of str to float
        The law the action was chosen from (sums to 1), which the explanation panels draw.
    note : str or None
        Why this step departed from the planner's rule, if it did.
    """

    action: str | None  # None: the planner stops
    distribution: dict[str, float]  # what the action was chosen from (sums to 1)
    note: str | None = None  # why this step departed from the planner's rule, if it did


@runtime_checkable
class Planner(Protocol):
    """What an episode calls: ``reset()`` before it, then ``choose`` once per step.

    ``choose`` gets the actions executed so far (a tuple), the robot's 4-d post-condition of
    the last one and the episode's generator; ``decision.action`` None ends the episode.

    Attributes
    ----------
    name : str
        The planner's name (``howwhy.inference.planner_names.PLANNERS``).
    """

    name: str

    def reset(self) -> None:
        """Forget the previous episode."""
        ...

    def choose(
        self, executed: Sequence[str], condition: np.ndarray, rng: np.random.Generator
    ) -> Decision:
        """Choose the next action.

        Parameters
        ----------
        executed : sequence of str
            The actions executed so far.
        condition : numpy.ndarray
            The robot's 4-d post-condition of the last action (the rest reading before the
            first).
        rng : numpy.random.Generator
            The episode's generator.

        Returns
        -------
        Decision
            The action (None: stop) and the law it was chosen from.
        """
        ...


@runtime_checkable
class LookAheadPlanner(Planner, Protocol):
    """A planner with a grammar, whose explanation panels show the next planning steps."""

    def look_ahead(
        self, executed: Sequence[str], distribution: Mapping[str, float], depth: int = 3
    ) -> PrefixTree:
        """Show the next ``depth`` planning steps below ``executed`` (section 2.3).

        Parameters
        ----------
        executed : sequence of str
            The actions executed so far.
        distribution : Mapping of str to float
            The first step's law, what ``choose`` returned.
        depth : int
            How many steps to show.

        Returns
        -------
        PrefixTree
            The look-ahead tree with path probabilities.
        """
        ...


def _sample(distribution: Mapping[str, float], rng: np.random.Generator) -> str:
    names = list(distribution)
    weights = np.array([distribution[n] for n in names], dtype=float)
    return names[int(rng.choice(len(names), p=weights / weights.sum()))]


class HapticPolicy:
    """Eq. 2.1 over named actions: the haptic model's softmax given (f_t, a_t).

    Parameters
    ----------
    model : HapticModel
        The trained haptic model.
    actions : sequence of str, optional
        The names of the model's outputs; None: its config's ``action_names``.

    Raises
    ------
    ValueError
        When the number of names differs from the model's number of actions.
    """

    def __init__(self, model: HapticModel, actions: Sequence[str] | None = None):
        actions = tuple(actions or model.config.action_names)
        if len(actions) != model.config.actions:
            raise ValueError(
                f"the haptic model predicts {model.config.actions} actions, "
                f"got {len(actions)} action names"
            )
        self.model = model
        self.actions = tuple(actions)
        self._index = {a: i for i, a in enumerate(self.actions)}

    def distribution(self, executed: Sequence[str], condition: np.ndarray) -> dict[str, float]:
        """Return p(a_{t+1} | f_t, a_t) by action name (eq. 2.1).

        Parameters
        ----------
        executed : sequence of str
            The actions executed so far (the last one is a_t).
        condition : numpy.ndarray
            f_t, the robot's 4-d post-condition.

        Returns
        -------
        dict of str to float
            One probability per action.

        Raises
        ------
        ValueError
            As for ``log_distribution``.
        """
        return {a: float(np.exp(v)) for a, v in self.log_distribution(executed, condition).items()}

    def log_distribution(self, executed: Sequence[str], condition: np.ndarray) -> dict[str, float]:
        """Return log p(a_{t+1} | f_t, a_t) by action name, float64 from the model's log-softmax.

        Parameters
        ----------
        executed : sequence of str
            The actions executed so far (the last one is a_t).
        condition : numpy.ndarray
            f_t, the robot's 4-d post-condition.

        Returns
        -------
        dict of str to float
            One log-probability per action.

        Raises
        ------
        ValueError
            When ``condition`` is not 4 finite numbers or the last action is unknown to the
            model.
        """
        condition = np.asarray(condition, dtype=float)
        if condition.shape != (4,) or not np.isfinite(condition).all():
            raise ValueError(
                f"step {len(executed)}: robot post-condition must be 4 finite numbers, "
                f"got {condition!r}"
            )
        current = -1
        if executed:
            if executed[-1] not in self._index:
                raise ValueError(
                    f"step {len(executed) - 1}: action {executed[-1]!r} unknown to the haptic "
                    f"model (knows: {', '.join(self.actions)})"
                )
            current = self._index[executed[-1]]
        log_probs = self.model.next_action_log_probabilities(condition, current)
        return {a: float(v) for a, v in zip(self.actions, log_probs, strict=True)}


class SymbolicPlanner(LookAheadPlanner):
    """The pure symbolic planner of section 2.2.2 on an Earley-Stolcke parser.

    p(a_{t+1} | a_{0:t}, G) = prefix(a_{0:t+1}) / prefix(a_{0:t}); ``next_action`` is the
    argmax of eq. 2.5, ``sample`` draws from it (eq. 2.6) and ``choose``, the robot's
    step, samples it; END means "stop".

    Parameters
    ----------
    grammar : Grammar
        The grammar G.
    parser : EarleyParser, optional
        A parser of G to reuse; None: a new one.
    """

    name = "symbolic"

    def __init__(self, grammar: Grammar, parser: EarleyParser | None = None):
        self.grammar = grammar
        self.parser = parser or EarleyParser(grammar)

    def reset(self) -> None:
        """Stateless between steps: the parser caches prefixes itself."""

    def distribution(self, executed: Sequence[str]) -> dict[str, float]:
        """Return p(a_{t+1} | a_{0:t}, G) over the terminals and END.

        Parameters
        ----------
        executed : sequence of str
            a_{0:t}.

        Returns
        -------
        dict of str to float
            One probability per terminal and END.
        """
        return self.parser.next_symbol_distribution(tuple(executed))

    def next_action(self, executed: Sequence[str]) -> str:
        """Choose a*_{t+1} = argmax p(a_{t+1} | a_{0:t}, G) (eq. 2.5); ties go to grammar order.

        Parameters
        ----------
        executed : sequence of str
            a_{0:t}.

        Returns
        -------
        str
            The most probable next action, or END.
        """
        law = self.distribution(executed)
        return max(law, key=law.__getitem__)

    def sample(self, executed: Sequence[str], rng: np.random.Generator) -> str:
        """Sample a_{t+1} ~ p(. | a_{0:t}, G) (eq. 2.6).

        Parameters
        ----------
        executed : sequence of str
            a_{0:t}.
        rng : numpy.random.Generator
            The generator to draw with.

        Returns
        -------
        str
            The next action, or END.
        """
        return _sample(self.distribution(executed), rng)

    def choose(
        self, executed: Sequence[str], condition: np.ndarray, rng: np.random.Generator
    ) -> Decision:
        """Sample the next action from the grammar (eq. 2.6); END stops.

        Parameters
        ----------
        executed : sequence of str
            The actions executed so far.
        condition : numpy.ndarray
            The robot's post-condition (unused: the grammar alone decides).
        rng : numpy.random.Generator
            The episode's generator.

        Returns
        -------
        Decision
            The action (None at END) and the grammar's law.
        """
        law = self.distribution(executed)
        action = _sample(law, rng)
        return Decision(None if action == END else action, law)

    def look_ahead(
        self, executed: Sequence[str], distribution: Mapping[str, float], depth: int = 3
    ) -> PrefixTree:
        """Show section 2.3's look-ahead: the next ``depth`` planning steps below ``executed``.

        Parameters
        ----------
        executed : sequence of str
            The actions executed so far.
        distribution : Mapping of str to float
            The first step's law, what ``choose`` returned.
        depth : int
            How many steps to show.

        Returns
        -------
        PrefixTree
            The steps with their path probabilities under the grammar.
        """
        return look_ahead_tree(self.parser, executed, distribution, depth, "symbolic")

    def prefix_tree(self, executed: Sequence[str] = (), depth: int = 8) -> PrefixTree:
        """Build figure 2.7B: the grammar prefix tree below ``executed``, up to ``depth`` levels.

        An action node carries the prefix probability p(path ... | G); an END leaf (the parsing
        terminal e) carries the sentence probability p(path | G).

        Parameters
        ----------
        executed : sequence of str
            The path to start from, drawn as executed nodes.
        depth : int
            How many levels to grow below it.

        Returns
        -------
        PrefixTree
            The tree.
        """
        tree = PrefixTree.empty("grammar prefix tree: prefix probabilities, e = sentence ends")
        node = tree.root
        executed = tuple(executed)
        for i, action in enumerate(executed):
            node = node.add(action, self.parser.prefix_probability(executed[: i + 1]), "executed")
        self._grow(node, self.parser.encode(executed), depth)
        return tree

    def _grow(self, node, codes: tuple[int, ...], depth: int) -> None:
        prefix, sentence = self.parser.chart_probabilities(codes)
        if sentence > 0:
            node.add(END, sentence, "end")
        if depth <= 0 or prefix <= 0:
            return
        law = self.parser.next_distribution_codes(codes)
        for k in np.flatnonzero(law[:-1] > 0):
            child = node.add(self.grammar.terminals[k], prefix * law[k], "prefix")
            self._grow(child, codes + (int(k),), depth - 1)


class HapticPlanner(Planner):
    """Samples the next action from the haptic model alone (eq. 2.1).

    Parameters
    ----------
    policy : HapticPolicy
        The haptic model over named actions.
    """

    name = "haptic"

    def __init__(self, policy: HapticPolicy):
        self.policy = policy

    def reset(self) -> None:
        """Stateless: the haptic model sees only the last action and its post-condition."""

    def choose(
        self, executed: Sequence[str], condition: np.ndarray, rng: np.random.Generator
    ) -> Decision:
        """Sample the next action from p(. | f_t, a_t) (eq. 2.1); it never stops by itself.

        Parameters
        ----------
        executed : sequence of str
            The actions executed so far.
        condition : numpy.ndarray
            f_t, the robot's 4-d post-condition.
        rng : numpy.random.Generator
            The episode's generator.

        Returns
        -------
        Decision
            The action and the haptic law.
        """
        law = self.policy.distribution(tuple(executed), condition)
        return Decision(_sample(law, rng), law)


class GEPPlanner(LookAheadPlanner):
    """The online generalized Earley parser over haptic rows (eq. 2.7), argmax action.

    log p(k | a_{0:t}, f_t, G) = log g(k | a_{0:t}) + log q_k - log Z, in float64; ``notes``
    lists the steps (since ``reset``) that fell back to the grammar's law because every
    grammatical action had haptic probability below ``haptic_floor``.

    Parameters
    ----------
    grammar : Grammar
        The grammar G.
    policy : HapticPolicy
        The haptic model, whose actions must include every terminal of G.
    parser : EarleyParser, optional
        A parser of G to reuse; None: a new one.
    haptic_floor : float
        As for ``howwhy.inference.gep_online.OnlinePlanner``.

    Raises
    ------
    ValueError
        When a terminal of G is not an action of the haptic model.
    """

    name = "gep"

    def __init__(
        self,
        grammar: Grammar,
        policy: HapticPolicy,
        parser: EarleyParser | None = None,
        haptic_floor: float = HAPTIC_FLOOR,
    ):
        missing = set(grammar.terminals) - set(policy.actions)
        if missing:
            raise ValueError(f"grammar terminals {sorted(missing)} are not haptic-model actions")
        self.policy = policy
        self.online = OnlinePlanner(grammar, parser, haptic_floor)
        self.haptic_floor = self.online.haptic_floor
        self._terminals = frozenset(grammar.terminals)
        self.notes: list[str] = []

    def reset(self) -> None:
        """Start a new episode: nothing executed, no notes."""
        self.online.reset()
        self.notes = []

    def _catch_up(self, executed: tuple[str, ...]) -> None:
        known = self.online.executed
        if executed[: len(known)] != known:
            self.online.reset()
            self.notes = []
            known = ()
        for action in executed[len(known) :]:
            self.online.observe(action)  # the executed row becomes one-hot

    def log_distribution(
        self, executed: Sequence[str], condition: np.ndarray
    ) -> tuple[dict[str, float], str | None]:
        """Compute eq. 2.7 in log space over the terminals and "<end>" (``OnlinePlanner``).

        Parameters
        ----------
        executed : sequence of str
            The actions executed so far.
        condition : numpy.ndarray
            f_t, the robot's 4-d post-condition.

        Returns
        -------
        log_law : dict of str to float
            log p(a_{t+1} | a_{0:t}, f_t, G).
        note : str or None
            The fallback note; None when the haptic row was used.
        """
        executed = tuple(executed)
        self._catch_up(executed)
        haptic = self.policy.log_distribution(executed, condition)
        # the haptic model may know actions the grammar never uses: they are not candidates
        row = {n: v for n, v in haptic.items() if n in self._terminals or n == END}
        log_law = self.online.next_action_log_distribution(row)
        return log_law, self.online.note

    def choose(
        self, executed: Sequence[str], condition: np.ndarray, rng: np.random.Generator
    ) -> Decision:
        """Take the argmax of eq. 2.7; "<end>" stops.

        Parameters
        ----------
        executed : sequence of str
            The actions executed so far.
        condition : numpy.ndarray
            f_t, the robot's 4-d post-condition.
        rng : numpy.random.Generator
            The episode's generator (unused: the choice is the argmax).

        Returns
        -------
        Decision
            The action (None at "<end>"), the law, and the fallback note if any.
        """
        log_law, note = self.log_distribution(executed, condition)
        if note is not None:
            self.notes.append(note)
        action = max(log_law, key=log_law.__getitem__)
        law = {n: float(np.exp(v)) for n, v in log_law.items()}
        return Decision(None if action == END else action, law, note)

    def look_ahead(
        self, executed: Sequence[str], distribution: Mapping[str, float], depth: int = 3
    ) -> PrefixTree:
        """Show section 2.3's look-ahead: the next step's candidates, then the grammar's steps.

        Each candidate carries its eq. 2.7 probability and is followed ``depth - 1`` further
        planning steps down the grammar's prefix tree with the path probability (candidate
        probability x p(next | path, G) ...).

        Parameters
        ----------
        executed : sequence of str
            The actions executed so far.
        distribution : Mapping of str to float
            The candidates' eq. 2.7 law, what ``choose`` returned.
        depth : int
            How many steps to show.

        Returns
        -------
        PrefixTree
            The look-ahead tree.
        """
        return look_ahead_tree(self.online.parser, executed, distribution, depth, "GEP")


def look_ahead_tree(
    parser: EarleyParser,
    executed: Sequence[str],
    distribution: Mapping[str, float],
    depth: int,
    who: str,
    min_probability: float = 1e-3,
) -> PrefixTree:
    """Build a look-ahead prefix tree below ``executed``.

    Its first level carries ``distribution`` (what the planner chose the next action from),
    each deeper level the path probability times the grammar's next-symbol law, for ``depth``
    levels in all; paths below ``min_probability`` are left out (a panel cannot show them),
    and a path the grammar does not allow (a scripted or haptic run may leave it) has no
    look-ahead below it.

    Parameters
    ----------
    parser : EarleyParser
        The grammar's parser.
    executed : sequence of str
        The actions executed so far.
    distribution : Mapping of str to float
        The first level's law.
    depth : int
        How many levels in all, at least 1.
    who : str
        The planner's name, for the title.
    min_probability : float
        Paths below it are left out.

    Returns
    -------
    PrefixTree
        The tree.

    Raises
    ------
    ValueError
        When ``depth`` is below 1.
    """
    if depth < 1:
        raise ValueError(f"look-ahead depth must be at least 1, got {depth}")
    tree = PrefixTree.empty(f"{who} planner look-ahead: next {depth} steps, path probabilities")
    node = tree.root
    executed = tuple(executed)
    for i, action in enumerate(executed):
        node = node.add(action, parser.prefix_probability(executed[: i + 1]), "executed")
    codes = parser.encode(executed)
    terminals = parser.grammar.terminals

    def grow(parent, codes, probability, left):
        if left <= 0:
            return
        law = parser.next_distribution_codes(codes)
        for k in np.flatnonzero(law > 0):
            p = probability * float(law[k])
            if p < min_probability:
                continue
            if k == len(law) - 1:
                parent.add(END, p, "end")
            else:
                child = parent.add(terminals[k], p, "lookahead")
                grow(child, codes + (int(k),), p, left - 1)

    index = {t: i for i, t in enumerate(terminals)}
    for name, p in distribution.items():
        if p < min_probability:
            continue
        if name == END:
            node.add(END, p, "end")
            continue
        child = node.add(name, p, "candidate")
        path = codes + (index[name],)
        if parser.chart_probabilities(path)[0] > 0:  # an ungrammatical path has no look-ahead
            grow(child, path, p, depth - 1)
    return tree


def make_planner(
    name: str,
    grammar: Grammar | None = None,
    haptic: HapticModel | None = None,
    actions: Sequence[str] | None = None,
    parser: EarleyParser | None = None,
) -> Planner:
    """Build a planner by name.

    Parameters
    ----------
    name : str
        One of ``PLANNERS``: symbolic, haptic or gep.
    grammar : Grammar, optional
        Needed for symbolic and GEP.
    haptic : HapticModel, optional
        A trained model, needed for haptic and GEP.
    actions : sequence of str, optional
        The model's output names, when its config carries no ``action_names``.
    parser : EarleyParser, optional
        A parser of ``grammar`` to reuse.

    Returns
    -------
    Planner
        The planner.

    Raises
    ------
    ValueError
        When the name is unknown or what the planner needs is missing.
    """
    if name not in PLANNERS:
        raise ValueError(f"unknown planner {name!r} (known: {', '.join(PLANNERS)})")
    if name == "haptic":
        return HapticPlanner(HapticPolicy(_trained(name, haptic), actions))
    if grammar is None:
        raise ValueError(f"planner {name!r} needs a grammar")
    if name == "symbolic":
        return SymbolicPlanner(grammar, parser)
    return GEPPlanner(grammar, HapticPolicy(_trained(name, haptic), actions), parser)


def _trained(name: str, haptic: HapticModel | None) -> HapticModel:
    if haptic is None:
        raise ValueError(f"planner {name!r} needs a trained haptic model")
    return haptic


Chooser = Callable[[tuple[str, ...], np.ndarray], tuple[str | None, dict[str, float]]]


def as_chooser(planner: Planner, seed: int) -> Chooser:
    """Wrap the planner as ``(executed, condition) -> (action or None, distribution)``, seeded.

    Parameters
    ----------
    planner : Planner
        The planner; it is reset here.
    seed : int
        The seed of the generator its choices use.

    Returns
    -------
    callable
        The chooser.
    """
    rng = np.random.default_rng(seed)
    planner.reset()

    def choose(executed: tuple[str, ...], condition: np.ndarray):
        decision = planner.choose(executed, condition, rng)
        return decision.action, decision.distribution

    return choose
