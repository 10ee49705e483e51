"""The robot's three planners of chapter 2: symbolic (eq. 2.6), haptic (eq. 2.1), GEP (eq. 2.7).

Each planner is a small stateful object with one call per step::

    decision = planner.choose(executed, condition, rng)

``executed`` is the tuple of actions done so far, ``condition`` the robot's 4-d post-condition of
the last action ([opening, squeeze, tangential, axial]; the rest reading before the first
action). The :class:`Decision` holds the chosen action (``None`` = stop) and the distribution it
was chosen from, which the explanation panels draw. Planners know nothing of the simulator, and
load nothing: the caller passes the grammar and the trained haptic model to :func:`make_planner`.

- :class:`SymbolicPlanner`: a_{t+1} ~ p(. | a_{0:t}, G) from the Earley-Stolcke parser (eq. 2.6);
  "<end>" stops.
- :class:`HapticPlanner`: a_{t+1} ~ p(. | f_t, a_t) from the embodied haptic model (eq. 2.1); it
  has no notion of ending, so the episode's action limit or success ends it.
- :class:`GEPPlanner`: the generalized Earley parser online (eq. 2.7): each step's matrix row is
  the haptic softmax, executed rows become one-hot, and the robot takes the argmax of
  p(a_{t+1} | a_{0:t}, f_t, G); "<end>" stops (chosen only once the grammar allows nothing else,
  since the haptic model gives "<end>" no mass).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from howwhy.inference.earley import EarleyParser
from howwhy.inference.gep import OnlinePlanner
from howwhy.inference.planner_names import PLANNERS
from howwhy.inference.prefix_tree import PrefixTree
from howwhy.models.grammar import END, Grammar

if TYPE_CHECKING:  # the planners only call the model: importing torch here would slow the CLI
    from howwhy.models.haptic import HapticModel


@dataclass
class Decision:
    action: str | None  # None: the planner stops
    distribution: dict[str, float]  # what the action was chosen from (sums to 1)


def _sample(distribution: Mapping[str, float], rng: np.random.Generator) -> str:
    names = list(distribution)
    weights = np.array([distribution[n] for n in names], dtype=float)
    return names[int(rng.choice(len(names), p=weights / weights.sum()))]


class HapticPolicy:
    """Eq. 2.1 over named actions: the haptic model's softmax given (f_t, a_t)."""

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
        probs = self.model.next_action_probabilities(condition, current)
        return {a: float(p) for a, p in zip(self.actions, probs, strict=True)}


class SymbolicPlanner:
    """The pure symbolic planner of section 2.2.2 on an Earley-Stolcke parser.

    p(a_{t+1} | a_{0:t}, G) = prefix(a_{0:t+1}) / prefix(a_{0:t}); :meth:`next_action` is the
    argmax of eq. 2.5, :meth:`sample` draws from it (eq. 2.6) and :meth:`choose`, the robot's
    step, samples it; END means "stop".
    """

    name = "symbolic"

    def __init__(self, grammar: Grammar, parser: EarleyParser | None = None):
        self.grammar = grammar
        self.parser = parser or EarleyParser(grammar)

    def reset(self) -> None:
        """Stateless between steps: the parser caches prefixes itself."""

    def distribution(self, executed: Sequence[str]) -> dict[str, float]:
        return self.parser.next_symbol_distribution(tuple(executed))

    def next_action(self, executed: Sequence[str]) -> str:
        """a*_{t+1} = argmax p(a_{t+1} | a_{0:t}, G) (eq. 2.5); ties go to grammar order."""
        law = self.distribution(executed)
        return max(law, key=law.__getitem__)

    def sample(self, executed: Sequence[str], rng: np.random.Generator) -> str:
        """a_{t+1} ~ p(. | a_{0:t}, G) (eq. 2.6)."""
        return _sample(self.distribution(executed), rng)

    def choose(self, executed, condition, rng: np.random.Generator) -> Decision:
        law = self.distribution(executed)
        action = _sample(law, rng)
        return Decision(None if action == END else action, law)

    def prefix_tree(self, executed: Sequence[str] = (), depth: int = 8) -> PrefixTree:
        """Figure 2.7B: the grammar prefix tree below ``executed``, up to ``depth`` levels.

        An action node carries the prefix probability p(path ... | G); an END leaf (the parsing
        terminal e) carries the sentence probability p(path | G).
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


class HapticPlanner:
    """Samples the next action from the haptic model alone (eq. 2.1)."""

    name = "haptic"

    def __init__(self, policy: HapticPolicy):
        self.policy = policy

    def reset(self) -> None:
        """Stateless: the haptic model sees only the last action and its post-condition."""

    def choose(self, executed, condition, rng: np.random.Generator) -> Decision:
        law = self.policy.distribution(tuple(executed), condition)
        return Decision(_sample(law, rng), law)


class GEPPlanner:
    """The online generalized Earley parser over haptic rows (eq. 2.7), argmax action."""

    name = "gep"

    def __init__(self, grammar: Grammar, policy: HapticPolicy, parser: EarleyParser | None = None):
        missing = set(grammar.terminals) - set(policy.actions)
        if missing:
            raise ValueError(f"grammar terminals {sorted(missing)} are not haptic-model actions")
        self.policy = policy
        self.online = OnlinePlanner(grammar, parser)

    def reset(self) -> None:
        self.online.reset()

    def _catch_up(self, executed: tuple[str, ...]) -> None:
        known = self.online.executed
        if executed[: len(known)] != known:
            self.online.reset()
            known = ()
        for action in executed[len(known) :]:
            self.online.observe(action)  # the executed row becomes one-hot

    def choose(self, executed, condition, rng: np.random.Generator) -> Decision:
        executed = tuple(executed)
        self._catch_up(executed)
        haptic = self.policy.distribution(executed, condition)
        terminals = set(self.online.grammar.terminals)
        law = self.online.next_action_distribution(
            {a: p for a, p in haptic.items() if a in terminals}
        )
        action = max(law, key=law.__getitem__)
        return Decision(None if action == END else action, law)


def make_planner(
    name: str,
    grammar: Grammar | None = None,
    haptic: HapticModel | None = None,
    actions: Sequence[str] | None = None,
    parser: EarleyParser | None = None,
):
    """A planner by name: ``grammar`` is needed for symbolic and GEP, ``haptic`` (a trained
    model) for haptic and GEP; ``actions`` names the model's outputs when its config carries no
    ``action_names``."""
    if name not in PLANNERS:
        raise ValueError(f"unknown planner {name!r} (known: {', '.join(PLANNERS)})")
    if name in ("symbolic", "gep"):
        if grammar is None:
            raise ValueError(f"planner {name!r} needs a grammar")
        parser = parser or EarleyParser(grammar)
    if name == "symbolic":
        return SymbolicPlanner(grammar, parser)
    if haptic is None:
        raise ValueError(f"planner {name!r} needs a trained haptic model")
    policy = HapticPolicy(haptic, actions)
    if name == "haptic":
        return HapticPlanner(policy)
    return GEPPlanner(grammar, policy, parser)


Chooser = Callable[[tuple[str, ...], np.ndarray], tuple[str | None, dict[str, float]]]


def as_chooser(planner, seed: int) -> Chooser:
    """The planner as ``(executed, condition) -> (action or None, distribution)``, seeded."""
    rng = np.random.default_rng(seed)
    planner.reset()

    def choose(executed: tuple[str, ...], condition: np.ndarray):
        decision = planner.choose(executed, condition, rng)
        return decision.action, decision.distribution

    return choose
