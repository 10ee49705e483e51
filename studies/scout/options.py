"""The scout-alignment study's options and their defaults by scale (`howwhy scout study`).

Light to import (no numpy): `howwhy scout --help` reads the defaults from here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from howwhy.studies.run.options import StudyOptions
from howwhy.studies.scout.names import (
    COMMANDER_ALIASES,
    COMMANDERS,
    HORIZON_END,
    MAX_PARTICIPANTS,
    MIN_PARTICIPANTS,
    PARTICIPANTS_WHY,
    UPDATES,
)

QUICK_PARTICIPANTS = 10
PAPER_PARTICIPANTS = 35  # N = 35 in figure 4.6
# Games per format whose NUTS posterior over theta is set beside thetabar (the first ones; a
# NUTS run takes ~40 s on a busy 2-core machine). The exact grid posterior covers every game.
QUICK_POSTERIOR_GAMES = 1
PAPER_POSTERIOR_GAMES = 3


def check_horizon(horizon) -> int | str:
    """A forecast horizon: a positive number of rounds or "end"; a ValueError otherwise."""
    if horizon == HORIZON_END:
        return horizon
    if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
        raise ValueError(f"horizon must be a positive number of rounds or 'end', got {horizon!r}")
    return horizon


@dataclass(frozen=True)
class AlignmentOptions(StudyOptions):
    """The study's options (`howwhy scout study`; `howwhy reproduce` runs the defaults):
    ``participants`` per format, ``commander`` (one of ``COMMANDERS``, or an alias),
    ``horizon`` (rounds, or "end"), ``update`` (``UPDATES``), ``posterior_games`` per format
    (at most ``participants``), ``noise_sweep`` (guessed / stated noise ratios, or None) at
    each of ``sweep_horizons`` (None: ``horizon`` alone) and ``variants`` (also play the other
    commander x horizon pairs of ``VARIANTS`` beside the main run; off at quick scale to keep
    `howwhy reproduce` short)."""

    study: ClassVar[str] = "scout-alignment"

    participants: int = PAPER_PARTICIPANTS
    commander: str = "noisy"
    horizon: int | str = 4
    update: str = "gradient"
    posterior_games: int = PAPER_POSTERIOR_GAMES
    noise_sweep: tuple[float, ...] | None = None
    sweep_horizons: tuple[int | str, ...] | None = None
    variants: bool = True

    @classmethod
    def scale_defaults(cls, scale: str) -> dict[str, Any]:
        if scale != "quick":
            return {}
        return {
            "participants": QUICK_PARTICIPANTS,
            "posterior_games": QUICK_POSTERIOR_GAMES,
            "variants": False,
        }

    def __post_init__(self):
        name = f"{self.study} option"
        commander = COMMANDER_ALIASES.get(self.commander, self.commander)
        if commander not in COMMANDERS:
            raise ValueError(f"{name} commander: {self.commander!r} not in {COMMANDERS}")
        if self.update not in UPDATES:
            raise ValueError(f"{name} update: {self.update!r} not in {UPDATES}")
        if not MIN_PARTICIPANTS <= self.participants <= MAX_PARTICIPANTS:
            raise ValueError(
                f"{name} participants: {self.participants} not in {MIN_PARTICIPANTS}.."
                f"{MAX_PARTICIPANTS} ({PARTICIPANTS_WHY})"
            )
        horizon = check_horizon(self.horizon)
        sweep = self.sweep_horizons
        object.__setattr__(self, "commander", commander)
        object.__setattr__(self, "posterior_games", min(self.posterior_games, self.participants))
        object.__setattr__(
            self, "sweep_horizons", tuple(check_horizon(h) for h in sweep or (horizon,))
        )
