"""Chapter 4 studies: the robot scouts' value alignment and explanations, on SYNTHETIC commanders.

``names`` is the study's vocabulary (explanation formats, question types, commander kinds,
deciles, record sources); ``game`` plays one game (algorithm 1), round by round through
``ScoutGame`` (the driver a study server uses) or against a commander object (``play_game``);
``commander`` holds the synthetic commanders (noisy, bayesian, cooperative); ``analysis``
reads game logs (figure 4.6, t-tests); ``posterior`` samples the NUTS posterior over theta
from one game and computes the exact grid posterior after every round; ``alignment`` is the
registered study scout-alignment (`howwhy reproduce`, `howwhy scout study`).
"""
