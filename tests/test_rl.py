"""RL protocol: trial schedule, baseline / transfer runs, MAML on rooms, study tables, CLI."""

import argparse
import json

import gymnasium as gym
import numpy as np
import pytest

from howwhy.inference.rl.names import ALGORITHMS
from howwhy.sims.openlock.names import FOUR_LEVER_ROOMS
from howwhy.studies.cli import UsageError
from howwhy.studies.cli import rl as rl_command
from howwhy.studies.openlock.rl import MATRICES, Matrix, assess, figure_3_6, final_table, smooth
from howwhy.studies.openlock.rl_protocol import TrialSchedule, run_protocol
from howwhy.studies.openlock.trials import (
    ProtocolConfig,
    final_value,
    iteration_curves,
    room_order,
)
from howwhy.studies.run.seeds import derive_seed

TINY = {
    "batch_size": 32,
    "learning_starts": 16,
    "replay_size": 200,
    "hidden": (16,),
    "maml_support_steps": 8,
    "maml_query_steps": 8,
}


class ToyRoom(gym.Env):
    """OpenLock's contract in miniature: one-action attempts, two solutions per room."""

    observation_space = gym.spaces.MultiBinary(4)
    action_space = gym.spaces.Discrete(4)

    def __init__(self, schema, room, attempt_limit, reward_strategy):
        self.schema, self.room, self.limit = schema, room, attempt_limit
        self.trials_started = 0
        self._new_trial()

    def _new_trial(self):
        self.found, self.attempts = [], 0
        self.trials_started += 1

    def _obs(self):
        obs = np.zeros(4, np.int8)
        obs[self.room % 4] = 1
        return obs

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if options:
            self.schema, self.room = options["schema"], options["room"]
            self.limit = options["attempt_limit"]
            self._new_trial()
        elif self.attempts >= self.limit or len(self.found) == 2:
            self._new_trial()
        return self._obs(), {}

    def step(self, action):
        self.attempts += 1
        solutions = (self.room % 4, (self.room + 1) % 4)
        new = action in solutions and action not in self.found
        if new:
            self.found.append(int(action))
        finished = len(self.found) == 2 or self.attempts >= self.limit
        info = {
            "attempts": self.attempts,
            "solutions_found": list(self.found),
            "num_solutions": 2,
            "room_finished": finished,
            "state_changed": new,
        }
        return self._obs(), 10.0 * new, True, False, info


def toy_factory(schema, room, attempt_limit, reward):
    return ToyRoom(schema, room, attempt_limit, reward)


def test_trial_schedule_plays_every_trial_in_order_and_records_it():
    env = ToyRoom("CC4", 7, 5, "U")
    schedule = TrialSchedule(env, "target", "CC4", (9, 7), iterations=2, attempt_limit=5, seed=3)
    actions = iter([9 % 4, 0, 0, 10 % 4] + [0] * 200)  # room 9: solutions 1 and 2
    schedule.reset()
    while not schedule.done:
        _, _, terminated, _, _ = schedule.step(next(actions))
        if terminated and not schedule.done:
            schedule.reset()
    rooms = [(r.iteration, r.room) for r in schedule.records]
    assert rooms == [(0, 9), (0, 7), (1, 9), (1, 7)]
    first = schedule.records[0]
    assert (first.attempts, first.solutions_found, first.reward_per_attempt) == (4, 1.0, 5.0)
    assert all(r.attempts <= 5 for r in schedule.records)
    curves = iteration_curves(schedule.records, 2)
    assert curves["attempts"][0] == pytest.approx((4 + 5) / 2)
    assert env.trials_started == 5  # the initial trial of __init__ + four scheduled ones


@pytest.mark.parametrize("algo", ["ppo", "a2c", "trpo", "dqn", "dqn-per", "maml"])
def test_every_algorithm_runs_both_phases_deterministically(algo):
    config = ProtocolConfig(
        algo=algo,
        schema="CE4",
        phase="transfer",
        iterations=2,
        attempt_limit=6,
        seed=4,
        hyperparameters=TINY,
    )
    first = run_protocol(config, toy_factory)
    assert len(first["attempts"]) == len(first["solutions_found"]) == 2
    assert all(1 <= a <= 6 for a in first["attempts"])
    assert first["final_attempts"] == final_value(first["attempts"])
    assert sorted(first["room_order"]) == [7, 8, 9, 10, 11]
    if algo != "maml":
        assert len(first["source"]["attempts"]) == 2
        assert sorted(first["source"]["room_order"]) == [1, 2, 3, 4, 5, 6]
    second = run_protocol(config, toy_factory)
    assert second["attempts"] == first["attempts"]
    assert second["solutions_found"] == first["solutions_found"]


@pytest.mark.parametrize("algo", ["dqn", "dqn-per", "maml"])
def test_learners_run_with_subnormals_flushed_and_the_flag_is_restored(algo):
    """Subnormal floats (which long DQN runs drift into) make CPU arithmetic 20-40x slower."""
    import torch

    seen = []

    def factory(*args):
        env = toy_factory(*args)
        step = env.step

        def probing_step(action):  # runs inside learn(): is 1e-40 flushed to zero there?
            seen.append(float(torch.tensor(1e-20) * torch.tensor(1e-20)))
            return step(action)

        env.step = probing_step
        return env

    config = ProtocolConfig(
        algo=algo, schema="CC4", iterations=1, attempt_limit=4, seed=1, hyperparameters=TINY
    )
    run_protocol(config, factory)
    assert seen and set(seen) == {0.0}
    assert float(torch.tensor(1e-20) * torch.tensor(1e-20)) > 0  # the process default is back


