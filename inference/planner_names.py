"""The names of chapter 2's three robot planners (standard library only: the CLI imports it)."""

PLANNERS = ("symbolic", "haptic", "gep")
# The trust-study stimuli also take "auto": GEP when a trained haptic model films well, else
# the symbolic planner (studies/bottle/filming.py decides).
STIMULUS_PLANNERS = ("auto", *PLANNERS)
