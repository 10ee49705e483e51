"""Benchmark of one scout round (target: under 50 ms) and of the study's games.

Each piece is timed against a straightforward baseline in the same run: the forecast of all
64 joint plans from 12 shared rollouts against rolling out every plan's scouts separately;
the compiled forecast to the game's end (``--horizon end``) against the Python oracle
(``sims/scout/reference.py``) it replaced; whole games with the Bayesian commander at the
4-round horizon and to the game's end against the same games played with the Python oracle's
forecast and searches patched in (CPU time of this thread; the records must be equal);
the expected belief change of all plans in one array pass against one belief update per
(plan, message); the explanation choice with the emission table cached against recomputing
it per candidate; a full round against the 50 ms target; the study's games on 2 worker
processes against 1; the exact-posterior round (``--update posterior``) against the
projected-gradient round it replaces and against the 50 ms target.
"""

from __future__ import annotations

import contextlib
import time

import numpy as np
from harness import best_time, report

from howwhy.inference.hmm import ExplanationChooser
from howwhy.inference.tom import (
    GridPosterior,
    ToMConfig,
    all_feedbacks,
    belief_update,
    choose_proposal,
    feedback_probabilities,
)
from howwhy.models.explanation import (
    DEFAULT_EXPLAINER,
    SCORES,
    explanation_cost,
    log_emission,
    ritualized_forms,
)
from howwhy.sims.scout import (
    GameConfig,
    execute_round,
    forecast,
    joint_plans,
    new_game,
    paths,
    plan_fluents,
    reference,
    world,
)
from howwhy.sims.scout.forecast import HORIZON_ROUNDS, sample_world
from howwhy.sims.scout.paths import geometry
from howwhy.sims.scout.reference import distance_field, reference_plan_fluents, rollout
from howwhy.sims.scout.world import DEVICE, OBSTACLE, RESOURCE
from howwhy.studies.run.executor import make_executor
from howwhy.studies.scout import commander, game
from howwhy.studies.scout.alignment import simulate_participant, study_arguments
from howwhy.studies.scout.commander import SyntheticCommander
from howwhy.studies.scout.game import play_game
from howwhy.studies.scout.names import GROUPS


def per_plan_fluents(state, kinds, plans):
    """Baseline f(tau, s): roll out the K scouts of every plan on its own."""
    c = state.config
    near, windows, _ = geometry(c.size, c.sensing_radius)
    n_steps = HORIZON_ROUNDS * c.steps_per_round
    to_home = distance_field(kinds != OBSTACLE, c.destination, near)
    rows = []
    for plan in plans:
        paths = [
            rollout(
                kinds,
                int(state.positions[k]),
                int(g),
                state.investigated,
                state.collected,
                ~state.known,
                n_steps,
                c,
            )
            for k, g in enumerate(plan)
        ]
        arrivals = [int(np.argmax(p == c.destination)) for p in paths if c.destination in p]
        last = min(arrivals) if arrivals else n_steps - 1
        visited = np.zeros(c.n_tiles, bool)
        known = state.known.copy()
        for p in paths:
            visited[p[: last + 1]] = True
            known |= windows[p[: last + 1]].any(0)
        if arrivals:
            rounds = state.round + np.ceil((last + 1) / c.steps_per_round)
        else:
            remaining = min(to_home[p[-1]] for p in paths)
            rounds = state.round + HORIZON_ROUNDS + np.ceil(remaining / c.steps_per_round)
        rows.append(
            [
                np.clip(1 - rounds / c.max_rounds, 0, 1),
                ((visited & (kinds == DEVICE)) | state.investigated).sum() / c.n_devices,
                known.sum() / c.n_tiles,
                ((visited & (kinds == RESOURCE)) | state.collected).sum() / c.n_resources,
            ]
        )
    return np.array(rows)


