"""People on the OpenLock human protocol: the attempts table read back and analysed (fig. 3.4b,d).

`howwhy participants export --study openlock` writes one row per participant and room in the
columns of the `openlock-transfer` study's ``attempts.csv`` (``variant`` and ``ablation`` are
``human`` there); ``read_attempts`` reads either file into the study's units, so the people's
summary is computed by the same ``summarise`` as the model's (baseline attempts per room,
transfer-room means, the t-tests of section 3.4.1), and ``figure_3_4`` draws the people's
curves beside the model's.
"""

from __future__ import annotations

import csv
from pathlib import Path

from howwhy.sims.openlock.names import CONDITIONS, FOUR_LEVER_ROOMS, THREE_LEVER_ROOMS
from howwhy.studies.openlock.transfer import (
    BASELINE_COLOURS,
    BASELINE_XLABEL,
    TRANSFER_COLOURS,
    TRANSFER_XLABEL,
    plot_attempts,
    summarise,
)
from howwhy.studies.run import atomic

HUMAN = "human"
# the columns of the openlock-transfer study's attempts.csv (`transfer_study` writes them);
# people's rows leave the model's own columns (study_seed, top_down) empty
ATTEMPT_COLUMNS = (
    "study_seed",
    "variant",
    "ablation",
    "top_down",
    "condition",
    "agent",
    "room_index",
    "schema",
    "room",
    "attempts",
    "solutions_found",
    "num_solutions",
)
# the columns people's rows must fill: all but the model's own
REQUIRED_COLUMNS = tuple(
    c for c in ATTEMPT_COLUMNS if c not in ("study_seed", "variant", "top_down")
)
INTEGER_COLUMNS = ("room_index", "room", "attempts", "solutions_found", "num_solutions")


def rooms_in(condition: str) -> int:
    """How many rooms a participant of ``condition`` plays (section 3.3.1)."""
    return len(FOUR_LEVER_ROOMS) if "-" not in condition else len(THREE_LEVER_ROOMS) + 1


def read_attempts(path: str | Path) -> dict[str, list[dict]]:
    """The rows of an attempts CSV as units ``{condition, agent, rooms: [...]}`` per variant
    (the ``variant`` column, else ``ablation``; ``human`` for people), rooms in ``room_index``
    order. A model file with several study seeds gives the first seed's agents, as the
    study's own summary and figure do. ValueError names the file, line and column of a bad
    value."""
    path = Path(path)
    with path.open(newline="", encoding="utf-8") as file:
        reader = csv.DictReader(file)
        columns = reader.fieldnames or []
        missing = [c for c in REQUIRED_COLUMNS if c not in columns]
        if missing:
            raise ValueError(
                f"{path}: missing column(s) {missing} (an attempts CSV has "
                f"{', '.join(ATTEMPT_COLUMNS)})"
            )
        units: dict[tuple[str, str, str, str], dict] = {}
        for line, row in enumerate(reader, start=2):
            if row["condition"] not in CONDITIONS:
                raise ValueError(
                    f"{path}, line {line}: condition {row['condition']!r} is not one of "
                    f"{', '.join(CONDITIONS)}"
                )
            room = {"schema": row["schema"]}
            for column in INTEGER_COLUMNS:
                text = row[column]
                if not text.strip().isdigit():
                    raise ValueError(
                        f"{path}, line {line}: {column} {text!r} is not a whole number"
                    )
                room[column] = int(text)
            variant = row.get("variant") or row["ablation"]
            key = (row.get("study_seed") or "", variant, row["condition"], row["agent"])
            unit = units.setdefault(
                key,
                {
                    "seed": key[0],
                    "variant": variant,
                    "condition": key[2],
                    "agent": key[3],
                    "rooms": [],
                },
            )
            unit["rooms"].append(room)
    by_variant: dict[str, list[dict]] = {}
    for unit in units.values():
        unit["rooms"].sort(key=lambda r: r["room_index"])
        by_variant.setdefault(unit["variant"], []).append(unit)
    for variant, group in by_variant.items():
        seeds = {u["seed"] for u in group}
        first = min(seeds, key=lambda s: (len(s), s))  # "0" < "1" < ... < "10"
        by_variant[variant] = [u for u in group if u["seed"] == first]
    return by_variant


