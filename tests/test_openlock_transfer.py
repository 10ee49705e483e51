"""`howwhy openlock study` and the openlock-transfer study (human protocol, simulated agents)."""

import json

import numpy as np

from howwhy.sims.openlock.names import CONDITIONS
from howwhy.sims.openlock.protocol import condition_rooms
from howwhy.studies.cli.main import main


def test_condition_rooms_follow_the_human_protocol():
    rng = np.random.default_rng(0)
    baseline = condition_rooms("CE4", rng)
    assert sorted(r for _, r in baseline) == [7, 8, 9, 10, 11] and {s for s, _ in baseline} == {
        "CE4"
    }
    transfer = condition_rooms("CC3-CE4", rng)
    assert sorted(r for _, r in transfer[:6]) == [1, 2, 3, 4, 5, 6]
    assert transfer[-1] == ("CE4", 7) and {s for s, _ in transfer[:6]} == {"CC3"}
    assert len(CONDITIONS) == 6


def test_study_command_json_and_resume(tmp_path, capsys):
    out = tmp_path / "study"
    args = ["openlock", "study", "--agents", "3", "--workers", "1", "--out", str(out)]
    assert main([*args, "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert set(summary) == {"baseline", "transfer", "ttests"}
    assert len(summary["baseline"]["CC4"]) == 5 and len(summary["baseline"]["CE4"]) == 5
    assert set(summary["transfer"]) == {"CC3-CC4", "CC3-CE4", "CE3-CC4", "CE3-CE4"}
    assert set(summary["ttests"]["CE4"]) == {"t", "df", "p"} and summary["ttests"]["CE4"]["df"] == 4
    folder = out / "openlock-transfer"  # the registered study's folder in the run folder
    units = sorted(p.name for p in (folder / "units").iterdir())
    assert len(units) == 18 and (folder / "attempts.csv").exists()
    assert (folder / "figure_3_4.png").exists() and (out / "report.html").exists()
    config = json.loads((out / "config.json").read_text())["options"]
    assert config["study_options"] == {
        "agents": 3,
        "conditions": list(CONDITIONS),
        "ablation": "none",
    }
    (folder / "units" / units[0]).unlink()
    (folder / "results.json").unlink()  # an interrupted run: not finished
    resume = [
        "openlock",
        "study",
        "--agents",
        "3",
        "--workers",
        "1",
        "--resume",
        str(out),
        "--json",
    ]
    assert main(resume) == 0
    assert json.loads(capsys.readouterr().out) == summary
    assert (folder / "units" / units[0]).exists()


def test_study_command_ablation_and_bad_options(tmp_path, capsys):
    out = tmp_path / "ablated"
    argv = [
        "openlock",
        "study",
        "--agents",
        "2",
        "--workers",
        "1",
        "--conditions",
        "CC4",
        "--ablation",
        "bottom-up",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    assert "baseline CC4" in capsys.readouterr().out
    results = json.loads((out / "openlock-transfer" / "results.json").read_text())
    assert results["agents"] == 2 and list(results["summaries"]) == ["bottom-up"]
    assert main(["openlock", "study", "--conditions", "CC5"]) == 2
    assert "--conditions" in capsys.readouterr().err
    assert main(["openlock", "study", "--agents", "0"]) == 2
    assert main(["openlock", "study", "--ablation", "sideways"]) == 2
    assert "--ablation: unknown 'sideways'" in capsys.readouterr().err
    resume = ["openlock", "study", "--agents", "3", "--resume", str(out)]
    assert main(resume) == 2
    assert "--agents 3 contradicts the run" in capsys.readouterr().err