@contextlib.contextmanager
def python_kernels():
    """Games played with the Python oracle's forecast and searches, as before they were
    compiled: patched into the modules that call them, restored afterwards."""

    def lists(passable):
        return world.neighbours(int(round(np.sqrt(passable.shape[0]))))

    def fluents(state, kinds, plans, horizon=HORIZON_ROUNDS):
        return reference_plan_fluents(state, kinds, plans, horizon)

    replaced = {
        (game, "plan_fluents"): fluents,
        (commander, "plan_fluents"): fluents,
        (forecast, "reachable"): lambda p, s, _: reference.reachable(p, s, lists(p)),
        (world, "reachable"): lambda p, s, _: reference.reachable(p, s, lists(p)),
        (paths, "path_to_nearest"): lambda p, s, t, _: reference.path_to_nearest(p, s, t, lists(p)),
    }
    saved = {key: getattr(*key) for key in replaced}
    try:
        for (module, name), function in replaced.items():
            setattr(module, name, function)
        yield
    finally:
        for (module, name), function in saved.items():
            setattr(module, name, function)


def bayesian_games(horizon, participants: int = 2) -> list[list[dict]]:
    """The study's games (seed 0) of ``participants`` per format, Bayesian commander."""
    return [
        simulate_participant(group, index, 0, "bayesian", False, horizon)
        for group in GROUPS
        for index in range(participants)
    ]


def compare_games(horizon) -> float:
    """CPU time per game, compiled against the Python oracle; the records must be equal."""
    bayesian_games(horizon, 1)  # compile and import outside the timing
    started = time.thread_time()
    fast = bayesian_games(horizon)
    fast_s = time.thread_time() - started
    with python_kernels():
        started = time.thread_time()
        slow = bayesian_games(horizon)
        slow_s = time.thread_time() - started
    assert fast == slow, "the compiled game differs from the Python oracle's"
    rounds = sum(len(g) for g in fast)
    return report(
        f"Bayesian-commander game, horizon {horizon}",
        fast_s / len(fast),
        slow_s / len(slow),
        "Python forecast and searches",
        f"{len(fast)} games, {rounds} rounds, CPU time per game",
    )


def looped_belief_change(theta, fbar, plans, t, config):
    """Baseline delta(tau): one belief update per plan and message."""
    messages = all_feedbacks(plans.shape[1])
    weights = feedback_probabilities(theta, fbar, plans, plans, messages, config.beta1)
    delta = np.zeros(len(plans))
    for i, plan in enumerate(plans):
        for j, message in enumerate(messages):
            new = belief_update(theta, fbar, plans, plan, message, t, config)
            delta[i] += weights[i, j] * np.linalg.norm(new - theta)
    return delta


def uncached_choice(chooser, common_mind):
    """Baseline eq. 4.7: the emission table of every candidate recomputed each time."""
    predicted = chooser.predicted_state(common_mind)
    values = []
    for attributes, cost in zip(chooser.candidates, chooser.costs, strict=True):
        p_score = predicted @ np.exp(np.asarray(log_emission(chooser.params, attributes)))
        values.append(p_score @ np.array(SCORES) - chooser.cost_weight * cost)
    return int(np.argmax(values))