def test_learners_leave_no_sb3_log_folders(tmp_path, monkeypatch):
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # where SB3 would put SB3-<time>
    for algo in ("ppo", "dqn"):
        config = ProtocolConfig(
            algo=algo,
            schema="CC4",
            phase="transfer",
            iterations=1,
            attempt_limit=3,
            hyperparameters=TINY,
        )
        run_protocol(config, toy_factory)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("algo", ["ppo", "a2c", "trpo"])
def test_l2_decays_the_value_network_only(algo):
    """Table 3.2's L2 as in the reference agents: on the value network, not on the policy."""
    import torch

    from howwhy.inference.rl.agents import Hyperparameters, make_agent, value_parameters

    model = make_agent(algo, ToyRoom("CC4", 7, 5, "U"), seed=0, h=Hyperparameters(hidden=(8,)))
    value_ids = {id(p) for p in value_parameters(model.policy)}
    assert value_ids and len(value_ids) < len(list(model.policy.parameters()))
    with torch.no_grad():
        for p in model.policy.parameters():
            p.fill_(1.0)  # (biases start at 0, where decay cannot move them)
            p.grad = torch.zeros_like(p)  # no loss gradient: only the L2 term moves a weight
    before = {name: p.detach().clone() for name, p in model.policy.named_parameters()}
    model.policy.optimizer.step()
    for name, p in model.policy.named_parameters():
        moved = not torch.equal(before[name], p.detach())
        assert moved == (id(p) in value_ids), name


def test_dqn_l2_decays_the_q_network():
    from howwhy.inference.rl.agents import Hyperparameters, make_agent

    model = make_agent("dqn", ToyRoom("CC4", 7, 5, "U"), seed=0, h=Hyperparameters(l2=0.004))
    assert [g["weight_decay"] for g in model.policy.optimizer.param_groups] == [0.008]


def test_ppo_learns_the_toy_rooms():
    config = ProtocolConfig(
        algo="ppo",
        schema="CC4",
        phase="baseline",
        iterations=40,
        attempt_limit=20,
        hyperparameters={**TINY, "batch_size": 64, "learning_rate": 1e-2},
    )
    attempts = run_protocol(config, toy_factory)["attempts"]
    # uniform play needs 2 + 4 = 6 attempts for both solutions; a policy that cannot see which
    # solution it already found does best splitting between the two: 1 + 2 = 3 attempts
    assert np.mean(attempts[:5]) > 4.5
    assert np.mean(attempts[-10:]) < 4.0


def test_real_openlock_env_runs_through_the_protocol():
    pytest.importorskip("howwhy.sims.openlock")
    config = ProtocolConfig(
        algo="ppo",
        schema="CC4",
        phase="transfer",
        iterations=1,
        attempt_limit=4,
        hyperparameters=TINY,
    )
    result = run_protocol(config)
    assert result["attempts"] == [4.0]  # random play cannot solve a 4-lever room in 4 attempts
    assert 0 <= result["solutions_found"][0] <= 1
    assert result["env_steps"] == (6 + 5) * 4 * 3


def test_bad_configurations_name_the_parameter():
    with pytest.raises(ValueError, match="^algo: 'sac'"):
        ProtocolConfig(algo="sac")
    with pytest.raises(ValueError, match="^schema: 'CC3' is not one of CC4, CE4"):
        ProtocolConfig(schema="CC3")
    with pytest.raises(ValueError, match="^iterations: must be at least 1"):
        ProtocolConfig(iterations=0)
    with pytest.raises(ValueError, match="^attempt_limit: must be at least 1"):
        ProtocolConfig(attempt_limit=0)
    with pytest.raises(ValueError, match="unknown hyper-parameter"):
        run_protocol(ProtocolConfig(hyperparameters={"lr": 1}), toy_factory)


def test_cli_reports_a_protocol_error_as_its_option():
    error = rl_command._config_error(ValueError("attempt_limit: must be at least 1, got 0"))
    assert str(error) == "--attempt-limit: must be at least 1, got 0"


def test_sb3_learners_and_maml_order_the_target_rooms_alike():
    """One rule for every learner: the ("room order", part) stream of the run's seed."""
    config = dict(schema="CE4", iterations=1, attempt_limit=3, seed=5, hyperparameters=TINY)
    orders = {
        (algo, phase): run_protocol(ProtocolConfig(algo=algo, phase=phase, **config), toy_factory)[
            "room_order"
        ]
        for algo in ("a2c", "maml")
        for phase in ("baseline", "transfer")
    }
    assert len({tuple(order) for order in orders.values()}) == 1
    assert tuple(orders["a2c", "baseline"]) == room_order(FOUR_LEVER_ROOMS, 5, "target")
    assert room_order(FOUR_LEVER_ROOMS, 5, "source") != room_order(FOUR_LEVER_ROOMS, 5, "target")


