"""Causal learner cost: time per decision (3- and 4-lever rooms), space build, memory, protocol.

Baselines, timed in the same run:
- per decision: the same eq. 3.11-3.13 computation written over Python objects (a list of
  instantiated schemas as tuples of chains, beliefs accumulated in dicts), as a full
  object-level enumeration does it;
- the full 240-agent protocol on 2 worker processes against 1.

Targets (issue 7): every decision under 50 ms, the full protocol under 10 minutes on 2 cores.
The authors' code took 684 s to instantiate 2,573,523 schemas for one 4-lever room (spec);
here the space is built once per process and reused across rooms and agents.
"""

from __future__ import annotations

import time
import tracemalloc

import harness  # noqa: F401  (puts the project on sys.path)
import numpy as np
from harness import best_time, report

from howwhy.inference import causal_agent
from howwhy.inference.causal_agent import CausalAgent, schema_space
from howwhy.sims.openlock.names import CONDITIONS
from howwhy.sims.openlock.protocol import condition_rooms, run_rooms
from howwhy.studies.openlock.transfer import run_agent
from howwhy.studies.run.executor import LocalExecutor
from howwhy.studies.run.seeds import derive_seed


class TimedAgent:
    """Times each decision (act) and belief update of the wrapped agent."""

    def __init__(self, agent):
        self.agent, self.decisions = agent, []

    def begin_room(self, observation, info):
        started = time.perf_counter()
        self.agent.begin_room(observation, info)
        self.decisions.append(("begin_room", time.perf_counter() - started))

    def act(self, observation, info):
        started = time.perf_counter()
        action = self.agent.act(observation, info)
        self.decisions.append(("act", time.perf_counter() - started))
        return action

    def update(self, *args):
        started = time.perf_counter()
        self.agent.update(*args)
        self.decisions.append(("update", time.perf_counter() - started))

    def end_room(self, info):
        self.agent.end_room(info)


def object_chain_prior(space, schema_ok, abstract_prior):
    """Eq. 3.11-3.12 over Python objects: the obvious loop a full enumeration would run."""
    schemas = [tuple(map(int, row)) for row in space.schema_chains]
    counts: dict[int, int] = {}
    for index, ok in enumerate(schema_ok):
        if ok:
            counts[int(space.abstract_of[index])] = counts.get(int(space.abstract_of[index]), 0) + 1
    belief: dict[int, float] = {}
    for index, chains in enumerate(schemas):
        if schema_ok[index]:
            abstract = int(space.abstract_of[index])
            share = abstract_prior[abstract] / counts[abstract] / len(chains)
            for chain in chains:
                belief[chain] = belief.get(chain, 0.0) + share
    return belief


def main():
    causal_agent.schema_space.cache_clear()
    started = time.perf_counter()
    three = schema_space(3)
    build = time.perf_counter() - started
    two_started = time.perf_counter()
    two = schema_space(2)
    build_two = time.perf_counter() - two_started
    causal_agent.schema_space.cache_clear()
    tracemalloc.start()  # a second build, traced (tracing slows it down; not timed)
    schema_space(3)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    arrays = (three.schema_chains.nbytes + three.abstract_of.nbytes) / 2**10
    print(
        f"schema space, 4-lever rooms: {len(three.schema_chains):,} instantiated schemas in "
        f"{three.num_abstract} abstract classes built in {build * 1e3:.0f} ms, once per "
        f"process (peak {peak / 2**20:.1f} MiB building, arrays {arrays:.0f} KiB)"
    )
    print(
        f"schema space, 3-lever rooms: {len(two.schema_chains):,} schemas in "
        f"{two.num_abstract} abstract classes built in {build_two * 1e3:.0f} ms"
    )

    for label, condition in (("3-lever room (CE3)", "CE3-CE4"), ("4-lever room (CE4)", "CE4")):
        rooms = condition_rooms(condition, np.random.default_rng(0))
        causal_agent.schema_space.cache_clear()  # the room start builds its space, cold
        timed = TimedAgent(CausalAgent(seed=0))
        run_rooms(timed, rooms[:1] if condition == "CE4" else rooms[:6])
        acts = np.array([t for kind, t in timed.decisions if kind == "act"])
        updates = np.array([t for kind, t in timed.decisions if kind == "update"])
        begins = np.array([t for kind, t in timed.decisions if kind == "begin_room"])
        later = begins[1:].max(initial=0) * 1e3
        print(
            f"{label}: {len(acts)} decisions, median {np.median(acts) * 1e3:.3f} ms, "
            f"max {acts.max() * 1e3:.3f} ms; update median {np.median(updates) * 1e3:.3f} ms, "
            f"max {updates.max() * 1e3:.3f} ms; first room start {begins[0] * 1e3:.1f} ms "
            f"(builds the space, cold), later room starts max {later:.2f} ms"
        )

    agent = CausalAgent(seed=0)
    observation = np.zeros(16, dtype=np.int8)
    observation[7:11] = 1
    agent.begin_room(observation, {"num_solutions": 3})
    fast = best_time(lambda: (setattr(agent, "_chain_prior", None), agent.act(observation, {})))
    slow = best_time(lambda: object_chain_prior(three, agent.schema_ok, agent.abstract_prior), 3)
    report("decision in a fresh 4-lever room", fast, slow, "object-level enumeration loop")

    arguments = [(c, i, "none", derive_seed(0, c, i)) for c in CONDITIONS for i in range(40)]
    timings = {}
    for workers in (2, 1):
        executor = LocalExecutor(workers)
        started = time.perf_counter()
        results = [result for _, result in executor.run(run_agent, arguments)]
        timings[workers] = time.perf_counter() - started
        executor.close()
    attempts = np.mean([r["attempts"] for u in results for r in u["rooms"]])
    print(
        f"full protocol: {len(arguments)} agents in {timings[2]:.1f} s on 2 workers "
        f"(target < 600 s); mean {attempts:.2f} attempts per room"
    )
    report("full 240-agent protocol", timings[2], timings[1], "1 worker")


if __name__ == "__main__":
    main()
