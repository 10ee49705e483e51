"""The generalized Earley parser online (eq. 2.7): the robot's next action from grammar and haptics.

Row t of the GEP matrix is the haptic model's softmax over the next action; once the action is
executed its row becomes one-hot (the robot knows what it did).  Each row is one action (one
segment), so with the executed rows one-hot the GEP parse of the rows reduces to

    p(a_{t+1} = k | a_{0:t}, f_t, G)  proportional to  g(k | a_{0:t}) * q_k      (eq. 2.7)

with g the grammar's next-symbol law and q the newest row.  This is the one home of eq. 2.7:
``howwhy.inference.planners.GEPPlanner`` (the robot's planner) steps an
``OnlinePlanner``.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from howwhy.inference.earley import EarleyParser
from howwhy.models.grammar import END, Grammar


def _log(x: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return np.log(x)


class OnlinePlanner:
    """Eq. 2.7 step by step over one growing sequence of executed actions.

    ``"<end>"`` gets g(END | a_{0:t}) * q_END, q_END = the haptic row's ``"<end>"`` entry (0 when
    absent, as from the robot's haptic model), so ending wins only once the grammar allows
    nothing else.  When every grammatical action's haptic probability is below
    ``haptic_floor`` the row carries no usable evidence: the step takes the grammar's law alone
    and ``note`` says so (None on a step that used the row).  A step costs one cached
    Earley step for the executed prefix: its work is bounded by the grammar, not by the
    history, whenever the chart stays bounded (no right recursion, as in the bottle grammar;
    a right-recursive grammar makes Earley completion grow with the prefix).

    Parameters
    ----------
    grammar : Grammar
        The grammar G.
    parser : EarleyParser, optional
        The Earley parser whose cache gives g; None: a new one.
    haptic_floor : float
        In [0, 1): below it for every grammatical action, a haptic row is not used.

    Raises
    ------
    ValueError
        When ``haptic_floor`` is not in [0, 1).
    """

    def __init__(
        self, grammar: Grammar, parser: EarleyParser | None = None, haptic_floor: float = 0.0
    ):
        if not 0 <= haptic_floor < 1:
            raise ValueError(f"haptic_floor must be in [0, 1), got {haptic_floor!r}")
        self.grammar = grammar
        self.parser = parser or EarleyParser(grammar)
        self.haptic_floor = float(haptic_floor)
        self._index = {t: i for i, t in enumerate(grammar.terminals)}
        self.reset()

    def reset(self) -> None:
        """Start a new sequence: nothing executed, no pending row."""
        self.executed: tuple[str, ...] = ()
        self._codes: tuple[int, ...] = ()
        self._pending: np.ndarray | None = None
        self.note: str | None = None

    @property
    def matrix(self) -> np.ndarray:
        """The GEP rows so far (executed one-hot, then the pending haptic row if any)."""
        executed = np.eye(len(self.grammar.terminals))[list(self._codes)]
        if self._pending is None:
            return executed
        return np.vstack([executed, self._pending])

    def grammar_law(self) -> dict[str, float]:
        """Return g(. | a_{0:t}): the symbolic planner's next-action law for the executed prefix.

        Returns
        -------
        dict of str to float
            One probability per terminal and "<end>".
        """
        names = self.grammar.terminals + (END,)
        law = self.parser.next_distribution_codes(self._codes)
        return dict(zip(names, law.tolist(), strict=True))

    def next_action_distribution(self, haptic_probs: Mapping[str, float]) -> dict[str, float]:
        """Return p(a_{t+1} | a_{0:t}, f_t, G) over the terminals and "<end>" (eq. 2.7).

        Computed in log space (``next_action_log_distribution``); a value is 0 here only
        where its log-probability is below float64's range (about -745).

        Parameters
        ----------
        haptic_probs : Mapping of str to float
            q: the haptic model's probability of each next action (and "<end>"); a name
            left out has probability 0.

        Returns
        -------
        dict of str to float
            One probability per terminal and "<end>"; they sum to 1.

        Raises
        ------
        ValueError
            When a name is not a terminal or a value not a probability, or when no next
            action is possible.
        """
        q = np.zeros(len(self.grammar.terminals) + 1)
        for name, value in haptic_probs.items():
            slot = self._slot(name, "haptic_probs")
            value = float(value)
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"haptic_probs[{name!r}] = {value!r} is not a probability")
            q[slot] = value
        log_law = self._combine(_log(q))
        return {name: float(np.exp(value)) for name, value in log_law.items()}

    def next_action_log_distribution(
        self, haptic_log_probs: Mapping[str, float]
    ) -> dict[str, float]:
        """Return log p(a_{t+1} | a_{0:t}, f_t, G) over the terminals and "<end>" (eq. 2.7).

        In log space, float64: log g(k | a_{0:t}) + log q_k - log Z from the haptic model's
        log-probabilities (a log-softmax straight from its logits), so a grammatical action
        keeps a finite value however far below the others it is.

        Parameters
        ----------
        haptic_log_probs : Mapping of str to float
            log q of each next action (and "<end>"); a name left out has log q = -inf.

        Returns
        -------
        dict of str to float
            One log-probability per terminal and "<end>".

        Raises
        ------
        ValueError
            When a name is not a terminal or a value is not a log-probability, or when no
            next action is possible.
        """
        log_q = np.full(len(self.grammar.terminals) + 1, -np.inf)
        for name, value in haptic_log_probs.items():
            slot = self._slot(name, "haptic_log_probs")
            value = float(value)
            if np.isnan(value) or value > 1e-12:  # a log-softmax can round a hair above 0
                raise ValueError(
                    f"haptic_log_probs[{name!r}] = {value!r} is not a log-probability (<= 0)"
                )
            log_q[slot] = min(value, 0.0)
        return self._combine(log_q)

    def _slot(self, name: str, source: str) -> int:
        if name == END:
            return -1
        if name in self._index:
            return self._index[name]
        raise ValueError(
            f"{source}: {name!r} is not a terminal of the grammar "
            f"(terminals: {', '.join(self.grammar.terminals)})"
        )

    def _after(self) -> str:
        return repr(" ".join(self.executed) or "the empty prefix")

    def _combine(self, log_q: np.ndarray) -> dict[str, float]:
        """Combine eq. 2.7 in log space: log g + log q (END last), or log g alone below the floor.

        Normalised by a log-sum-exp over the finite terms.
        """
        law = self.parser.next_distribution_codes(self._codes)
        log_g = _log(law)
        grammatical = law[:-1] > 0
        step = len(self.executed)
        floor = np.log(self.haptic_floor) if self.haptic_floor > 0 else -np.inf
        self.note = None
        if grammatical.any() and np.all(log_q[:-1][grammatical] < floor):
            largest = max(np.exp(log_q[:-1][grammatical]))
            self.note = (
                f"step {step}: every grammatical next action has haptic probability "
                f"below {self.haptic_floor:g} (largest {largest:.3g}) after "
                f"{self._after()}: the grammar's law alone was used"
            )
            log_w = log_g
        elif not grammatical.any():
            log_w = log_g  # the sentence is complete: only ending is possible
        else:
            log_w = log_g + log_q
        finite = np.isfinite(log_w)
        if not finite.any():
            if grammatical.any():
                raise ValueError(
                    f"step {step}: every grammatical next action has haptic probability 0 "
                    f"after {self._after()}"
                )
            raise ValueError(f"step {step}: the grammar allows nothing after {self._after()}")
        top = log_w[finite].max()
        log_z = top + np.log(np.exp(log_w[finite] - top).sum())
        self._pending = np.exp(log_q[:-1])
        names = self.grammar.terminals + (END,)
        return {n: float(v - log_z) for n, v in zip(names, log_w, strict=True)}

    def next_action(self, haptic_probs: Mapping[str, float]) -> str:
        """Choose a*_{t+1} = argmax p(a_{t+1} | a_{0:t}, f_t, G) (eq. 2.7).

        Parameters
        ----------
        haptic_probs : Mapping of str to float
            As for ``next_action_distribution``.

        Returns
        -------
        str
            The most probable next action, or "<end>".

        Raises
        ------
        ValueError
            As for ``next_action_distribution``.
        """
        law = self.next_action_distribution(haptic_probs)
        return max(law, key=law.__getitem__)

    def observe(self, action: str) -> None:
        """Record the executed action: its row becomes one-hot.

        Parameters
        ----------
        action : str
            The action the robot executed.

        Raises
        ------
        ValueError
            When ``action`` is not a terminal of the grammar or is ungrammatical here.
        """
        if action not in self._index:
            raise ValueError(
                f"step {len(self.executed)}: action {action!r} is not a terminal of the grammar"
            )
        code = self._index[action]
        law = self.parser.next_distribution_codes(self._codes)
        if law[code] <= 0:
            raise ValueError(
                f"step {len(self.executed)}: action {action!r} is ungrammatical after "
                f"{self._after()}"
            )
        self._pending = None
        self.note = None
        self.executed += (action,)
        self._codes += (code,)
