"""Chapter 4 studies: the robot scouts' value alignment and explanations, on SYNTHETIC commanders.

``names`` is the study's vocabulary (explanation formats, question types, commander kinds,
deciles); ``game`` plays one game (algorithm 1) against any commander; ``commander`` holds the
synthetic commanders; ``analysis`` reads game logs (figure 4.6, t-tests); ``posterior`` samples
the NUTS posterior over theta from one game; ``alignment`` is the registered study
scout-alignment (`howwhy reproduce`, `howwhy scout study`).
"""