def test_sweep_options_reach_the_matrix():
    matrix = Matrix.from_options("quick", {"algos": ["trpo"], "schemas": ["CC4"], "iterations": 2})
    assert (matrix.algos, matrix.schemas, matrix.iterations) == (("trpo",), ("CC4",), 2)
    assert matrix.rewards == MATRICES["quick"].rewards
    assert matrix.hyperparameters == MATRICES["quick"].hyperparameters
    assert Matrix.from_options("paper", {}) == MATRICES["paper"]
    with pytest.raises(ValueError, match="unknown"):
        Matrix.from_options("quick", {"algo": ["ppo"]})


def test_matrix_runs_maml_with_reward_u_only():
    matrix = Matrix(("ppo", "maml"), ("U", "B"), schemas=("CC4",), phases=("baseline",))
    assert matrix.cells() == [
        ("ppo", "U", "CC4", "baseline"),
        ("ppo", "B", "CC4", "baseline"),
        ("maml", "U", "CC4", "baseline"),
    ]
    # 5 learners x 6 rewards x 2 schemas x 3 phases, MAML with U only; 3 seeds per cell
    assert len(MATRICES["paper"].cells()) == 5 * 6 * 2 * 3 + 2 * 3
    assert MATRICES["paper"].seeds == 3


def test_final_table_and_findings_read_the_numbers():
    def cell(algo, schema, phase, attempts):
        return {
            "algo": algo,
            "reward": "U",
            "schema": schema,
            "phase": phase,
            "final_attempts": attempts,
            "final_solutions_found": 1.0,
            "attempts": [2 * attempts, attempts, 0],
        }

    results = {}
    for algo, numbers in {
        "ppo": (9, 30, 24, 40),
        "a2c": (50, 40, 60, 70),
        "dqn": (600, 650, 690, 700),
        "trpo": (5, 12, 6, 6),
        "maml": (600, 8, 650, 30),
    }.items():
        for (schema, phase), value in zip(
            [("CC4", "baseline"), ("CC4", "transfer"), ("CE4", "baseline"), ("CE4", "transfer")],
            numbers,
            strict=True,
        ):
            results[f"{algo}_U_{schema}_{phase}"] = cell(algo, schema, phase, value)
    rows = final_table(results)
    ppo_cc4 = next(r for r in rows if (r["algo"], r["schema"]) == ("ppo", "CC4"))
    assert ppo_cc4["transfer_gap"] == 21 and ppo_cc4["mean_gap"] == 21
    assert ppo_cc4["baseline_mean_attempts"] == 9
    matrix = Matrix(
        ("ppo", "a2c", "dqn", "trpo", "maml"), ("U",), iterations=200, attempt_limit=700
    )
    findings = assess(rows, matrix)
    claims = {f["claim"]: f for f in findings}
    ppo = claims["PPO baseline ends at or below about 10 (CC4) / 25 (CE4) attempts"]
    assert ppo["passed"] and ppo["measured"].startswith("CC4 9.0, CE4 24.0")
    trpo = claims["TRPO baseline ends at or below about 10 (CC4) / 25 (CE4) attempts"]
    assert trpo["passed"] and trpo["measured"].startswith("CC4 5.0, CE4 6.0")
    transfer = claims["Transfer negative in nearly every cell"]
    assert not transfer["passed"]  # 2 of 8 cells positive: more than "nearly every" allows
    assert "6/8 cells negative" in transfer["measured"]
    assert "positive: a2c CC4 (-10.0) (" in transfer["measured"]
    assert transfer["measured"].endswith("over all iterations (mean attempts) 6/8 negative")
    assert claims["DQN-type agents do poorly"]["passed"]
    assert claims["MAML adapts better than fine-tuned TRPO on CC4"] == {
        "claim": "MAML adapts better than fine-tuned TRPO on CC4",
        "passed": True,
        "measured": "MAML 8.0 vs TRPO transfer 12.0",
        "test": "MAML's final attempts below fine-tuned TRPO's",
        "note": False,
    }
    assert claims["MAML stays worse than TRPO trained on the 4-lever rooms on CC4"]["passed"]
    assert not claims["MAML adapts better than fine-tuned TRPO on CE4"]["passed"]
    harder = claims["CE4 harder than CC4 for RL too"]
    assert harder["passed"] and harder["measured"] == "more final attempts on CE4 in 5/5 cells"
    assert not any(f["note"] for f in findings)  # no incongruent runs, so no reading of them


def test_smooth_is_a_trailing_mean():
    np.testing.assert_allclose(smooth([1, 2, 3, 4], 2), [1.5, 2.5, 3.5])
    np.testing.assert_allclose(smooth([5.0], 50), [5.0])


def _cli(argv):
    parser = argparse.ArgumentParser()
    rl_command.configure(parser)
    return rl_command.run(parser.parse_args(argv))


def test_rl_run_json_prints_the_contract_keys(capsys, monkeypatch):
    monkeypatch.setattr(
        "howwhy.studies.openlock.rl_protocol.run_protocol.__defaults__", (toy_factory, None, None)
    )
    assert (
        _cli(
            [
                "run",
                "--algo",
                "a2c",
                "--scale",
                "quick",
                "--iterations",
                "2",
                "--attempt-limit",
                "5",
                "--json",
            ]
        )
        == 0
    )
    printed = json.loads(capsys.readouterr().out)
    assert set(printed) == {"seeds", "mean"}
    (only,) = printed["seeds"]
    assert set(only) == {"seed", "attempts", "solutions_found", "final_attempts"}
    assert len(only["attempts"]) == 2 and printed["mean"]["attempts"] == only["attempts"]


