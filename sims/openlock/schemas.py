"""Causal schemas of OpenLock (dissertation figure 3.2) as small DAGs over lever roles and the door.

A schema says, for every lever role ``l0..lk`` and for the door, which roles must be pushed
before it can move (its *parents*) and whether one parent suffices (``"any"``) or all are
needed (``"all"``). A node without parents is always free. The door is unlocked exactly when
its own condition holds; it opens when pushed while unlocked. CC3, CE3, CC4 and CE4 are the
dissertation's; a plain chain and five-lever schemas show that others are one definition away.
"""

from __future__ import annotations

from dataclasses import dataclass

from howwhy.sims.openlock.names import SCHEMA_NAMES

DOOR = "door"
GATES = ("any", "all")


@dataclass(frozen=True)
class Node:
    """One lever role (or the door): what must be pushed before it can move.

    Attributes
    ----------
    parents : tuple of str
        The lever roles it waits for (none: always free).
    gate : {"any", "all"}
        Whether one pushed parent suffices or all are needed.
    """

    parents: tuple[str, ...] = ()
    gate: str = "any"


@dataclass(frozen=True)
class Schema:
    """A causal schema: lever roles, their lock conditions and the door's unlock condition.

    Attributes
    ----------
    name : str
        Its name, as logs and results give it.
    nodes : dict of str to Node
        The lever roles ``l0..lk`` and the door, each with its condition.
    attempt_length : int
        The number of actions an attempt may take before the room resets (3 in the
        dissertation); it must be long enough for the schema's solutions.

    Raises
    ------
    ValueError
        Naming the schema, for a missing door, an unknown gate, a parent that is not a lever
        role, an attempt length below 1, or lock conditions that form a cycle.
    """

    name: str
    nodes: dict[str, Node]
    attempt_length: int = 3

    def __hash__(self):  # nodes is a dict; schemas key the compiled-table cache
        """Hash by content: ``nodes`` is a dict, and schemas key the compiled-table cache."""
        return hash((self.name, tuple(sorted(self.nodes.items())), self.attempt_length))

    def __post_init__(self):
        """Refuse a schema that no room could compile (see the class's Raises)."""
        if DOOR not in self.nodes:
            raise ValueError(f"schema {self.name!r}: no {DOOR!r} node")
        for node_name, node in self.nodes.items():
            if node.gate not in GATES:
                raise ValueError(
                    f"schema {self.name!r}: node {node_name!r} has gate {node.gate!r} "
                    f"(expected one of {GATES})"
                )
            for parent in node.parents:
                if parent not in self.nodes or parent == DOOR:
                    raise ValueError(
                        f"schema {self.name!r}: node {node_name!r} has parent {parent!r}, "
                        "which is not a lever role of the schema"
                    )
        if self.attempt_length < 1:
            raise ValueError(f"schema {self.name!r}: attempt_length must be >= 1")
        self._check_acyclic()

    def _check_acyclic(self) -> None:
        visiting, done = set(), set()

        def visit(name: str) -> None:
            if name in done:
                return
            if name in visiting:
                raise ValueError(
                    f"schema {self.name!r}: the lock conditions form a cycle at {name!r}"
                )
            visiting.add(name)
            for parent in self.nodes[name].parents:
                visit(parent)
            visiting.discard(name)
            done.add(name)

        for name in self.nodes:
            visit(name)

    @property
    def roles(self) -> tuple[str, ...]:
        """The lever roles, sorted l0, l1, ..."""
        return tuple(sorted((n for n in self.nodes if n != DOOR), key=_role_number))


def _role_number(role: str) -> int:
    return int(role[1:]) if role[1:].isdigit() else 1_000


def common_cause(name: str, followers: int) -> Schema:
    """Build a common cause CC: l0 frees every follower; pushing any follower unlocks the door.

    Parameters
    ----------
    name : str
        The schema's name.
    followers : int
        The number of follower levers (the schema has one more lever).

    Returns
    -------
    Schema
        The schema, attempt length 3.
    """
    roles = [f"l{i}" for i in range(1, followers + 1)]
    nodes = {"l0": Node()} | {r: Node(("l0",)) for r in roles} | {DOOR: Node(tuple(roles))}
    return Schema(name, nodes)


def common_effect(name: str, leaders: int) -> Schema:
    """Build a common effect CE: l0 moves once any leader is pushed; pushing l0 unlocks the door.

    Parameters
    ----------
    name : str
        The schema's name.
    leaders : int
        The number of leader levers (the schema has one more lever).

    Returns
    -------
    Schema
        The schema, attempt length 3.
    """
    roles = [f"l{i}" for i in range(1, leaders + 1)]
    nodes = {r: Node() for r in roles} | {"l0": Node(tuple(roles))} | {DOOR: Node(("l0",))}
    return Schema(name, nodes)


def chain(name: str, levers: int) -> Schema:
    """Build a plain causal chain l0 -> l1 -> ... -> door (one solution, levers + 1 actions).

    Parameters
    ----------
    name : str
        The schema's name.
    levers : int
        The number of levers.

    Returns
    -------
    Schema
        The schema, attempt length ``levers + 1``.
    """
    nodes = {"l0": Node()}
    for i in range(1, levers):
        nodes[f"l{i}"] = Node((f"l{i - 1}",))
    nodes[DOOR] = Node((f"l{levers - 1}",))
    return Schema(name, nodes, attempt_length=levers + 1)


def schema_from_name(name: str) -> Schema:
    """Build the schema a name says: CC / CE / CH (common cause, effect, chain) + lever count.

    Parameters
    ----------
    name : str
        For example "CE4"; the lever count is at least 2.

    Returns
    -------
    Schema
        The schema.

    Raises
    ------
    ValueError
        When ``name`` is not CC<n>, CE<n> or CH<n> with n >= 2.
    """
    kind, levers = name[:2], name[2:]
    if kind not in ("CC", "CE", "CH") or not levers.isdigit() or int(levers) < 2:
        raise ValueError(f"schema name {name!r} is not CC<n>, CE<n> or CH<n> with n >= 2 levers")
    if kind == "CH":
        return chain(name, int(levers))
    build = common_cause if kind == "CC" else common_effect
    return build(name, int(levers) - 1)


SCHEMAS: dict[str, Schema] = {name: schema_from_name(name) for name in SCHEMA_NAMES}


def get_schema(schema: str | Schema, source: str = "schema") -> Schema:
    """Look up a built-in schema by name (a Schema passes through).

    Parameters
    ----------
    schema : str or Schema
        A name of `SCHEMAS` or a Schema.
    source : str
        Where it came from, for the error.

    Returns
    -------
    Schema
        The schema.

    Raises
    ------
    ValueError
        Naming ``source`` and the known schemas, for an unknown name.
    """
    if isinstance(schema, Schema):
        return schema
    try:
        return SCHEMAS[schema]
    except (KeyError, TypeError):
        raise ValueError(
            f"{source}: unknown schema {schema!r} (known: {', '.join(SCHEMAS)})"
        ) from None