def complete_units(units: list[dict]) -> tuple[list[dict], int]:
    """The units that played every room of their condition, and how many did not."""
    complete = [u for u in units if len(u["rooms"]) == rooms_in(u["condition"])]
    return complete, len(units) - len(complete)


def choose_units(by_variant: dict[str, list[dict]], source: str) -> tuple[str, list[dict]]:
    """People's rows when there are any, else the full model's (variant ``none``)."""
    for variant in (HUMAN, "none"):
        if variant in by_variant:
            return variant, by_variant[variant]
    raise ValueError(f"{source}: no rows of variant 'human' or 'none' (found {sorted(by_variant)})")


def analyse(path: str | Path) -> dict:
    """The `howwhy openlock study --json` summary of an attempts CSV (keys baseline, transfer,
    ttests), with ``data`` (``human``, or ``simulated`` for a model's file), the participants
    counted per condition, and how many were left out for not finishing."""
    variant, units = choose_units(read_attempts(path), str(path))
    complete, incomplete = complete_units(units)
    summary = summarise(complete)
    summary["data"] = HUMAN if variant == HUMAN else "simulated"
    summary["participants"] = {
        c: sum(u["condition"] == c for u in complete)
        for c in CONDITIONS
        if any(u["condition"] == c for u in complete)
    }
    summary["unfinished_left_out"] = incomplete
    return summary


def model_attempts(run: str | Path) -> Path:
    """The model's attempts.csv in a run folder (RUN/openlock-transfer/attempts.csv) or a study
    folder (STUDY/attempts.csv)."""
    run = Path(run)
    for candidate in (run / "openlock-transfer" / "attempts.csv", run / "attempts.csv"):
        if candidate.is_file():
            return candidate
    raise ValueError(
        f"--model-run {run}: no openlock-transfer/attempts.csv or attempts.csv there "
        "(a folder written by `howwhy openlock study`)"
    )


def figure_3_4(path: str | Path, out: str | Path, model_run: str | Path | None = None) -> Path:
    """Fig. 3.4: the people's baseline and transfer curves; with ``model_run``, the model's
    (full model) beside them, in the dissertation's panel order (a, c model; b, d people)."""
    # pyplot: 0.28 s; the study server and `participants export` import this module's columns
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    variant, units = choose_units(read_attempts(path), str(path))
    people, _ = complete_units(units)
    label = "human" if variant == HUMAN else "model (from the CSV)"
    if model_run is None:
        fig, axes = plt.subplots(1, 2, figsize=(10, 4))
        plot_attempts(axes[0], people, f"{label} baseline", BASELINE_COLOURS, BASELINE_XLABEL)
        plot_attempts(axes[1], people, f"{label} transfer", TRANSFER_COLOURS, TRANSFER_XLABEL)
    else:
        model = read_attempts(model_attempts(model_run)).get("none", [])
        if not model:
            raise ValueError(f"--model-run {model_run}: its attempts.csv has no full-model rows")
        model, _ = complete_units(model)
        fig, axes = plt.subplots(2, 2, figsize=(10, 8))
        plot_attempts(axes[0, 0], model, "(a) model baseline", BASELINE_COLOURS, BASELINE_XLABEL)
        plot_attempts(
            axes[0, 1], people, f"(b) {label} baseline", BASELINE_COLOURS, BASELINE_XLABEL
        )
        plot_attempts(axes[1, 0], model, "(c) model transfer", TRANSFER_COLOURS, TRANSFER_XLABEL)
        plot_attempts(
            axes[1, 1], people, f"(d) {label} transfer", TRANSFER_COLOURS, TRANSFER_XLABEL
        )
    fig.tight_layout()
    written = atomic.write_figure(Path(out), fig)
    plt.close(fig)
    return written
