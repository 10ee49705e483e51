"""The names of chapter 2's three robot planners (standard library only: the CLI imports it)."""

PLANNERS = ("symbolic", "haptic", "gep")