def main():
    config = GameConfig()
    state = new_game(config, 4)
    for _ in range(3):
        execute_round(state, [0, 2, 1])
    plans = joint_plans(config.n_scouts)
    kinds = sample_world(state, np.random.default_rng(0))
    assert np.allclose(plan_fluents(state, kinds, plans), per_plan_fluents(state, kinds, plans))
    fast = best_time(lambda: plan_fluents(state, kinds, plans))
    slow = best_time(lambda: per_plan_fluents(state, kinds, plans), repeat=2)
    report("forecast f(tau, s) of 64 plans, one state sample", fast, slow, "per-plan rollouts")
    to_the_end = config.max_rounds - state.round
    assert np.array_equal(
        plan_fluents(state, kinds, plans, to_the_end),
        reference_plan_fluents(state, kinds, plans, to_the_end),
    )
    fast = best_time(lambda: plan_fluents(state, kinds, plans, to_the_end))
    slow = best_time(lambda: reference_plan_fluents(state, kinds, plans, to_the_end), repeat=3)
    report(
        "forecast of 64 plans to the game's end (compiled)",
        fast,
        slow,
        "Python oracle",
        f"{to_the_end} rounds",
    )

    rng = np.random.default_rng(1)
    fbar = np.mean([plan_fluents(state, sample_world(state, rng), plans) for _ in range(4)], 0)
    theta, tom = np.array([0.3, 0.3, 0.2, 0.2]), ToMConfig()
    _, delta = choose_proposal(theta, fbar, plans, 4, tom)
    assert np.allclose(delta, looped_belief_change(theta, fbar, plans, 4, tom))
    fast = best_time(lambda: choose_proposal(theta, fbar, plans, 4, tom))
    slow = best_time(lambda: looped_belief_change(theta, fbar, plans, 4, tom), repeat=2)
    report(
        "proposal: expected belief change of 64 plans x 8 messages",
        fast,
        slow,
        "one update per (plan, message)",
    )
    level1 = ToMConfig(level=1)
    fast = best_time(lambda: belief_update(theta, fbar, plans, plans[5], [1, 0, 1], 4, tom))
    slow = best_time(lambda: belief_update(theta, fbar, plans, plans[5], [1, 0, 1], 4, level1))
    report("belief update, level 2 (eq. 4.6)", fast, slow, "level 1 (eq. 4.4)")

    # --update posterior: the scouts' per-round belief work (propose + update) with the exact
    # grid posterior against the projected-gradient path it replaces (goal: under 50 ms)
    posterior = GridPosterior(4, 30)
    for _ in range(10):
        posterior.observe(fbar, plans, plans[5], [1, 0, 1])

    def posterior_round():
        delta = posterior.expected_change(fbar, plans)
        kept = posterior.log_weights.copy()  # every timing starts from the same posterior
        posterior.observe(fbar, plans, plans[int(np.argmax(delta))], [1, 0, 1])
        posterior.log_weights = kept

    def gradient_round():
        best, _ = choose_proposal(theta, fbar, plans, 4, tom)
        belief_update(theta, fbar, plans, plans[best], [1, 0, 1], 4, tom)

    fast, slow = best_time(posterior_round), best_time(gradient_round)
    report(
        f"round's belief work, exact posterior on {len(posterior.grid)} grid points",
        fast,
        slow,
        "projected gradient (eq. 4.6)",
    )
    report("round's belief work, exact posterior", fast, 0.050, "the 50 ms target")

    forms = ritualized_forms()
    costs = [explanation_cost(a) for a in forms]
    chooser = ExplanationChooser(DEFAULT_EXPLAINER, forms, costs, 0.02)
    chooser.observe(3, 4, 0.2)
    assert chooser.choose(0.3) == uncached_choice(chooser, 0.3)
    fast = best_time(lambda: chooser.choose(0.3))
    slow = best_time(lambda: uncached_choice(chooser, 0.3), repeat=2)
    report(
        "explanation choice over 63 ritualised forms (eq. 4.7)",
        fast,
        slow,
        "emission recomputed per candidate",
    )

    theta_star = [0.1, 0.4, 0.1, 0.4]
    started = time.perf_counter()
    records = play_game(SyntheticCommander(theta_star, 0), "ritualized", theta_star, 4, 4)
    per_round = (time.perf_counter() - started) / len(records)
    report(
        "one full round (ritualised format, N_S = 4)",
        per_round,
        0.050,
        "the 50 ms target",
        f"{len(records)} rounds",
    )

    compare_games("end")
    compare_games(4)

    timings = {}
    for workers in (1, 2):
        executor = make_executor("local", workers)
        started = time.perf_counter()
        list(executor.run(simulate_participant, study_arguments(4, 0).values()))
        timings[workers] = time.perf_counter() - started
        executor.close()
    report(
        "study games, 4 participants x 3 formats", timings[2], timings[1], "1 worker", "2 workers"
    )


if __name__ == "__main__":
    main()
