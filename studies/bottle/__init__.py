"""Chapter 2 studies: the robot that opens medicine bottles, its explanations, the trust study.

Grammar induction on the real OpenBottle corpus and the GEP example (figures 2.6, 2.8), the NUTS
diagnostics demo, haptic-model training, robot episodes and the symbolic / haptic / GEP study
(figures 2.10-2.11), the explanation panels and trust-study stimuli (figures 2.9, 2.12), and the
trust study's response format, analysis (figure 2.15) and synthetic participants.
"""
