"""The chapter-4 study's vocabulary (stdlib only, so that `howwhy --help` stays fast)."""

# Explanation formats, between subjects (section 4.3): what the commander is shown.
GROUPS = ("proposal", "explanation", "ritualized")
# Question types, between subjects: estimate the scouts' value function or predict their moves.
QUESTIONS = ("value", "behavior")
# Synthetic commanders: Boltzmann-rational, or the cooperative level-2 teacher of eq. 4.5.
COMMANDERS = ("boltzmann", "cooperative")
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