def test_rl_sweep_resumes_from_finished_units(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(
        "howwhy.studies.openlock.rl_protocol.run_protocol.__defaults__", (toy_factory, None, None)
    )
    out = tmp_path / "sweep"
    argv = [
        "sweep",
        "--iterations",
        "1",
        "--attempt-limit",
        "3",
        "--algos",
        "a2c",
        "--schemas",
        "CC4",
        "--set",
        "a2c.n_steps=16",
        "--workers",
        "1",
        "--quiet",
    ]
    assert _cli([*argv, "--out", str(out)]) == 0
    units = out / "openlock-rl" / "units"
    assert sorted(p.name for p in units.iterdir()) == [
        "a2c_U_CC4_baseline_seed0",
        "a2c_U_CC4_baseline_seed0.json",
        "a2c_U_CC4_transfer_seed0",
        "a2c_U_CC4_transfer_seed0.json",
    ]
    assert (units / "a2c_U_CC4_baseline_seed0" / "agent.zip").stat().st_size > 0
    kept = (units / "a2c_U_CC4_baseline_seed0.json").stat().st_mtime_ns
    (units / "a2c_U_CC4_transfer_seed0.json").unlink()
    (out / "openlock-rl" / "results.json").unlink()
    capsys.readouterr()
    assert _cli([*argv, "--resume", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)  # what was written, alone on stdout
    assert summary["run_folder"] == str(out)
    assert summary["studies"]["openlock-rl"]["results"] == str(out / "openlock-rl" / "results.json")
    assert summary["agents"] == [
        str(units / f"a2c_U_CC4_{phase}_seed0" / "agent.zip") for phase in ("baseline", "transfer")
    ]
    assert (units / "a2c_U_CC4_baseline_seed0.json").stat().st_mtime_ns == kept
    assert (units / "a2c_U_CC4_transfer_seed0.json").exists()
    results = json.loads((out / "openlock-rl" / "results.json").read_text())
    assert results["data"] == "synthetic" and results["cells"] == 2
    assert results["matrix"]["algos"] == ["a2c"] and results["matrix"]["iterations"] == 1
    config = json.loads((out / "config.json").read_text())
    assert config["options"]["study_options"]["schemas"] == ["CC4"]
    # only what was given is passed; the run folder records the matrix resolved at its scale
    assert "rewards" not in config["options"]["study_options"]
    resolved = config["resolved_options"]["openlock-rl"]
    assert resolved["rewards"] == ["U"] and resolved["schemas"] == ["CC4"]
    assert resolved["iterations"] == 1 and resolved["phases"] == ["baseline", "transfer"]
    # the override is recorded in the run folder and reaches every unit
    assert config["options"]["study_options"]["set"] == {"a2c.n_steps": 16}
    unit = json.loads((units / "a2c_U_CC4_baseline_seed0.json").read_text())
    assert unit["result"]["hyperparameters"]["a2c.n_steps"] == 16
    with pytest.raises(UsageError, match="--schemas \\['CE4'\\] contradicts the run"):
        _cli([*argv[:-7], "--schemas", "CE4", "--workers", "1", "--quiet", "--resume", str(out)])
    with pytest.raises(UsageError, match="--algos: foo"):
        _cli(["sweep", "--algos", "foo", "--out", str(tmp_path / "x")])


def test_howwhy_rl_bad_input_is_one_line_and_exit_2(capsys, tmp_path):
    from howwhy.studies.cli.main import main

    assert main(["rl", "sweep", "--algos", "ppo,sac", "--out", str(tmp_path / "x")]) == 2
    error = capsys.readouterr().err.strip()
    assert error == "howwhy rl: error: --algos: sac not in dqn,dqn-per,a2c,trpo,ppo,maml"


@pytest.fixture
def nothing_runs(monkeypatch):
    """Make any protocol run or study run fail the test: a refused command must not start."""

    def ran(*args, **kwargs):
        raise AssertionError("the command ran instead of refusing")

    monkeypatch.setattr("howwhy.studies.openlock.rl_protocol.run_protocol", ran)
    monkeypatch.setattr("howwhy.studies.openlock.rl_protocol.run_protocol_jax", ran)
    monkeypatch.setattr("howwhy.studies.cli.rl.run_study_command", ran)


@pytest.mark.parametrize("option", ["--algos", "--rewards", "--schemas", "--phases"])
@pytest.mark.parametrize("text", ["", ",", " , "])
def test_rl_sweep_refuses_an_empty_selection(option, text, capsys, tmp_path, nothing_runs, howwhy):
    """Issue 14 item 5: an empty selection is an error, not the default set."""
    out = tmp_path / "run"
    code, _, err = howwhy("rl", "sweep", option, text, "--out", str(out))
    assert code == 2
    [line] = err.splitlines()
    assert line.startswith(f"howwhy rl: error: {option} {text!r} selects nothing (choose from ")
    assert not out.exists()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["run", "--iterations", "0"], "argument --iterations: 0 is below the minimum 1"),
        (["run", "--iterations", "1e9"], "argument --iterations: '1e9' is not a whole number"),
        (
            ["run", "--iterations", "1000000000"],
            "argument --iterations: 1000000000 is above the maximum 2000 (iterations per phase",
        ),
        (["sweep", "--iterations", "2001"], "argument --iterations: 2001 is above the maximum"),
        (["run", "--attempt-limit", "0"], "argument --attempt-limit: 0 is below the minimum 1"),
        (
            ["sweep", "--attempt-limit", "10001"],
            "argument --attempt-limit: 10001 is above the maximum 10000 (attempts per room",
        ),
        (["run", "--seed", "-1"], "argument --seed: -1 is below the minimum 0"),
        (["sweep", "--seed", "-1"], "argument --seed: -1 is below the minimum 0"),
    ],
)
def test_rl_numeric_options_are_checked_when_parsed(argv, message, capsys, nothing_runs, howwhy):
    """Issue 14 item 7: counts >= 1, seeds >= 0, and bounds on what a run would take."""
    code, _, err = howwhy("rl", *argv)
    assert code == 2
    [line] = err.splitlines()
    assert message in line


