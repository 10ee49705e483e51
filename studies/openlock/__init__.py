"""Chapter 3 studies: the causal learner and the model-free RL baselines on OpenLock.

The human-protocol transfer study of the causal theory induction learner (figures 3.4, 3.5), the
RL protocol of section 3.3.4.1 (baseline and transfer phases), MAML on OpenLock, and the RL sweep
over algorithms x reward strategies x schemas (figure 3.6).
"""
