"""Model-free RL parts that stable-baselines3 lacks: prioritized replay, MAML, table 3.2 agents.

Nothing here knows about OpenLock: the agents take any gymnasium env with a discrete action
space; `howwhy.studies.openlock.rl` wires them to the OpenLock rooms (dissertation section 3.3.3).
"""