def test_rl_run_defaults_to_the_quick_scale_like_sweep(capsys, monkeypatch, howwhy):
    """Issue 14 item 15: one default scale (quick) for `rl run`, `rl sweep` and `reproduce`."""
    seen = []

    def fake(config, env_factory=None, on_trial=None, tensorboard=None, backend=None):
        seen.append(config)
        n = config.iterations
        return {
            "seed": config.seed,
            "attempts": [1.0] * n,
            "solutions_found": [1.0] * n,
            "final_attempts": 1.0,
        }

    monkeypatch.setattr("howwhy.studies.openlock.rl_protocol.run_protocol", fake)
    code, out, _ = howwhy("rl", "run", "--backend", "sb3", "--json")
    assert code == 0 and json.loads(out)["mean"]["final_attempts"] == 1.0
    quick = MATRICES["quick"]
    [config] = seen
    assert (config.iterations, config.attempt_limit) == (quick.iterations, quick.attempt_limit)
    assert config.hyperparameters == quick.hyperparameters


def test_maml_runs_with_reward_u_only_as_the_protocol_defines(
    capsys, tmp_path, nothing_runs, howwhy
):
    """Issue 14 item 15: MAML is defined with reward U only (section 3.4.2); others refused."""
    with pytest.raises(ValueError, match="^reward: MAML is defined with reward U only"):
        ProtocolConfig(algo="maml", reward="B")
    with pytest.raises(ValueError, match="^rewards: MAML is defined with reward U only"):
        Matrix(("ppo", "maml"), ("B",))
    code, _, err = howwhy("rl", "run", "--algo", "maml", "--reward", "B")
    assert code == 2
    assert err == (
        "howwhy rl: error: --reward: MAML is defined with reward U only "
        "(dissertation section 3.4.2), got 'B'"
    )
    out = tmp_path / "run"
    code, _, err = howwhy(
        "rl", "sweep", "--algos", "ppo,maml", "--rewards", "B,N+M", "--out", str(out)
    )
    assert code == 2 and not out.exists()
    assert err.startswith("howwhy rl: error: --rewards: MAML is defined with reward U only")


# Issue 18: seeds, incongruent transfer, the reference scripts' settings, saved agents.


def test_incongruent_transfer_trains_on_the_other_three_lever_schema():
    from howwhy.studies.openlock.trials import parse_condition

    assert ProtocolConfig(schema="CC4", phase="incongruent").parts()[0][1] == "CE3"
    assert ProtocolConfig(schema="CE4", phase="incongruent").parts()[0][1] == "CC3"
    assert ProtocolConfig(schema="CE4", phase="transfer").condition == "CE3-CE4"
    assert parse_condition("CE3-CC4") == ("CC4", "incongruent")
    assert parse_condition("CC3-CC4") == ("CC4", "transfer")
    assert parse_condition("CE4") == ("CE4", "baseline")
    with pytest.raises(ValueError, match="^transfer: source 'CC4' of 'CC4-CE4' is not a 3-lever"):
        parse_condition("CC4-CE4")


