"""The chapter-4 study's vocabulary (stdlib only, so that `howwhy --help` stays fast)."""

# Explanation formats, between subjects (section 4.3): what the commander is shown.
GROUPS = ("proposal", "explanation", "ritualized")
# Question types, between subjects: estimate the scouts' value function or predict their moves.
QUESTIONS = ("value", "behavior")
# Where a log's records come from (their optional "source" key): simulated commanders, a
# terminal (`howwhy scout play`: a person or a script on stdin) or people in the browser
# (the study server, with consent). `scout analyze` labels a log "human" only when every
# record says "human".
SOURCES = ("synthetic", "terminal", "human")
# Synthetic commanders (studies.scout.commander): Boltzmann-rational on the forecast plus noise
# set per format ("noisy"), Boltzmann-rational on its own posterior over the plans' fluents
# given the map and the explanation's clauses ("bayesian"), or the cooperative level-2 teacher of
# eq. 4.5 with the noisy perception ("cooperative"). "boltzmann" is the old name of "noisy".
COMMANDERS = ("noisy", "bayesian", "cooperative")
COMMANDER_ALIASES = {"boltzmann": "noisy"}
# The scouts' belief update: projected gradient (eq. 4.4 / 4.6) or the exact grid posterior.
UPDATES = ("gradient", "posterior")
# The forecast horizon of eq. 4.1: rounds (the default 4), or "end" (to the game's end).
HORIZON_END = "end"
# The noisy commander's default ratio of guessed to stated perception noise (0.05 / 0.005).
DEFAULT_NOISE_RATIO = 10.0
# Figure 4.6's measure is taken at 10%, 20%, ..., 100% of each game's rounds.
DECILES = tuple(range(10, 101, 10))
# Synthetic participants per format of the study: a t-test needs 2. At most 1000, since every
# participant plays one game per format (measured: 3 games take ~2 s of CPU and ~0.3 MB of run
# folder, ~150 kB in memory, where the analysis holds all games): 1000 is ~35 CPU-minutes,
# ~0.3 GB on disk and ~0.5 GB of memory, 30 times the dissertation's N = 35.
MIN_PARTICIPANTS = 2
MAX_PARTICIPANTS = 1000
PARTICIPANTS_WHY = (
    "each participant plays 3 games, ~2 s of CPU and ~0.3 MB of run folder, all held in memory"
    " for the analysis"
)
