"""The study ``explanation-panels`` (section 2.3, figure 2.9): the panels of one SIMULATED
execution, step by step, for the report, and the trust study's full stimuli beside them.

It films one bottle (``filming``), writes the stimuli set into ``stimuli/`` (``stimuli``) and
shows the GEP group's panel at the end of every action of the success and the failure run.
Its options are :class:`PanelsOptions` (`howwhy bottle stimuli`'s flags).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure

from howwhy.models.grammar import load_bottle_grammar
from howwhy.studies.bottle.filming import (
    check_parameters,
    find_planned_executions,
    frames_per_second,
    load_haptic,
)
from howwhy.studies.bottle.options import QUICK_REPLAYS, PanelsOptions
from howwhy.studies.bottle.stimuli import (
    PanelRenderer,
    PanelStyle,
    demonstration_max_force,
    step_images,
    write_stimuli,
)
from howwhy.studies.run.registry import study


def step_sheet(
    images: Sequence[tuple[str, np.ndarray]],
    title: str,
    columns: int = 1,
    dpi: int = 110,
    zoom: float = 1.6,
):
    """A matplotlib figure of the step images in a grid, for the report.

    Each image is drawn at ``zoom`` times its pixel size when saved at ``dpi``
    (atomic.write_figure's), one per row: the panels' 6-7 pt labels, drawn for the videos' 320 px
    panels, are too small to read at their own size, and two columns were wider than the page."""
    rows = -(-len(images) // columns)
    height, width = (zoom * n for n in images[0][1].shape[:2])
    title_inches = 0.3  # each step's title above its image
    fig = Figure(figsize=(columns * width / dpi, rows * (height / dpi + title_inches) + 0.5))
    for index, (name, image) in enumerate(images):
        ax = fig.add_subplot(rows, columns, index + 1)
        ax.imshow(image)
        ax.set_axis_off()
        ax.set_title(name.replace("_", " "), fontsize=9)
    fig.suptitle(title, fontsize=10, color="firebrick")
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return fig


@study(
    "explanation-panels",
    title="Explanation panels of one simulated execution, step by step (section 2.3, fig. 2.9)",
    chapter="chapter 2",
    synthetic=True,
    options=PanelsOptions,
)
def explanation_panels_study(ctx):
    """The options are ``ctx.options`` (:class:`PanelsOptions`). The stimuli go to
    ``stimuli/``, replacing any there (`howwhy bottle stimuli` refuses a folder with stimuli
    unless --overwrite)."""
    options = ctx.options
    bottle, planner, every, tries = (
        options.bottle,
        options.planner,
        options.every,
        options.max_tries,
    )
    look_ahead = options.look_ahead
    check_parameters(bottle, planner)
    haptic = load_haptic(planner)
    grammar = load_bottle_grammar()
    with ctx.bar(tries, f"robot runs on bottle {bottle}") as advance:
        planner, found, shortfalls = find_planned_executions(
            bottle,
            ctx.seed_for("runs"),
            planner,
            tries,
            every,
            haptic,
            progress=advance,
        )
    max_force = options.max_force
    if max_force is None:
        counts = dict.fromkeys("123", QUICK_REPLAYS) if ctx.quick else None
        max_force = demonstration_max_force(ctx.seed_for("replays"), counts)
    style = PanelStyle(max_force)
    manifest = write_stimuli(
        found,
        ctx.folder / "stimuli",
        style,
        options.format,
        frames_per_second(every),
        planner=planner,
        shortfalls=shortfalls,
        overwrite=True,  # the study's own folder: a rerun replaces it whole
        grammar=grammar,
        look_ahead=look_ahead,
    )
    for line in shortfalls:
        ctx.note(f"not filmed: {line}")
    renderer = PanelRenderer(found["success"], style, grammar, look_ahead)
    steps = step_images(found["success"], renderer)
    ctx.figure(
        "success_steps",
        step_sheet(steps, f"SIMULATED robot run on bottle {bottle}: success"),
        f"the GEP group's panel beside the camera at the end of each of the {len(steps)} actions "
        f"of a successful run on bottle {bottle} (seed {found['success'].seed}, {planner} "
        "planner): prefix tree with the planner's probabilities, executed path in blue, the "
        "current action in orange; palm green (no force) to red (demonstrations' max "
        f"{style.max_force:.0f} N)",
    )
    failure = found["failure"]
    ctx.figure(
        "failure_steps",
        step_sheet(
            step_images(failure, PanelRenderer(failure, style, grammar, look_ahead)),
            f"SIMULATED robot run on bottle {bottle}: failure",
        ),
        f"the same panels for the failed run (seed {failure.seed}): {' '.join(failure.actions)}",
    )
    rows = []
    run = found["success"]
    for number, (action, distribution, boundary) in enumerate(
        zip(run.actions, run.distributions, run.boundaries, strict=True), start=1
    ):
        ranked = sorted((i for i in distribution.items() if i[1] > 0), key=lambda i: -i[1])[:3]
        force = float(np.linalg.norm(run.frames[boundary - 1].force))
        rows.append(
            {
                "action": number,
                "executed": action,
                "p_executed": distribution[action],
                "top_choices": ", ".join(f"{a} {p:.2f}" for a, p in ranked),
                "force_at_end_N": force,
                "palm_red_level": min(force / style.max_force, 1.0),
            }
        )
    ctx.table(
        "success_steps",
        rows,
        "per action of the successful run: the planner's "
        "distribution it chose from and the force the palm colour shows",
    )
    for slot in ("success", "failure"):
        ctx.note(f"text panel ({slot}): {manifest['text_summaries'][slot]}")
    ctx.note(
        f"stimuli/ holds the full trust-study stimuli of these runs: {len(manifest['files'])} "
        "videos (familiarisation per group, prediction clips), questions.csv, manifest.json"
    )
    return {
        "headline": (
            f"simulated bottle {bottle}, {planner} planner: success in {len(run.actions)} actions "
            f"(seed {run.seed}), failure (seed {failure.seed}); "
            f"{len(manifest['files'])} stimulus videos"
        ),
        "planner": planner,
        "bottle": bottle,
        "success_actions": run.actions,
        "failure_actions": failure.actions,
        "prediction_actions": found["prediction"].actions,
        "max_force": style.max_force,
        "stimulus_files": len(manifest["files"]),
        "run_seeds": {slot: found[slot].seed for slot in found},
        "planners_that_fell_short": shortfalls,
        "stimuli_manifest": "stimuli/manifest.json",
    }