def test_rl_run_transfer_and_seeds_print_each_seed_and_their_mean(capsys, monkeypatch):
    seen = []

    def fake(config, env_factory=None, on_trial=None, tensorboard=None, backend=None):
        seen.append(config)
        value = 10.0 * (config.seed + 1)
        return {"seed": config.seed, "attempts": [value, value / 2], "solutions_found": [0.5, 1.0],
                "final_attempts": value / 2}  # fmt: skip

    monkeypatch.setattr("howwhy.studies.openlock.rl_protocol.run_protocol", fake)
    argv = ["run", "--algo", "ppo", "--transfer", "CE3-CC4", "--seeds", "2", "--seed", "4"]
    argv += ["--backend", "sb3"]
    assert _cli([*argv, "--iterations", "2", "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    # the one seed rule, with the names of `rl sweep`'s units: agent k of `rl run --seed 4` is
    # the sweep's agent k of that cell (not 4 + k)
    seeds = [derive_seed(4, "openlock-rl", "ppo", "U", "CC4", k) for k in (0, 1)]
    assert [s["seed"] for s in printed["seeds"]] == seeds
    values = [10.0 * (seed + 1) for seed in seeds]
    assert printed["mean"]["attempts"] == pytest.approx([sum(values) / 2, sum(values) / 4])
    assert {(c.schema, c.phase, c.source_schema) for c in seen} == {("CC4", "incongruent", "CE3")}


def test_ppo_and_dqn_follow_the_reference_scripts_and_sb3_defaults_stay_reachable():
    from howwhy.inference.rl.agents import Hyperparameters, make_agent

    env = ToyRoom("CC4", 7, 5, "U")
    ppo = make_agent("ppo", env, 0, Hyperparameters())
    assert (ppo.n_steps, ppo.batch_size, ppo.n_epochs, ppo.max_grad_norm) == (2048, 512, 5, 40.0)
    sb3 = Hyperparameters().with_overrides(**{"ppo.batch_size": 64, "ppo.n_epochs": 10})
    ppo = make_agent("ppo", env, 0, sb3)
    assert (ppo.batch_size, ppo.n_epochs) == (64, 10)
    dqn = make_agent("dqn", env, 0, Hyperparameters())
    assert dqn.target_update_interval == 10 * 4  # 10 updates of SB3's 4 steps each
    with pytest.raises(ValueError, match="'n_epoch' is not an argument of PPO"):
        Hyperparameters().with_overrides(**{"ppo.n_epoch": 3})
    with pytest.raises(ValueError, match="unknown hyper-parameter 'ppo_minibatches'"):
        Hyperparameters().with_overrides(ppo_minibatches=3)
    with pytest.raises(ValueError, match="dqn_exploration: 'greedy'"):
        Hyperparameters().with_overrides(dqn_exploration="greedy")


def test_authors_dqn_keeps_epsilon_at_0_9_and_updates_once_per_trial():
    config = ProtocolConfig(
        algo="dqn",
        schema="CC4",
        iterations=3,
        attempt_limit=6,
        seed=1,
        hyperparameters={**TINY, "batch_size": 8, "dqn_exploration": "authors"},
    )
    result = run_protocol(config, toy_factory)
    trace = result["dqn_trace"]
    assert len(trace) == 15 and {point["epsilon"] for point in trace} == {0.9}
    assert set(trace[0]) >= {"q_max", "q_spread", "played_entropy_bits", "solutions_found"}
    table = run_protocol(ProtocolConfig(**{**vars(config), "hyperparameters": TINY}), toy_factory)
    assert table["dqn_trace"][-1]["epsilon"] < 0.9  # table 3.2: decays with the attempts


def test_every_learner_is_saved_and_a_saved_agent_plays_without_training(tmp_path):
    from howwhy.inference.rl.agent_file import FORMAT, file_kind
    from howwhy.studies.openlock.rl import save_agents
    from howwhy.studies.openlock.rl_protocol import evaluate_agent

    for algo in ("ppo", "a2c", "trpo", "dqn", "dqn-per", "maml"):
        config = ProtocolConfig(
            algo=algo, schema="CE4", iterations=1, attempt_limit=4, hyperparameters=TINY
        )
        result = run_protocol(config, toy_factory)
        save_agents(tmp_path, {algo: result})
        assert set(result["agent"]) == {"file", "format", "sha256", "bytes"}  # no bytes left
        (path,) = (tmp_path / algo).iterdir()
        assert result["agent"]["file"] == f"{algo}/{path.name}"
        assert path.name == "agent.zip" and file_kind(path) == FORMAT  # one format for all
        played = evaluate_agent(path, "CE4", 7, 3, attempt_limit=4, env_factory=toy_factory)
        assert played["algo"] == algo and len(played["attempts"]) == 3
        assert all(1 <= a <= 4 for a in played["attempts"])
    with pytest.raises(ValueError, match="is not a file"):
        evaluate_agent(tmp_path / "none.zip", "CE4", 7, 1)


def test_final_table_gives_the_spread_over_seeds_and_both_transfer_gaps():
    results = {}
    for seed, (base, congruent, incongruent) in enumerate([(10, 30, 50), (20, 20, 70)]):
        for phase, value in (("baseline", base), ("transfer", congruent),
                             ("incongruent", incongruent)):  # fmt: skip
            results[f"ppo_U_CC4_{phase}_seed{seed}"] = {
                "algo": "ppo", "reward": "U", "schema": "CC4", "phase": phase, "seed": seed,
                "final_attempts": value, "final_solutions_found": 1.0, "attempts": [value],
            }  # fmt: skip
    (row,) = final_table(results)
    assert (row["seeds"], row["baseline_attempts"], row["baseline_attempts_min"]) == (2, 15, 10)
    assert row["baseline_attempts_sd"] == pytest.approx(7.0711, abs=1e-4)
    assert (row["transfer_gap"], row["transfer_gap_sd"]) == (10.0, pytest.approx(14.1421, 1e-4))
    assert row["incongruent_gap"] == 45.0
    matrix = Matrix(("ppo",), ("U",), schemas=("CC4",), seeds=2)
    assert any("congruent in 1/1 cells (incongruent - congruent: ppo CC4 (+35.0))" in f["measured"]
               for f in assess([row], matrix))  # fmt: skip


def _ppo_updates(monkeypatch, config) -> list[tuple[float, ...]]:
    """(learning rates of every optimiser group, clip range) at each PPO update of a run."""
    from stable_baselines3 import PPO

    seen = []
    train = PPO.train

    def recording(self):
        train(self)  # SB3 sets the optimiser's rate inside train()
        rates = {group["lr"] for group in self.policy.optimizer.param_groups}
        seen.append((*sorted(rates), self.clip_range(self._current_progress_remaining)))

    monkeypatch.setattr(PPO, "train", recording)
    run_protocol(config, toy_factory)
    return seen


def test_ppo_decays_learning_rate_and_clip_linearly_over_the_iterations(monkeypatch):
    """The reference PPO's lr_mult = 1 - iteration / iterations, per protocol part."""
    config = ProtocolConfig(
        algo="ppo",
        schema="CC4",
        phase="transfer",
        iterations=4,
        attempt_limit=6,
        seed=2,
        hyperparameters={**TINY, "batch_size": 8, "ppo_minibatch": 8},
    )
    seen = _ppo_updates(monkeypatch, config)
    factors = []
    for update in seen:
        assert len(update) == 2  # policy and value groups share one rate
        lr, clip = update
        assert lr / 3e-4 == pytest.approx(clip / 0.2)
        factors.append(round(lr / 3e-4, 6))
    assert set(factors) == {1.0, 0.75, 0.5, 0.25}  # every iteration of 4, never 0
    # two parts (3-lever source, then 4-lever fine-tuning): each decays from 1 again
    restarts = [i for i in range(1, len(factors)) if factors[i] > factors[i - 1]]
    assert len(restarts) == 1 and factors[restarts[0]] == 1.0
    assert factors[0] == 1.0 and factors[restarts[0] - 1] == factors[-1] == 0.25
    assert factors[: restarts[0]] == sorted(factors[: restarts[0]], reverse=True)

    constant = {**config.hyperparameters, "ppo_linear_decay": False}
    seen = _ppo_updates(
        monkeypatch, ProtocolConfig(**{**vars(config), "hyperparameters": constant})
    )
    assert len(seen) > 4 and set(seen) == {(3e-4, 0.2)}


def test_unit_files_name_their_agent_file_and_a_lost_agent_is_recomputed(
    tmp_path, monkeypatch, capsys
):
    import hashlib

    monkeypatch.setattr(
        "howwhy.studies.openlock.rl_protocol.run_protocol.__defaults__", (toy_factory, None, None)
    )
    out = tmp_path / "sweep"
    argv = ["sweep", "--iterations", "1", "--attempt-limit", "3", "--algos", "ppo"]
    argv += ["--schemas", "CC4", "--phases", "baseline", "--set", "batch_size=16"]
    argv += ["--backend", "sb3"]
    argv += ["--workers", "1", "--quiet"]
    assert _cli([*argv, "--out", str(out)]) == 0
    study = out / "openlock-rl"
    unit_file = study / "units" / "ppo_U_CC4_baseline_seed0.json"
    agent_file = study / "units" / "ppo_U_CC4_baseline_seed0" / "agent.zip"
    text = unit_file.read_text()
    assert "base64" not in text and len(text) < agent_file.stat().st_size
    data = agent_file.read_bytes()
    assert json.loads(text)["result"]["agent"] == {
        "file": "ppo_U_CC4_baseline_seed0/agent.zip",
        "format": "howwhy-agent",
        "sha256": hashlib.sha256(data).hexdigest(),
        "bytes": len(data),
    }

    def recomputed() -> bool:
        # SB3's zip carries the time it was written: compare the curves, and the new file to
        # the sha256 its unit names
        result = json.loads(unit_file.read_text())["result"]
        fresh = hashlib.sha256(agent_file.read_bytes()).hexdigest()
        return result["agent"]["sha256"] == fresh and result["attempts"] == attempts

    attempts = json.loads(text)["result"]["attempts"]

    def resume() -> str:
        (study / "results.json").unlink()
        capsys.readouterr()
        assert _cli([*argv, "--resume", str(out)]) == 0
        return capsys.readouterr().err

    kept = unit_file.stat().st_mtime_ns
    assert "recomputing" not in resume()  # intact agent: the unit is reused
    assert unit_file.stat().st_mtime_ns == kept
    agent_file.write_bytes(data[:-1] + bytes([data[-1] ^ 1]))
    err = resume()
    assert "recomputing unit ppo_U_CC4_baseline_seed0" in err and "does not match the sha256" in err
    assert unit_file.stat().st_mtime_ns != kept and recomputed()
    agent_file.unlink()
    assert f"its agent file {agent_file} is missing" in resume()
    assert recomputed()


# Issue 25: --set values typed, bounded and built before training; --save checked writable.


@pytest.mark.parametrize(
    "setting, message",
    [
        ("ppo_minibatch=abc", "hyper-parameter 'ppo_minibatch': 'abc' is not a whole number"),
        ("ppo_minibatch=[1,2]", "hyper-parameter 'ppo_minibatch': [1, 2] is not a whole number"),
        ("ppo_minibatch=-1", "hyper-parameter 'ppo_minibatch': must be at least 1, got -1"),
        ("ppo_minibatch=0", "hyper-parameter 'ppo_minibatch': must be at least 1, got 0"),
        ("ppo_minibatch=NaN", "hyper-parameter 'ppo_minibatch': nan is not a whole number"),
        ("ppo_minibatch=1.5", "hyper-parameter 'ppo_minibatch': 1.5 is not a whole number"),
        ("maml_inner_lr=Infinity", "hyper-parameter 'maml_inner_lr': inf is not a finite number"),
        ("maml_inner_lr=NaN", "hyper-parameter 'maml_inner_lr': nan is not a finite number"),
        ("gamma=1.5", "hyper-parameter 'gamma': must be at most 1, got 1.5"),
        ("hidden=[0]", "hyper-parameter 'hidden': [0] is not a list of 1 to 8 layer widths"),
        ("batch_size=1e9", "hyper-parameter 'batch_size': 1000000000.0 is not a whole number"),
        ("batch_size=1000000", "hyper-parameter 'batch_size': must be at most 100000"),
        ("ppo.batch_size=0", "hyper-parameter 'ppo.batch_size': must be at least 1, got 0"),
        ("ppo.learning_rate=-1", "hyper-parameter 'ppo.learning_rate': must be above 0, got -1"),
        ("ppo.n_epochs=ten", "hyper-parameter 'ppo.n_epochs': 'ten' is not a whole number"),
        ("ppo.n_epochs=0", "hyper-parameter 'ppo.n_epochs': must be at least 1, got 0"),
        ("ppo.ent_coef=Infinity", "hyper-parameter 'ppo.ent_coef': inf is not a finite number"),
        ("ppo.n_epoch=3", "hyper-parameter 'ppo.n_epoch': 'n_epoch' is not an argument of PPO"),
        # SB3 refuses these only in its constructor: the learner is built before training
        ("ppo.batch_size=1", "ppo.batch_size=1: ppo cannot be built with them (`batch_size` "
         "must be greater than 1."),
        ("ppo_minibatch=1", "ppo_minibatch=1: ppo cannot be built with them (`batch_size` must"),
    ],
)  # fmt: skip
def test_set_values_are_typed_bounded_and_built_before_training(
    setting, message, nothing_runs, howwhy
):
    code, _, err = howwhy("rl", "run", "--backend", "sb3", "--set", setting)
    assert code == 2
    [line] = err.splitlines()
    assert line.startswith(f"howwhy rl: error: --set: {message}")


def test_sweep_builds_every_chosen_learner_with_the_set_values(nothing_runs, tmp_path, howwhy):
    out = tmp_path / "run"
    argv = ["rl", "sweep", "--algos", "a2c,dqn", "--out", str(out), "--set"]
    code, _, err = howwhy(*argv, "epsilon_start=0.01")  # DQN: epsilon_end above epsilon_start
    assert code == 2 and not out.exists()
    assert err == (
        "howwhy rl: error: --set: epsilon_start=0.01: dqn cannot be built with them (need 0 "
        "<= epsilon_end <= epsilon_start <= 1, got 0.05, 0.01)"
    )


def test_sb3_arguments_keep_their_types_and_sb3_builds_with_them():
    from dataclasses import fields

    from howwhy.inference.rl.agents import _FIELD_RULES, Hyperparameters, make_agent

    # every field is checked: by a rule, or by its own check
    assert set(_FIELD_RULES) | {"hidden", "dqn_exploration", "sb3"} == {
        f.name for f in fields(Hyperparameters)
    }

    h = Hyperparameters().with_overrides(**{"dqn.train_freq": [2, "episode"], "hidden": [8]})
    assert h.sb3 == {"dqn": {"train_freq": (2, "episode")}} and h.hidden == (8,)
    model = make_agent("dqn", ToyRoom("CC4", 7, 5, "U"), 0, h)
    assert (model.train_freq.frequency, model.train_freq.unit.value) == (2, "episode")
    with pytest.raises(ValueError, match="'maml_inner_lr': must be above 0, got 0.0"):
        Hyperparameters(maml_inner_lr=0)


def test_save_into_an_unwritable_folder_fails_before_training(nothing_runs, tmp_path, howwhy):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    code, _, err = howwhy("rl", "run", "--save", str(blocker / "agents"))
    assert code == 2
    assert (
        err
        == f"howwhy rl: error: --save {blocker / 'agents'}: cannot write there (Not a directory)"
    )


def test_save_into_a_read_only_folder_fails_before_training(nothing_runs, tmp_path, howwhy):
    import os

    if os.geteuid() == 0:
        pytest.skip("root writes into read-only folders")
    folder = tmp_path / "read-only"
    folder.mkdir(mode=0o555)
    code, _, err = howwhy("rl", "run", "--save", str(folder))
    assert code == 2
    assert err == f"howwhy rl: error: --save {folder}: cannot write there (Permission denied)"


def test_figure_3_6_wraps_the_algorithms_to_a_readable_width():
    """At paper scale (6 algorithms x 2 schemas) the panels wrap three a row: the figure fits
    a 1,216 px page at 80% of its native width (110 dpi), and every cell has its panel."""
    import matplotlib.pyplot as plt

    matrix = Matrix(algos=ALGORITHMS, rewards=("U",), iterations=4, attempt_limit=10, seeds=1)
    results = {
        (algo, "U", schema, phase): {
            "algo": algo,
            "reward": "U",
            "schema": schema,
            "phase": phase,
            "seed": 0,
            "attempts": [10, 8, 6, 5],
        }  # fmt: skip
        for algo in matrix.algos
        for schema in matrix.schemas
        for phase in matrix.phases
    }
    fig = figure_3_6(results, matrix)
    shown = [ax for ax in fig.axes if ax.get_visible()]
    assert fig.get_size_inches()[0] * 110 <= 1216 / 0.8
    assert sorted(ax.get_title() for ax in shown) == sorted(
        f"{algo} {schema}" for algo in matrix.algos for schema in matrix.schemas
    )
    plt.close(fig)
