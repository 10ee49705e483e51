import numpy as np
import pytest
from matplotlib.colors import to_rgb

from howwhy.studies.bottle import panels as ep


@pytest.mark.parametrize(
    "force, colour",
    [
        (0.0, (0.0, 1.0, 0.0)),
        (30.0, (1.0, 0.0, 0.0)),
        (15.0, (0.5, 0.5, 0.0)),
        (7.5, (0.25, 0.75, 0.0)),
        (45.0, (1.0, 0.0, 0.0)),
    ],
)
def test_palm_colour_is_linear_from_green_to_red(force, colour):
    assert ep.palm_colour(force, max_force=30.0) == pytest.approx(colour)


@pytest.mark.parametrize("force, max_force", [(-1.0, 30.0), (float("nan"), 30.0), (1.0, 0.0)])
def test_palm_colour_rejects_bad_forces(force, max_force):
    with pytest.raises(ValueError):
        ep.palm_colour(force, max_force)


def _pixels_near(image: np.ndarray, colour, tolerance: int = 2) -> int:
    target = np.round(np.asarray(colour) * 255)
    return int((np.abs(image.astype(int) - target).max(axis=-1) <= tolerance).sum())


@pytest.mark.parametrize(
    "force, colour",
    [([0, 0, 0], (0, 1, 0)), ([0, 0, -30], (1, 0, 0)), ([9, 0, 12], (0.5, 0.5, 0))],
)
def test_haptic_panel_paints_the_palm_in_the_force_colour(force, colour):
    image = ep.haptic_panel(np.array(force, float), opening=0.04, max_force=30.0)
    assert image.shape == (240, 320, 3) and image.dtype == np.uint8
    # the palm is thousands of pixels; the colour bar holds any one colour in a few dozen
    assert _pixels_near(image, colour) > 2000


def test_haptic_panel_rejects_a_malformed_force():
    with pytest.raises(ValueError, match="3 finite numbers"):
        ep.haptic_panel(np.array([1.0, np.nan, 0.0]), 0.04, 30.0)


DISTRIBUTIONS = [
    {"approach": 0.9, "grasp": 0.1},
    {"grasp": 0.95, "move": 0.05},
    {"push": 0.55, "twist": 0.3, "pinch": 0.15},
]


def test_prefix_tree_view_keeps_the_executed_path_and_drops_tiny_children():
    distributions = [*DISTRIBUTIONS, {"twist": 0.995, "pull": 0.003, "unpush": 0.002}]
    view = ep.prefix_tree_view(["approach", "grasp", "pinch"], distributions, chosen="twist")
    assert [a for a, _ in view.rows[2]] == ["push", "twist", "pinch"]
    assert view.rows[3] == (("twist", 0.995),)
    tight = ep.prefix_tree_view(["approach", "grasp", "pinch"], DISTRIBUTIONS, max_children=1)
    assert tight.rows[2] == (("pinch", 0.15),)  # the executed child is never dropped


@pytest.mark.parametrize(
    "executed, distributions, message",
    [
        (["approach"], [], "1 executed actions need 1 or 2 distributions"),
        (["approach"], [{"approach": 1.5}], "step 0: probabilities outside"),
    ],
)
def test_prefix_tree_view_rejects_inconsistent_inputs(executed, distributions, message):
    with pytest.raises(ValueError, match=message):
        ep.prefix_tree_view(executed, distributions)


def test_symbolic_panel_highlights_the_path_and_is_deterministic():
    view = ep.prefix_tree_view(["approach", "grasp", "push"], DISTRIBUTIONS)
    image = ep.symbolic_panel(view)
    assert image.shape == (240, 320, 3)
    assert _pixels_near(image, to_rgb(ep.PATH_COLOUR)) > 200
    assert np.array_equal(image, ep.symbolic_panel(view))
    planned = ep.prefix_tree_view(["approach"], DISTRIBUTIONS[:2], chosen="grasp")
    assert _pixels_near(ep.symbolic_panel(planned), to_rgb(ep.PLAN_COLOUR)) > 100


def test_gep_panel_stacks_both():
    view = ep.prefix_tree_view(["approach"], DISTRIBUTIONS[:2], chosen="grasp")
    image = ep.gep_panel(view, np.zeros(3), 0.04, 30.0, width=300, height=400)
    assert image.shape == (400, 300, 3)
    assert _pixels_near(image[240:], (0, 1, 0)) > 1000  # haptic half: green palm
    assert _pixels_near(image[:240], to_rgb(ep.PLAN_COLOUR)) > 100


@pytest.mark.parametrize(
    "actions, success, lock, phrase",
    [
        ("approach grasp push twist unpush pull", True, "push", "pushed down on the cap"),
        (
            "approach grasp pinch twist unpinch ungrasp move grasp twist pull",
            True,
            "pinch",
            "pinched the cap's tabs",
        ),
        ("approach grasp twist pull", True, "none", "twisted it (action 3)"),
        ("approach move pull", False, "none", "never grasped the cap"),
        ("approach grasp twist pull", False, "push", "twisted (action 3) without pushing"),
        ("approach grasp push unpush pull", False, "push", "never twisted the cap"),
        (
            "approach grasp push twist unpush ungrasp pull",
            False,
            "push",
            "pulled (action 7) after letting go",
        ),
        ("approach grasp push twist unpush", False, "push", "never pulled it off"),
        ("approach grasp push twist unpush pull", False, "push", "forces let it down"),
        ("approach pull", True, "none", "not the usual way"),
    ],
)
def test_text_summary_names_the_reason(actions, success, lock, phrase):
    summary = ep.text_summary(actions.split(), success, lock)
    assert phrase in summary
    assert ("opened the bottle" in summary) == success


def test_text_panel_and_bad_lock():
    image = ep.text_panel(ep.text_summary(["grasp"], False, "none"), width=200, height=150)
    assert image.shape == (150, 200, 3) and (image < 128).any()
    with pytest.raises(ValueError, match="lock 'twist-off'"):
        ep.text_summary(["grasp"], False, "twist-off")
