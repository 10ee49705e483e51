"""Generative models of the three systems, declared once in numpyro (torch for the haptic nets).

``grammar`` (T-AOG / PCFG, eq. 2.1-2.4), ``haptic`` (tables 2.1-2.4), ``sentence_frequencies``,
``causal`` (the Dirichlet hierarchy of eq. 3.2-3.16), ``scout`` (value belief, Boltzmann plan and
feedback likelihoods, eq. 4.1-4.6) and ``explanation`` (the HMM of eq. 4.7-4.11). Models declare
probabilities; they loop over no environment, import nothing of inference/ or sims/, and write
no files.
"""
