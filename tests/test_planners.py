"""Symbolic (eq. 2.6), haptic (eq. 2.1) and GEP (eq. 2.7) planners, episodes and statistics."""

import json

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from howwhy.inference.earley import EarleyParser
from howwhy.inference.planner_names import PLANNERS
from howwhy.inference.planners import (
    END,
    GEPPlanner,
    HapticPlanner,
    HapticPolicy,
    LookAheadPlanner,
    Planner,
    SymbolicPlanner,
    as_chooser,
    make_planner,
)
from howwhy.models.grammar import load_bottle_grammar
from howwhy.models.haptic import HapticConfig, HapticModel
from howwhy.sims.bottle.names import ACTIONS, BOTTLES
from howwhy.studies.bottle import robot as br
from howwhy.studies.bottle.episodes import Recorder, load_planner, rollout, run_episode
from howwhy.studies.run import atomic

REST = np.array([0.11, 0.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def grammar():
    return load_bottle_grammar()


class FixedModel(HapticModel):
    """A haptic model whose softmax is a fixed table: next-action law per current action."""

    def __init__(self, table):
        super().__init__(HapticConfig(action_names=ACTIONS))
        self.table = table

    def next_action_probabilities(self, robot_post, current):
        return self.table(int(np.atleast_1d(current)[0]))

    def next_action_log_probabilities(self, robot_post, current):
        with np.errstate(divide="ignore"):
            return np.log(self.next_action_probabilities(robot_post, current))


def prefer(action, weight=0.9):
    row = np.full(len(ACTIONS), (1 - weight) / (len(ACTIONS) - 1))
    row[ACTIONS.index(action)] = weight
    return row


def test_symbolic_samples_the_grammar_prior(grammar):
    planner = SymbolicPlanner(grammar)
    parser = EarleyParser(grammar)
    rng = np.random.default_rng(0)
    decision = planner.choose(("approach", "grasp"), REST, rng)
    assert decision.distribution == pytest.approx(
        parser.next_symbol_distribution(("approach", "grasp"))
    )
    draws = [planner.choose(("approach", "grasp"), REST, rng).action for _ in range(400)]
    law = decision.distribution
    for action in ("push", "twist", "pinch"):
        assert draws.count(action) / 400 == pytest.approx(law[action], abs=0.07)
    assert planner.choose((), REST, rng).action == "approach"


def test_symbolic_stops_at_the_end_of_a_sentence(grammar):
    planner = SymbolicPlanner(grammar)
    done = tuple("approach grasp push twist unpush pull".split())
    decision = planner.choose(done, REST, np.random.default_rng(0))
    assert decision.action is None and decision.distribution[END] == pytest.approx(1.0)


def test_haptic_planner_samples_eq_2_1():
    model = FixedModel(lambda current: prefer("pinch", 1.0) if current == 1 else prefer("grasp"))
    planner = HapticPlanner(HapticPolicy(model))
    decision = planner.choose(("approach", "grasp"), REST, np.random.default_rng(0))
    assert decision.action == "pinch" and decision.distribution["pinch"] == 1.0
    assert sum(decision.distribution.values()) == pytest.approx(1.0)


def test_haptic_policy_checks_its_inputs():
    policy = HapticPolicy(FixedModel(lambda c: prefer("grasp")))
    with pytest.raises(ValueError, match="step 1: robot post-condition must be 4 finite"):
        policy.distribution(("approach",), np.zeros(3))
    with pytest.raises(ValueError, match="action 'dance' unknown to the haptic model"):
        policy.distribution(("dance",), REST)
    with pytest.raises(ValueError, match="predicts 10 actions, got 2 action names"):
        HapticPolicy(FixedModel(lambda c: prefer("grasp")), ("a", "b"))


def test_gep_is_grammar_law_times_haptic_row(grammar):
    """Eq. 2.7 with executed rows one-hot: p(k) proportional to g(k | a_0:t) q_k."""
    row = prefer("pinch", 0.6)
    planner = GEPPlanner(grammar, HapticPolicy(FixedModel(lambda c: row)))
    executed = ("approach", "grasp")
    decision = planner.choose(executed, REST, np.random.default_rng(0))
    law = EarleyParser(grammar).next_symbol_distribution(executed)
    weights = {a: law[a] * row[ACTIONS.index(a)] for a in ACTIONS}
    total = sum(weights.values())
    for action in ACTIONS:
        assert decision.distribution[action] == pytest.approx(weights[action] / total)
    assert decision.action == "pinch"  # the haptic row overrides the grammar's favourite, push
    # A weak haptic preference leaves the grammar's argmax in place.
    planner = GEPPlanner(grammar, HapticPolicy(FixedModel(lambda c: prefer("pinch", 0.2))))
    assert planner.choose(executed, REST, np.random.default_rng(0)).action == "push"


def test_gep_never_leaves_the_grammar_and_stops_at_the_end(grammar):
    planner = GEPPlanner(grammar, HapticPolicy(FixedModel(lambda c: prefer("ungrasp", 0.99))))
    executed: tuple[str, ...] = ()
    parser = EarleyParser(grammar)
    rng = np.random.default_rng(0)
    for _ in range(30):
        decision = planner.choose(executed, REST, rng)
        if decision.action is None:
            break
        assert parser.next_symbol_distribution(executed)[decision.action] > 0
        executed += (decision.action,)
    assert decision.action is None
    assert parser.sentence_probability(executed) > 0


def test_gep_resyncs_when_a_new_episode_starts(grammar):
    planner = GEPPlanner(grammar, HapticPolicy(FixedModel(lambda c: prefer("push"))))
    rng = np.random.default_rng(0)
    planner.choose(("approach", "grasp"), REST, rng)
    assert planner.choose((), REST, rng).action == "approach"


def test_make_planner_and_chooser(grammar):
    with pytest.raises(ValueError, match="unknown planner 'oracle'"):
        make_planner("oracle")
    with pytest.raises(ValueError, match="planner 'symbolic' needs a grammar"):
        make_planner("symbolic")  # the caller loads the grammar: planners load no files
    with pytest.raises(ValueError, match="needs a trained haptic model"):
        make_planner("gep", grammar)
    choose = as_chooser(make_planner("symbolic", grammar), seed=1)
    action, law = choose((), REST)
    assert action == "approach" and law["approach"] == pytest.approx(1.0)
    # every registered planner is built against the Planner Protocol, and those with a
    # grammar against LookAheadPlanner (the panels' look-ahead)
    model = FixedModel(lambda current: prefer("approach"))
    for name in PLANNERS:
        planner = make_planner(name, grammar, model)
        assert isinstance(planner, Planner) and planner.name == name
        assert isinstance(planner, LookAheadPlanner) == (name != "haptic")


def test_symbolic_planner_argmax_sampling_and_choice_agree(grammar):
    planner = SymbolicPlanner(grammar)
    executed = ("approach", "grasp")
    law = planner.distribution(executed)
    assert planner.next_action(executed) == max(law, key=law.__getitem__)  # eq. 2.5
    # choose() is the robot's step: the same draw as sample() from the same generator
    drawn = [planner.sample(executed, np.random.default_rng(s)) for s in range(20)]
    chosen = [planner.choose(executed, REST, np.random.default_rng(s)).action for s in range(20)]
    assert drawn == chosen


def test_load_planner_reads_the_weights_it_is_given(tmp_path, monkeypatch):
    monkeypatch.setenv("HOWWHY_HAPTIC_WEIGHTS", str(tmp_path / "absent.pt"))
    with pytest.raises(FileNotFoundError, match="howwhy bottle train"):
        load_planner("gep")
    assert load_planner("symbolic").name == "symbolic"  # needs no weights
    torch.manual_seed(0)
    atomic.write_atomically(
        tmp_path / "absent.pt", HapticModel(HapticConfig(action_names=ACTIONS)).save
    )
    action, law = as_chooser(load_planner("gep"), 0)((), REST)
    assert action == "approach"


def test_episode_records_actions_forces_and_outcome(grammar):
    planner = GEPPlanner(grammar, HapticPolicy(FixedModel(lambda c: prefer("twist", 0.5))))
    episode = run_episode("1", planner, seed=0)
    assert episode["success"] and episode["data"] == "simulated"
    assert episode["actions"][0] == "approach" and episode["actions"][-1] == "pull"
    n = len(episode["actions"])
    assert len(episode["distributions"]) == len(episode["post_conditions"]) == n
    assert len(episode["peak_force"]) == n and all(len(p) == 4 for p in episode["post_conditions"])
    json.dumps(episode)
    # A planner blind to the push lock fails bottle 2 and says why in its actions.
    failed = run_episode("2", planner, seed=0)
    assert not failed["success"] and "push" not in failed["actions"]


def test_rollout_reports_every_frame_and_action_to_its_recorder():
    class Count(Recorder):
        def __init__(self):
            self.started, self.frames, self.done = 0, [], []

        def start(self, world):
            self.started += 1

        def frame(self, world, frame, step, index):
            self.frames.append((step, index))

        def action_done(self, world, step):
            self.done.append((step, len(world.history)))

    script = ("approach", "grasp", "twist", "pull")

    def choose(executed, condition):
        if len(executed) == len(script):
            return None, {}
        return script[len(executed)], {script[len(executed)]: 1.0}

    count = Count()
    run = rollout("1", choose, seed=3, recorder=count)
    assert run.actions == list(script) and run.lock == "none" and run.seed == 3
    assert count.started == 1 and count.done == [(s, s + 1) for s in range(len(script))]
    assert count.frames[0] == (0, 0) and {s for s, _ in count.frames} == set(range(len(script)))
    assert len(run.post_conditions) == len(run.peak_force) == len(script)


def test_success_rates_and_chi_square_match_scipy():
    from scipy.stats import chi2_contingency

    episodes = {}
    for planner, wins in (("gep", 9), ("symbolic", 5), ("haptic", 4)):
        for r in range(10):
            episodes[f"{planner}{r}"] = {"planner": planner, "bottle": "1", "success": r < wins}
    rates = br.success_rates(episodes)
    assert rates == {"gep": {"1": 0.9}, "symbolic": {"1": 0.5}, "haptic": {"1": 0.4}}
    tests = br.chi_square_tests(episodes)
    chi2, p, dof, _ = chi2_contingency([[9, 1], [5, 5]], correction=False)
    assert tests["gep_vs_symbolic"]["chi2"] == pytest.approx(chi2)
    assert (
        tests["gep_vs_symbolic"]["p"] == pytest.approx(p) and tests["gep_vs_symbolic"]["dof"] == 1
    )
    assert set(tests) == {"gep_vs_symbolic", "gep_vs_haptic", "symbolic_vs_haptic"}


def test_trends_are_checked_from_rates():
    rates = {
        "gep": {b: 1.0 for b in "12345"},
        "symbolic": {"1": 0.9, "2": 0.6, "3": 0.2, "4": 0.9, "5": 0.6},
        "haptic": {"1": 0.8, "2": 0.6, "3": 0.5, "4": 0.3, "5": 0.2},
    }
    assert all(br.trends(rates).values())
    rates["haptic"]["1"] = 1.0
    assert not br.trends(rates)["symbolic_ahead_of_haptic_on_bottle_1"]


def test_bottle_robot_study_is_registered_as_simulated():
    from howwhy.studies.run.registry import select_studies

    (found,) = select_studies(["bottle-robot"])
    assert found.synthetic and found.chapter == "chapter 2"


@pytest.mark.slow
def test_quick_reproduce_of_the_robot_study(tmp_path):
    from howwhy.studies.cli.main import main

    out = tmp_path / "run"
    assert main(["reproduce", "--only", "bottle-robot", "--out", str(out), "--quiet"]) == 0
    results = json.loads((out / "bottle-robot" / "results.json").read_text())
    assert results["data"] == "synthetic" and set(results["success"]) == set(PLANNERS)
    assert set(results["chi2"]) == {"gep_vs_symbolic", "gep_vs_haptic", "symbolic_vs_haptic"}
    assert (out / "bottle-robot" / "success.png").exists()
    units = list((out / "bottle-robot" / "units").glob("b*_gep_r*.json"))
    assert len(units) == br.QUICK_RUNS * len(BOTTLES)


@settings(max_examples=25, deadline=None)
@given(
    st.lists(st.floats(0.01, 1.0), min_size=len(ACTIONS), max_size=len(ACTIONS)),
    st.sampled_from([(), ("approach",), ("approach", "grasp"), ("approach", "grasp", "pinch")]),
)
def test_gep_law_is_a_distribution_on_grammatical_actions(row, executed):
    grammar = load_bottle_grammar()
    row = np.asarray(row) / np.sum(row)
    planner = GEPPlanner(grammar, HapticPolicy(FixedModel(lambda c: row)))
    decision = planner.choose(executed, REST, np.random.default_rng(0))
    law = EarleyParser(grammar).next_symbol_distribution(executed)
    assert sum(decision.distribution.values()) == pytest.approx(1.0)
    assert all(decision.distribution[a] == 0 for a in law if law[a] == 0)
    assert law[decision.action] > 0


@pytest.mark.parametrize(
    "options, message",
    [
        ({"epochs": 0}, "option epochs must be a whole number >= 1, got 0"),
        ({"runs": 0}, "option runs must be a whole number >= 1, got 0"),
        ({"max_actions": -3}, "option max_actions must be a whole number >= 1, got -3"),
        ({"runs": 2.5}, "option runs must be a whole number >= 1, got 2.5"),
    ],
)
def test_bottle_robot_study_refuses_bad_counts_before_training(options, message, monkeypatch):
    from howwhy.studies.bottle import robot
    from howwhy.studies.run.registry import all_studies

    def no_work(*args, **kwargs):
        raise AssertionError("the study started working")

    monkeypatch.setattr(robot, "run_matrix", no_work)

    class Context:
        quick = True

        def __init__(self):  # the run resolves the options before the study starts
            self.options = robot.RobotOptions.from_options("quick", options)
            self.units = no_work

    with pytest.raises(ValueError, match=message):
        all_studies()["bottle-robot"].run(Context())


def sharp_model(favourite: str, gap: float) -> HapticModel:
    """A real haptic model whose logits ignore the input: ``favourite`` leads every other
    action by ``gap`` nats (a deliberately over-confident, sharp model)."""
    model = HapticModel(HapticConfig(action_names=ACTIONS))
    with torch.no_grad():
        model.predictor.out.weight.zero_()
        model.predictor.out.bias.fill_(-gap / 2)
        model.predictor.out.bias[ACTIONS.index(favourite)] = gap / 2
    return model.eval()


def test_eq_2_7_in_log_space_survives_a_sharp_model(grammar):
    """After a twist against a locked push cap the grammar allows only unpush; a sharp model
    that bets on pull gives unpush a probability that a float32 softmax rounds to exactly 0
    (the ValueError of the old step). In float64 log space it stays positive and wins."""
    model = sharp_model("pull", 150.0)
    logits = torch.tensor(model.next_action_log_probabilities(REST, 4), dtype=torch.float32)
    assert torch.softmax(logits, 0)[ACTIONS.index("unpush")].item() == 0.0  # float32 underflow
    log_probs = model.next_action_log_probabilities(REST, ACTIONS.index("twist"))
    assert log_probs.dtype == np.float64 and np.isfinite(log_probs).all()
    assert log_probs[ACTIONS.index("unpush")] == pytest.approx(-150.0, abs=1e-6)
    planner = GEPPlanner(grammar, HapticPolicy(model), haptic_floor=0.0)  # no fallback
    executed = tuple("approach grasp push twist".split())
    decision = planner.choose(executed, REST, np.random.default_rng(0))
    assert decision.action == "unpush" and decision.distribution["unpush"] == 1.0
    assert decision.note is None and planner.notes == []
    # Where several actions are grammatical the haptic row still decides, however small.
    decision = planner.choose(("approach", "grasp"), REST, np.random.default_rng(0))
    assert decision.action == "push" and decision.note is None  # grammar's favourite


def test_gep_falls_back_to_the_grammar_below_the_haptic_floor_and_says_so(grammar):
    model = sharp_model("pull", 150.0)  # unpush: e^-150, far below the 1e-12 floor
    planner = GEPPlanner(grammar, HapticPolicy(model), haptic_floor=1e-12)
    executed = ("approach", "grasp", "push", "twist")
    decision = planner.choose(executed, REST, np.random.default_rng(0))
    assert decision.action == "unpush"
    assert decision.distribution == pytest.approx(
        EarleyParser(grammar).next_symbol_distribution(executed)
    )
    assert "below 1e-12" in decision.note and "grammar's law alone" in decision.note
    assert planner.notes == [decision.note]
    # A floor of 0 keeps the haptic row however small (no fallback, no note).
    planner = GEPPlanner(grammar, HapticPolicy(model), haptic_floor=0.0)
    assert planner.choose(executed, REST, np.random.default_rng(0)).note is None
    with pytest.raises(ValueError, match="haptic_floor must be in"):
        GEPPlanner(grammar, HapticPolicy(model), haptic_floor=1.5)


def test_episode_record_lists_the_fallback_notes(grammar):
    planner = GEPPlanner(grammar, HapticPolicy(sharp_model("move", 200.0)))
    episode = run_episode("1", planner, seed=0, max_actions=6)
    assert episode["planner_notes"], episode["actions"]
    assert all("grammar's law alone" in note for note in episode["planner_notes"])


def test_look_ahead_shows_the_next_steps_with_path_probabilities(grammar):
    planner = GEPPlanner(grammar, HapticPolicy(FixedModel(lambda c: prefer("pinch", 0.6))))
    executed = ("approach", "grasp")
    decision = planner.choose(executed, REST, np.random.default_rng(0))
    tree = planner.look_ahead(executed, decision.distribution, depth=3)
    node = tree.find(executed)
    candidates = {c.symbol: c for c in node.children}
    assert candidates["pinch"].probability == pytest.approx(decision.distribution["pinch"])
    # Two more levels below each candidate: path probability x p(next | path, G).
    parser = EarleyParser(grammar)
    law = parser.next_symbol_distribution(executed + ("pinch",))
    twist = next(c for c in candidates["pinch"].children if c.symbol == "twist")
    assert twist.kind == "lookahead"
    assert twist.probability == pytest.approx(decision.distribution["pinch"] * law["twist"])
    assert {c.symbol for c in twist.children} == {"unpinch"}
    assert not twist.children[0].children  # depth 3: candidate + 2 look-ahead levels
    shallow = planner.look_ahead(executed, decision.distribution, depth=1)
    assert all(not c.children for c in shallow.find(executed).children)
    symbolic = SymbolicPlanner(grammar)
    law = symbolic.distribution(executed)
    deep = symbolic.look_ahead(executed, law, depth=4)
    assert max(len(n.prefix) for n in deep.nodes()) == len(executed) + 4
    with pytest.raises(ValueError, match="depth must be at least 1"):
        symbolic.look_ahead(executed, law, depth=0)


def test_study_units_get_the_haptic_model_by_value():
    """Episode units carry the model itself (base64 text), never a path: a unit on a machine
    without the study's disk still has it. Keys and arguments are deterministic."""
    import base64

    weights = br.encode_weights(sharp_model("push", 5.0))
    captured = []

    def record(fn, arguments):
        captured.append(arguments)
        return {key: fn(*args) for key, args in list(arguments.items())[:1]}

    br.run_matrix(["2"], ["symbolic", "gep"], 2, 7, weights, record, max_actions=2, replicate=1)
    br.run_matrix(["2"], ["symbolic", "gep"], 2, 7, weights, record, max_actions=2, replicate=1)
    first, second = captured
    assert first == second and list(first) == [
        "b2_symbolic_t1_r00",
        "b2_gep_t1_r00",
        "b2_symbolic_t1_r01",
        "b2_gep_t1_r01",
    ]
    for _, planner, _, text, _ in first.values():
        assert isinstance(text, str)
        if planner == "gep":
            assert HapticModel.from_bytes(base64.b64decode(text)).config.action_names == ACTIONS
        else:
            assert text == ""  # symbolic units carry no model
    # replicate 0 of the main model keeps the keys of a single-model study
    keys = br.run_matrix(["2"], ["gep"], 1, 7, weights, lambda fn, a: a, max_actions=2)
    assert list(keys) == ["b2_gep_r00"]
    tagged = br.run_matrix(["2"], ["gep"], 1, 7, weights, lambda fn, a: a, 2, 0, "-human")
    assert list(tagged) == ["b2_gep-human_t0_r00"]


def test_training_study_runs_every_training_seed_and_the_ablation(tmp_path, monkeypatch):
    """The study with training: K models per reading of L_prediction, one matrix each, rates
    with their range over the seeds, and the held-out tables (small data: 2 demonstrations
    per bottle, 2 epochs)."""
    import base64

    from howwhy.studies.bottle import haptic_training
    from howwhy.studies.run.executor import LocalExecutor
    from howwhy.studies.run.folder import StudyContext
    from howwhy.studies.run.registry import select_studies

    def small_unit(kind, seed, epochs, prediction_loss="both"):
        model, history, info = haptic_training.train_simulated_haptic(
            seed=seed,
            epochs=epochs,
            counts={"1": 2, "2": 2, "3": 2},
            prediction_loss=prediction_loss,
        )
        return {**info, "history": history, "weights": br.encode_weights(model)}

    monkeypatch.setattr(br, "training_unit", small_unit)
    (study,) = select_studies(["bottle-robot"])
    ctx = StudyContext(study, tmp_path, "quick", 0, LocalExecutor(1))
    given = {"bottles": ["2"], "runs": 1, "epochs": 2, "max_actions": 4, "training_seeds": 2}
    ctx.options = study.options.from_options("quick", {**given, "real_haptic": False})
    ctx.folder.mkdir(parents=True, exist_ok=True)
    result = study.run(ctx)
    assert result["training_seeds"] == 2 and result["prediction_loss"] == "both"
    assert set(result["haptic_simulated"]) == {
        f"haptic_{loss}_t{k}" for loss in ("both", "human") for k in (0, 1)
    }
    low, high = result["success_range"]["gep"]["2"]
    assert low <= result["success"]["gep"]["2"] <= high
    # one set of tests and trends per training seed, from that seed's own rates
    assert len(result["chi2_by_training_seed"]) == len(result["trends_by_training_seed"]) == 2
    by_seed = zip(
        result["success_by_training_seed"], result["trends_by_training_seed"], strict=True
    )
    for rates, checks in by_seed:
        assert checks == br.trends(rates)
    assert result["ablation"]["prediction_loss"] == "human"
    assert set(result["ablation"]["success"]) == {"haptic", "gep"}
    units = sorted(p.stem for p in (ctx.folder / "units").glob("b2_*.json"))
    assert "b2_gep_r00" in units and "b2_gep_t1_r00" in units and "b2_gep-human_t1_r00" in units
    for name in ("haptic_training", "haptic_held_out", "haptic_cells", "haptic_grasp_rows"):
        assert (ctx.folder / f"{name}.csv").is_file(), name
    saved = HapticModel.load(ctx.folder / "haptic_simulated.pt")  # training seed 0, "both"
    assert saved.config.prediction_loss == "both"
    assert base64.b64encode(saved.to_bytes()).decode() == br.weights_text(
        ctx.folder / "haptic_simulated.pt"
    )
